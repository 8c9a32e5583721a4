//! The completion network: its Chamfer distance against exact values, and a training run on
//! shards labelled by the real pipeline whose completions come closer to the surfaces than
//! the views alone.

mod common;

use burn::prelude::*;
use uop_synth::ShapeKind;
use uop_trainer::data::{AugmentConfig, Labels};
use uop_trainer::infer::completion::{chamfer_distance, Completer};
use uop_trainer::loss::chamfer_per_cloud;
use uop_trainer::model::Arch;
use uop_trainer::run::{train_dir, DeviceKind};
use uop_trainer::train::{RunOptions, TrainConfig};
use uop_trainer::CpuBackend;

#[test]
fn chamfer_distance_is_exact_on_small_clouds_and_the_tensor_form_agrees() {
    let a = [[0.0f32, 0.0, 0.0], [1.0, 0.0, 0.0]];
    assert_eq!(chamfer_distance(&a, &a), Some(0.0));
    // b: a point at 0.5 between them: a → b is 0.5 for both, b → a is 0.5.
    let b = [[0.5f32, 0.0, 0.0]];
    assert!((chamfer_distance(&a, &b).unwrap() - 1.0).abs() < 1e-12);
    assert_eq!(chamfer_distance(&a, &[]), None);
    let c = [[0.0f32, 0.0, 0.3], [2.0, 1.0, 0.0], [0.2, -0.4, 0.1]];
    let device = Default::default();
    let t = |p: &[[f32; 3]]| {
        Tensor::<CpuBackend, 3>::from_data(
            TensorData::new(
                p.iter().flatten().copied().collect::<Vec<f32>>(),
                [1, p.len(), 3],
            ),
            &device,
        )
    };
    let tensor: f64 = chamfer_per_cloud(t(&a), t(&c)).into_scalar().elem();
    let host = chamfer_distance(&a, &c).unwrap();
    assert!((tensor - host).abs() < 1e-5, "{tensor} vs {host}");
}

#[test]
fn a_trained_completion_comes_closer_to_the_surface_than_the_view() {
    let data = tempfile::tempdir().unwrap();
    let kinds = [
        ShapeKind::Box,
        ShapeKind::Cylinder,
        ShapeKind::Prism,
        ShapeKind::LBlock,
    ];
    let records = common::write_shard(data.path(), &kinds, 2, 128);
    common::all_train_split(data.path(), &records);
    let mut cfg = TrainConfig {
        epochs: 60,
        warmup_epochs: 0,
        lr: 3e-3,
        patience: 1000,
        ..TrainConfig::default()
    };
    cfg.model.arch = Arch::Completion;
    cfg.model.bn_momentum = 0.3;
    cfg.model.shared_dims = 256;
    cfg.model.completion_points = 128;
    cfg.model.k = 10;
    cfg.data.points = 128;
    cfg.data.batch_size = 8;
    cfg.data.synth_views = 0;
    cfg.data.augment = AugmentConfig::none();
    cfg.data.labels = Labels::Surface { points: 256 };
    cfg.infer.points = 128;
    let out = tempfile::tempdir().unwrap();
    let s = train_dir(
        data.path(),
        out.path(),
        &cfg,
        DeviceKind::Cpu,
        &RunOptions::default(),
    )
    .expect("training");
    let (first, last) = (&s.history[0], s.history.last().unwrap());
    assert!(
        first.train_loss >= 2.0 * last.train_loss,
        "Chamfer {} → {}",
        first.train_loss,
        last.train_loss
    );
    let meta = uop_trainer::checkpoint::read_meta(&s.best).expect("metadata");
    assert_eq!(meta.format, "completion/1");
    let completer = Completer::load(&s.best).expect("load");
    let (mut observed, mut joined) = (0.0, 0.0);
    for r in &records {
        let surface: Vec<[f32; 3]> = r
            .surface
            .points
            .chunks_exact(3)
            .map(|c| [c[0], c[1], c[2]])
            .collect();
        for v in &r.views {
            let view: Vec<[f32; 3]> = v
                .points
                .chunks_exact(3)
                .map(|c| [c[0], c[1], c[2]])
                .collect();
            let mut completed = completer.complete(&view).expect("completion");
            assert_eq!(completed.len(), 128);
            completed.extend_from_slice(&view);
            observed += chamfer_distance(&view, &surface).unwrap();
            joined += chamfer_distance(&completed, &surface).unwrap();
        }
    }
    assert!(
        joined < 0.8 * observed,
        "completed views {joined} against the views alone {observed}"
    );
}
