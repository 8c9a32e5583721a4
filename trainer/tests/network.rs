//! Shapes through the network, kNN against brute force, save → load.

use burn::prelude::*;
use uop_trainer::checkpoint::{load_model, save_model, CheckpointMeta, CHECKPOINT_FORMAT};
use uop_trainer::model::{knn, ModelConfig};
use uop_trainer::train::init_model;
use uop_trainer::{CpuBackend, CpuTrainBackend};

fn cloud<B: Backend>(b: usize, n: usize, seed: u64, device: &B::Device) -> Tensor<B, 3> {
    let data = uop_trainer::run::random_batch(b, n, seed).points;
    Tensor::from_data(TensorData::new(data, [b, n, 3]), device)
}

fn small() -> ModelConfig {
    ModelConfig {
        k: 8,
        ..ModelConfig::default()
    }
}

#[test]
fn output_shapes_for_several_batch_sizes_and_point_counts() {
    let device = Default::default();
    let model = init_model::<CpuTrainBackend>(&small(), 1, &device);
    for (b, n) in [(1, 16), (2, 64), (3, 100)] {
        let out = model.forward(cloud::<CpuTrainBackend>(b, n, 7, &device));
        assert_eq!(out.semantic_logits.dims(), [b, n, 2]);
        assert_eq!(out.embeddings.dims(), [b, n, 32]);
        let v: Vec<f32> = out.embeddings.into_data().to_vec().unwrap();
        assert!(v.iter().all(|x| x.is_finite()));
    }
    // Inference mode (no autodiff, running statistics), another embedding width.
    let cfg = ModelConfig {
        k: 5,
        embedding_dims: 7,
        ..ModelConfig::default()
    };
    let model = init_model::<CpuBackend>(&cfg, 1, &device);
    let out = model.forward(cloud::<CpuBackend>(2, 33, 3, &device));
    assert_eq!(out.semantic_logits.dims(), [2, 33, 2]);
    assert_eq!(out.embeddings.dims(), [2, 33, 7]);
}

#[test]
fn knn_matches_brute_force() {
    let device = Default::default();
    let (b, n, k) = (2, 40, 6);
    let x = cloud::<CpuBackend>(b, n, 5, &device);
    let pts: Vec<f32> = x.to_data().to_vec().unwrap();
    let idx: Vec<i64> = knn(x, k).into_data().convert::<i64>().to_vec().unwrap();
    for bi in 0..b {
        for i in 0..n {
            let p = &pts[(bi * n + i) * 3..(bi * n + i) * 3 + 3];
            let mut d: Vec<(f32, usize)> = (0..n)
                .map(|j| {
                    let q = &pts[(bi * n + j) * 3..(bi * n + j) * 3 + 3];
                    ((0..3).map(|a| (p[a] - q[a]).powi(2)).sum(), j)
                })
                .collect();
            d.sort_by(|a, b| a.0.total_cmp(&b.0));
            let mut want: Vec<usize> = d[..k].iter().map(|x| bi * n + x.1).collect();
            let mut got: Vec<usize> = idx[(bi * n + i) * k..(bi * n + i + 1) * k]
                .iter()
                .map(|&v| v as usize)
                .collect();
            want.sort();
            got.sort();
            assert_eq!(got, want, "cloud {bi} point {i}");
        }
    }
}

#[test]
fn save_then_load_gives_identical_outputs() {
    let device = Default::default();
    let cfg = small();
    // Train-mode forward passes move the running statistics away from their initial values, so
    // the check covers them too.
    let model = init_model::<CpuTrainBackend>(&cfg, 3, &device);
    for s in 0..3 {
        let _ = model.forward(cloud::<CpuTrainBackend>(2, 50, s, &device));
    }
    let model = burn::module::AutodiffModule::valid(&model);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("m.safetensors");
    let meta = CheckpointMeta {
        format: CHECKPOINT_FORMAT.into(),
        model: cfg.clone(),
        points: 50,
        infer: Default::default(),
        epoch: 1,
        val_loss: None,
        provenance: None,
    };
    save_model(&model, &meta, &path).unwrap();
    let (loaded, meta2) = load_model::<CpuBackend>(&path, &device).unwrap();
    assert_eq!(meta2, meta);
    let x = cloud::<CpuBackend>(3, 50, 9, &device);
    let a = model.forward(x.clone());
    let b = loaded.forward(x);
    let fresh =
        init_model::<CpuBackend>(&cfg, 4, &device).forward(cloud::<CpuBackend>(3, 50, 9, &device));
    let va: Vec<f32> = a.embeddings.into_data().to_vec().unwrap();
    let vb: Vec<f32> = b.embeddings.into_data().to_vec().unwrap();
    let vf: Vec<f32> = fresh.embeddings.into_data().to_vec().unwrap();
    assert_eq!(va, vb);
    assert_ne!(va, vf, "a differently seeded model must differ");
    let la: Vec<f32> = a.semantic_logits.into_data().to_vec().unwrap();
    let lb: Vec<f32> = b.semantic_logits.into_data().to_vec().unwrap();
    assert_eq!(la, lb);

    // Not a checkpoint / damaged: clear errors.
    std::fs::write(dir.path().join("x.safetensors"), b"nonsense").unwrap();
    let e = load_model::<CpuBackend>(&dir.path().join("x.safetensors"), &device)
        .err()
        .unwrap();
    assert!(e.to_string().contains("not a safetensors file"), "{e}");
}
