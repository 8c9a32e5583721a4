//! Choosing the inference setting on the validation split: the stable-point threshold, the
//! points a cloud is resampled to, and whether to fall back to lower thresholds. The network's
//! stable probabilities are not calibrated: a model trained for an epoch or a few rarely says
//! more than 0.5 about anything, and at 0.5 finds no plane in most views. These are inference
//! parameters like mean-shift's bandwidth, so they are chosen on validation views and stored in
//! the checkpoint, never on the objects a model is evaluated on.

use glam::DVec3;
use indicatif::ProgressBar;

use super::params::{ThresholdCalibration, ThresholdScore};
use super::{extract_planes, fallback_planes, InferError, InferParams, Predictor};

/// The thresholds tried: 0.05, 0.10, …, 0.90.
pub fn threshold_grid() -> Vec<f64> {
    (1..=18).map(|i| f64::from(i) * 0.05).collect()
}

/// A validation view: its points and the outward normals of the stable planes seen in it.
pub struct LabelledView {
    /// Points, object frame.
    pub points: Vec<[f32; 3]>,
    /// Outward normals of the stable planes with support points in the view, object frame.
    pub stable_normals: Vec<DVec3>,
}

/// Runs the network once per view and point count of `point_counts`, and the post-processing at
/// every threshold of `grid`;
/// views without a visible stable plane are skipped (no threshold can place them right).
/// `progress` advances by one per view tried.
pub fn calibrate_threshold(
    predictor: &Predictor,
    views: &[LabelledView],
    point_counts: &[usize],
    grid: &[f64],
    success_deg: f64,
    progress: &ProgressBar,
) -> Result<ThresholdCalibration, InferError> {
    let mut scores: Vec<ThresholdScore> = point_counts
        .iter()
        .flat_map(|&points| grid.iter().map(move |&t| (points, t)))
        .map(|(points, threshold)| ThresholdScore {
            points,
            threshold,
            placed: 0,
            no_plane: 0,
            placed_with_fallback: 0,
        })
        .collect();
    let mut clouds = 0;
    for view in views.iter().filter(|v| !v.stable_normals.is_empty()) {
        clouds += 1;
        progress.inc(1);
        for &points in point_counts {
            let evidence = predictor.evidence_at(&view.points, points)?;
            let evidence = evidence.as_point_evidence();
            let placed = |planes: &[super::PredictedPlane]| {
                planes.first().is_some_and(|best| {
                    let n = DVec3::from_array(best.normal);
                    view.stable_normals
                        .iter()
                        .any(|t| n.angle_between(*t).to_degrees() <= success_deg)
                })
            };
            for score in scores.iter_mut().filter(|s| s.points == points) {
                let params = InferParams {
                    stable_threshold: score.threshold,
                    fallback: false,
                    ..predictor.params.clone()
                };
                let planes = extract_planes(&evidence, &params);
                score.no_plane += usize::from(planes.is_empty());
                score.placed += usize::from(placed(&planes));
                let with_fallback = if planes.is_empty() {
                    fallback_planes(&evidence, &params)
                } else {
                    planes
                };
                score.placed_with_fallback += usize::from(placed(&with_fallback));
            }
        }
    }
    // Candidates in order of preference on a tie: fewer points (faster) first, then nearer 0.5,
    // then no fallback.
    let mut candidates: Vec<(usize, f64, bool, usize)> = scores
        .iter()
        .flat_map(|s| {
            [
                (s.points, s.threshold, false, s.placed),
                (s.points, s.threshold, true, s.placed_with_fallback),
            ]
        })
        .collect();
    candidates.sort_by(|a, b| {
        a.0.cmp(&b.0)
            .then((a.1 - 0.5).abs().total_cmp(&(b.1 - 0.5).abs()))
            .then(a.2.cmp(&b.2))
    });
    let best = candidates.iter().fold(
        None,
        |best: Option<&(usize, f64, bool, usize)>, c| match best {
            Some(b) if b.3 >= c.3 => Some(b),
            _ => Some(c),
        },
    );
    let (points, threshold, fallback) = best.map_or(
        (
            predictor.params.points,
            predictor.params.stable_threshold,
            predictor.params.fallback,
        ),
        |b| (b.0, b.1, b.2),
    );
    Ok(ThresholdCalibration {
        threshold,
        fallback,
        points,
        clouds,
        success_deg,
        grid: scores,
    })
}
