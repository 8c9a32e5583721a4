//! CUDA against the CPU backend: the same seeded network and batch give the same outputs and
//! gradients, and kNN picks the same neighbours. Built only with `--features cuda` and run on a
//! machine with a GPU (`trainer/bench/gpu_check.sh`); CI has neither.
#![cfg(feature = "cuda")]

use burn::module::AutodiffModule;
use burn::prelude::*;
use uop_trainer::checkpoint::{load_model, save_model, CheckpointMeta, CHECKPOINT_FORMAT};
use uop_trainer::model::{knn, ModelConfig};
use uop_trainer::train::init_model;
use uop_trainer::{CpuBackend, CpuTrainBackend, CudaBackend, CudaTrainBackend};

fn cloud<B: Backend>(b: usize, n: usize, seed: u64, device: &B::Device) -> Tensor<B, 3> {
    let data = uop_trainer::run::random_batch(b, n, seed).points;
    Tensor::from_data(TensorData::new(data, [b, n, 3]), device)
}

fn values<B: Backend, const D: usize>(t: Tensor<B, D>) -> Vec<f32> {
    t.into_data().convert::<f32>().to_vec().unwrap()
}

fn max_rel(a: &[f32], b: &[f32]) -> f32 {
    let scale = b.iter().fold(1f32, |m, v| m.max(v.abs()));
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
        / scale
}

#[test]
fn cuda_knn_matches_cpu() {
    let (b, n, k) = (2, 512, 20);
    let cpu: Vec<i64> = knn(cloud::<CpuBackend>(b, n, 3, &Default::default()), k)
        .into_data()
        .convert::<i64>()
        .to_vec()
        .unwrap();
    let gpu: Vec<i64> = knn(cloud::<CudaBackend>(b, n, 3, &Default::default()), k)
        .into_data()
        .convert::<i64>()
        .to_vec()
        .unwrap();
    for (i, (c, g)) in cpu.chunks(k).zip(gpu.chunks(k)).enumerate() {
        let (mut c, mut g) = (c.to_vec(), g.to_vec());
        c.sort();
        g.sort();
        assert_eq!(c, g, "point {i}");
    }
}

#[test]
fn cuda_forward_matches_cpu_in_training_and_inference() {
    // The backends draw different random numbers: one seeded model, saved, loaded into both.
    let cfg = ModelConfig::default();
    let (b, n) = (4, 1024);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("m.safetensors");
    let meta = CheckpointMeta {
        format: CHECKPOINT_FORMAT.into(),
        model: cfg.clone(),
        points: n,
        infer: Default::default(),
        epoch: 0,
        val_loss: None,
        provenance: None,
    };
    save_model(
        &init_model::<CpuBackend>(&cfg, 5, &Default::default()),
        &meta,
        &path,
    )
    .unwrap();
    let cpu = load_model::<CpuTrainBackend>(&path, &Default::default())
        .unwrap()
        .0;
    let gpu = load_model::<CudaTrainBackend>(&path, &Default::default())
        .unwrap()
        .0;
    let oc = cpu.forward(cloud::<CpuTrainBackend>(b, n, 1, &Default::default()));
    let og = gpu.forward(cloud::<CudaTrainBackend>(b, n, 1, &Default::default()));
    let d = max_rel(
        &values(og.embeddings.clone()),
        &values(oc.embeddings.clone()),
    );
    assert!(d < 1e-3, "training-mode embeddings differ by {d}");
    let gc = oc.embeddings.sum().backward();
    let gg = og.embeddings.sum().backward();
    let wc = values(cpu.seg1.linear.weight.val().grad(&gc).unwrap());
    let wg = values(gpu.seg1.linear.weight.val().grad(&gg).unwrap());
    let d = max_rel(&wg, &wc);
    assert!(d < 1e-2, "seg1 weight gradients differ by {d}");
    let cpu = cpu.valid();
    let gpu = gpu.valid();
    let ic = cpu.forward(cloud::<CpuBackend>(1, 2048, 2, &Default::default()));
    let ig = gpu.forward(cloud::<CudaBackend>(1, 2048, 2, &Default::default()));
    let d = max_rel(&values(ig.semantic_logits), &values(ic.semantic_logits));
    assert!(d < 1e-3, "inference logits differ by {d}");
}
