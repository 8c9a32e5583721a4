//! Per-epoch metrics and their CSV file.

use std::io::Write;
use std::path::Path;

use crate::TrainerError;

/// One epoch's figures, as written to `metrics.csv`.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct EpochMetrics {
    /// The epoch, 1-based.
    pub epoch: usize,
    /// Learning rate at the epoch's last step.
    pub lr: f64,
    /// Mean total training loss.
    pub train_loss: f64,
    /// Mean semantic training loss.
    pub train_semantic: f64,
    /// Mean instance training loss.
    pub train_instance: f64,
    /// Total validation loss (the early stop and `best` follow it).
    pub val_loss: f64,
    /// Semantic validation loss.
    pub val_semantic: f64,
    /// Instance validation loss.
    pub val_instance: f64,
    /// Fraction of validation points whose stable / unstable class is right.
    pub val_accuracy: f64,
    /// Intersection over union of the predicted and true stable points.
    pub val_stable_iou: f64,
    /// Mean angle between the best predicted plane and the nearest true stable plane, degrees,
    /// over the checked validation clouds that gave a plane (NaN when none did).
    pub val_normal_error_deg: f64,
    /// Checked validation clouds where no plane was found.
    pub val_no_plane: usize,
    /// Seconds the training step waited for data (0 when loading keeps up).
    pub data_wait_s: f64,
    /// Wall-clock seconds of the epoch, validation included.
    pub epoch_s: f64,
}

/// The first line of `metrics.csv`; [`EpochMetrics::csv_row`] writes the same columns.
pub const CSV_HEADER: &str = "epoch,lr,train_loss,train_semantic,train_instance,val_loss,val_semantic,val_instance,val_accuracy,val_stable_iou,val_normal_error_deg,val_no_plane,data_wait_s,epoch_s";

impl EpochMetrics {
    /// The epoch as one CSV line, without the newline.
    pub fn csv_row(&self) -> String {
        format!(
            "{},{:.6e},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.3},{},{:.3},{:.3}",
            self.epoch,
            self.lr,
            self.train_loss,
            self.train_semantic,
            self.train_instance,
            self.val_loss,
            self.val_semantic,
            self.val_instance,
            self.val_accuracy,
            self.val_stable_iou,
            self.val_normal_error_deg,
            self.val_no_plane,
            self.data_wait_s,
            self.epoch_s
        )
    }
}

/// Appends a row, writing the header first into a new file.
pub fn append_csv(path: &Path, m: &EpochMetrics) -> Result<(), TrainerError> {
    let new = !path.exists();
    let mut f = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)
        .map_err(|e| TrainerError::io(path, e))?;
    let mut text = String::new();
    if new {
        text.push_str(CSV_HEADER);
        text.push('\n');
    }
    text.push_str(&m.csv_row());
    text.push('\n');
    f.write_all(text.as_bytes())
        .map_err(|e| TrainerError::io(path, e))
}

/// Running counts for the semantic metrics.
#[derive(Debug, Clone, Default)]
pub struct SemanticCounts {
    /// Points classified right.
    pub correct: usize,
    /// Points classified.
    pub total: usize,
    /// Points predicted and truly stable.
    pub tp: usize,
    /// Points predicted stable that are not.
    pub fp: usize,
    /// Stable points predicted not stable.
    pub fn_: usize,
}

impl SemanticCounts {
    /// Counts one point's predicted and true class.
    pub fn add(&mut self, predicted: bool, truth: bool) {
        self.total += 1;
        self.correct += usize::from(predicted == truth);
        match (predicted, truth) {
            (true, true) => self.tp += 1,
            (true, false) => self.fp += 1,
            (false, true) => self.fn_ += 1,
            _ => {}
        }
    }

    /// Fraction of points classified right (0 when none were counted).
    pub fn accuracy(&self) -> f64 {
        self.correct as f64 / self.total.max(1) as f64
    }

    /// 1 when there is nothing stable and nothing predicted stable.
    pub fn iou(&self) -> f64 {
        let den = self.tp + self.fp + self.fn_;
        if den == 0 {
            1.0
        } else {
            self.tp as f64 / den as f64
        }
    }
}
