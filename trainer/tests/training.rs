//! Training on a shard labelled by the real pipeline: overfitting, checkpoints, resume,
//! determinism.

mod common;

use uop_synth::ShapeKind;
use uop_trainer::data::AugmentConfig;
use uop_trainer::infer::Predictor;
use uop_trainer::run::{train_dir, DeviceKind};
use uop_trainer::train::{RunOptions, TrainConfig};

/// The full architecture with fewer neighbours and points, one batch per epoch, a faster
/// BatchNorm running average (few steps), no warm-up.
fn small_config(epochs: usize) -> TrainConfig {
    let mut c = TrainConfig {
        epochs,
        warmup_epochs: 0,
        lr: 3e-3,
        min_lr: 1e-5,
        patience: 1000,
        normal_check_clouds: 1,
        ..TrainConfig::default()
    };
    c.model.k = 10;
    c.model.bn_momentum = 0.3;
    c.data.points = 128;
    c.data.batch_size = 8;
    c.data.synth_views = 0;
    c.data.augment = AugmentConfig::none();
    c.infer.points = 128;
    c
}

fn hex_sha256(bytes: &[u8]) -> String {
    use sha2::Digest;
    sha2::Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

#[test]
fn overfits_a_handful_of_objects_and_resumes() {
    let data = tempfile::tempdir().unwrap();
    let kinds = [
        ShapeKind::Box,
        ShapeKind::Cylinder,
        ShapeKind::Prism,
        ShapeKind::LBlock,
    ];
    let records = common::write_shard(data.path(), &kinds, 2, 128);
    common::all_train_split(data.path(), &records);
    let out = tempfile::tempdir().unwrap();
    let cfg = small_config(40);
    let s = train_dir(
        data.path(),
        out.path(),
        &cfg,
        DeviceKind::Cpu,
        &RunOptions::default(),
    )
    .expect("training");
    assert_eq!(s.history.len(), 40);
    let first = s.history.first().unwrap();
    let last = s.history.last().unwrap();
    assert!(
        first.train_loss >= 10.0 * last.train_loss,
        "train loss {} → {}",
        first.train_loss,
        last.train_loss
    );
    // Validation falls back to the training clouds here (no validation object), in inference
    // mode: the stable-point accuracy on those clouds.
    assert!(last.val_accuracy > 0.95, "accuracy {}", last.val_accuracy);
    let csv = std::fs::read_to_string(out.path().join("metrics.csv")).unwrap();
    assert_eq!(csv.lines().count(), 41);

    // The best checkpoint predicts on a stored view.
    let predictor = Predictor::load(&s.best).expect("load best");
    let view: Vec<[f32; 3]> = records[0].views[0]
        .points
        .chunks_exact(3)
        .map(|c| [c[0], c[1], c[2]])
        .collect();
    let pred = predictor.predict(&view).expect("prediction");
    assert_eq!(pred.rotation.is_some(), !pred.planes.is_empty());

    // Calibration picks the grid's best threshold for these (validation = training) views,
    // writes it into the metadata with the whole grid, and leaves every tensor as it was.
    let calibrated = out.path().join("calibrated.safetensors");
    let cal = uop_trainer::run::calibrate_checkpoint(
        &s.best,
        data.path(),
        &calibrated,
        None,
        &[128, 256],
        &indicatif::ProgressBar::hidden(),
    )
    .expect("calibration");
    assert_eq!(
        cal.clouds,
        records.len() * 2,
        "every view shows a stable plane"
    );
    assert_eq!(cal.grid.len(), 2 * 18);
    let most = cal
        .grid
        .iter()
        .map(|g| {
            g.placed
                .max(g.placed_with_fallback)
                .max(g.placed_settled)
                .max(g.placed_with_fallback_settled)
        })
        .max()
        .unwrap();
    let chosen = cal
        .grid
        .iter()
        .find(|g| g.threshold == cal.threshold && g.points == cal.points)
        .unwrap();
    let chosen_placed = match (cal.fallback, cal.settle) {
        (false, false) => chosen.placed,
        (true, false) => chosen.placed_with_fallback,
        (false, true) => chosen.placed_settled,
        (true, true) => chosen.placed_with_fallback_settled,
    };
    assert_eq!(chosen_placed, most);
    for g in &cal.grid {
        // The fallback only adds planes where there were none.
        assert!(g.placed_with_fallback >= g.placed, "{g:?}");
        assert!(g.placed_with_fallback_settled >= g.placed_settled, "{g:?}");
    }
    assert!(
        2 * most >= cal.clouds,
        "an overfitted model places {most} of {} views",
        cal.clouds
    );
    let cal_meta = uop_trainer::checkpoint::read_meta(&calibrated).expect("calibrated metadata");
    assert_eq!(cal_meta.infer.stable_threshold, cal.threshold);
    assert_eq!(cal_meta.infer.fallback, cal.fallback);
    assert_eq!(cal_meta.infer.settle, cal.settle);
    assert_eq!(cal_meta.infer.points, cal.points);
    assert_eq!(cal_meta.provenance.unwrap().calibration, Some(cal));
    assert_eq!(tensors(&s.best), tensors(&calibrated));

    // The checkpoint records its inputs: the split it trained on and the whole recipe.
    let meta = uop_trainer::checkpoint::read_meta(&s.best).expect("metadata");
    let prov = meta.provenance.expect("provenance");
    let split = std::fs::read(data.path().join("split.json")).unwrap();
    assert_eq!(
        prov.split_sha256.as_deref(),
        Some(hex_sha256(&split).as_str())
    );
    assert_eq!(prov.recipe, serde_json::to_value(&cfg).unwrap());
    assert_eq!(prov.dataset, data.path().display().to_string());

    // Resume for one more epoch: it continues at epoch 41 where the first run stopped.
    let more = train_dir(
        data.path(),
        out.path(),
        &TrainConfig { epochs: 41, ..cfg },
        DeviceKind::Cpu,
        &RunOptions {
            resume: true,
            progress: false,
            ..Default::default()
        },
    )
    .expect("resume");
    assert_eq!(more.history.first().unwrap().epoch, 41);
    assert_eq!(more.history.len(), 1);
    // A fresh optimiser and model would start near the first epoch's loss.
    assert!(more.history[0].train_loss < 2.0 * last.train_loss);
    let csv = std::fs::read_to_string(out.path().join("metrics.csv")).unwrap();
    assert_eq!(csv.lines().count(), 42);
}

/// Every tensor of a checkpoint by name (the file's metadata map has no fixed order).
fn tensors(path: &std::path::Path) -> Vec<(String, Vec<u8>)> {
    let bytes = std::fs::read(path).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let mut out: Vec<(String, Vec<u8>)> = st
        .tensors()
        .into_iter()
        .map(|(name, view)| (name, view.data().to_vec()))
        .collect();
    out.sort();
    out
}

#[test]
fn two_trainings_with_one_seed_are_identical() {
    let data = tempfile::tempdir().unwrap();
    let records = common::write_shard(data.path(), &[ShapeKind::Box, ShapeKind::Cylinder], 1, 64);
    common::all_train_split(data.path(), &records);
    let mut cfg = small_config(2);
    cfg.data.points = 64;
    cfg.data.synth_views = 1;
    cfg.data.augment = AugmentConfig::default();
    cfg.infer.points = 64;
    let run = || {
        let out = tempfile::tempdir().unwrap();
        let s = train_dir(
            data.path(),
            out.path(),
            &cfg,
            DeviceKind::Cpu,
            &RunOptions::default(),
        )
        .expect("training");
        (
            s.history.iter().map(|m| m.train_loss).collect::<Vec<_>>(),
            tensors(&s.last),
        )
    };
    let (a, wa) = run();
    let (b, wb) = run();
    assert_eq!(a, b);
    assert!(wa == wb, "weights differ");
    let mut other = cfg.clone();
    other.seed = 1;
    let out = tempfile::tempdir().unwrap();
    let c = train_dir(
        data.path(),
        out.path(),
        &other,
        DeviceKind::Cpu,
        &RunOptions::default(),
    )
    .unwrap();
    assert_ne!(c.history[0].train_loss, a[0]);
}
