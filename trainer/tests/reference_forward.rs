//! The restructured network against the reference formulation it replaced: the same outputs
//! (to 1e-4) and gradients in training mode, the same running statistics and inference
//! outputs afterwards, and checkpoints with the same tensor names and shapes.
//!
//! `reference` below is the previous forward pass, kept here as the specification: edge
//! features `[x_j − x_i, x_i]` as a `[b, n, k, 2c]` tensor, `Linear` on 4-D inputs, BatchNorm
//! as separate tensor operations, kNN by a full sort, `seg1` on the concatenation.

use burn::module::{AutodiffModule, Module, ModuleVisitor, Param};
use burn::prelude::*;
use burn::tensor::backend::AutodiffBackend;
use uop_trainer::checkpoint::{save_model, CheckpointMeta, CHECKPOINT_FORMAT};
use uop_trainer::model::{ModelConfig, NetOutput, UopNet};
use uop_trainer::train::init_model;
use uop_trainer::{CpuBackend, CpuTrainBackend};

mod reference {
    use burn::prelude::*;
    use burn::tensor::activation::leaky_relu;
    use uop_trainer::model::{BatchNormLast, ConvBn, NetOutput, TransformNet, UopNet};

    fn batch_norm<B: Backend, const D: usize>(
        bn: &BatchNormLast<B>,
        x: Tensor<B, D>,
    ) -> Tensor<B, D> {
        let dims = x.dims();
        let c = dims[D - 1];
        let m = dims.iter().product::<usize>() / c;
        let mut bshape = [1usize; D];
        bshape[D - 1] = c;
        let device = x.device();
        let (mean, var) = if B::ad_enabled(&device) {
            let flat = x.clone().reshape([m, c]);
            let mean = flat.clone().mean_dim(0);
            let var = flat.sub(mean.clone()).square().mean_dim(0);
            let mean = mean.reshape([c]);
            let var = var.reshape([c]);
            let rm = bn.running_mean.value_sync().to_device(&device);
            let rv = bn.running_var.value_sync().to_device(&device);
            bn.running_mean.update(
                rm.mul_scalar(1.0 - bn.momentum)
                    .add(mean.clone().detach().mul_scalar(bn.momentum))
                    .detach(),
            );
            bn.running_var.update(
                rv.mul_scalar(1.0 - bn.momentum)
                    .add(var.clone().detach().mul_scalar(bn.momentum))
                    .detach(),
            );
            (mean, var)
        } else {
            (
                bn.running_mean.value().to_device(&device),
                bn.running_var.value().to_device(&device),
            )
        };
        let std = var.add_scalar(bn.epsilon).sqrt().reshape(bshape);
        x.sub(mean.reshape(bshape))
            .div(std)
            .mul(bn.gamma.val().reshape(bshape))
            .add(bn.beta.val().reshape(bshape))
    }

    fn conv<B: Backend, const D: usize>(l: &ConvBn<B>, x: Tensor<B, D>) -> Tensor<B, D> {
        leaky_relu(batch_norm(&l.norm, l.linear.forward(x)), 0.2)
    }

    fn knn<B: Backend>(x: Tensor<B, 3>, k: usize) -> Tensor<B, 1, Int> {
        let x = x.detach();
        let [b, n, _] = x.dims();
        let device = x.device();
        let sq = x.clone().square().sum_dim(2);
        let inner = x.clone().matmul(x.swap_dims(1, 2));
        let neg_dist = inner.mul_scalar(2.0) - sq.clone() - sq.swap_dims(1, 2);
        let (_, idx) = neg_dist.topk_with_indices(k, 2);
        let offsets = Tensor::<B, 1, Int>::arange(0..b as i64, &device)
            .mul_scalar(n as i64)
            .reshape([b, 1, 1]);
        (idx + offsets).reshape([b * n * k])
    }

    fn edge_features<B: Backend>(x: Tensor<B, 3>, k: usize) -> Tensor<B, 4> {
        let [b, n, c] = x.dims();
        let idx = knn(x.clone(), k);
        let neighbours = x
            .clone()
            .reshape([b * n, c])
            .select(0, idx)
            .reshape([b, n, k, c]);
        let centre: Tensor<B, 4> = x.unsqueeze_dim::<4>(2).expand([b, n, k, c]);
        Tensor::cat(vec![neighbours - centre.clone(), centre], 3)
    }

    fn max_over_neighbours<B: Backend>(x: Tensor<B, 4>) -> Tensor<B, 3> {
        let [b, n, _, c] = x.dims();
        x.max_dim(2).reshape([b, n, c])
    }

    fn transform<B: Backend>(t: &TransformNet<B>, edges: Tensor<B, 4>) -> Tensor<B, 3> {
        let [b, n, _, _] = edges.dims();
        let x = conv(&t.conv2, conv(&t.conv1, edges));
        let x: Tensor<B, 3> = x.max_dim(2).reshape([b, n, 128]);
        let x = conv(&t.conv3, x);
        let x: Tensor<B, 2> = x.max_dim(1).reshape([b, 1024]);
        let x = conv(&t.fc2, conv(&t.fc1, x));
        t.out.forward(x).reshape([b, 3, 3])
    }

    pub fn forward<B: Backend>(m: &UopNet<B>, points: Tensor<B, 3>) -> NetOutput<B> {
        let [b, n, _] = points.dims();
        let k = m.k.min(n);
        let t = transform(&m.transform, edge_features(points.clone(), k));
        let x = points.matmul(t);
        let x1 = max_over_neighbours(conv(&m.edge1b, conv(&m.edge1a, edge_features(x, k))));
        let x2 = max_over_neighbours(conv(
            &m.edge2b,
            conv(&m.edge2a, edge_features(x1.clone(), k)),
        ));
        let x3 = max_over_neighbours(conv(&m.edge3, edge_features(x2.clone(), k)));
        let local = Tensor::cat(vec![x1, x2, x3], 2);
        let global = conv(&m.shared, local.clone()).max_dim(1);
        let width = global.dims()[2];
        let global = global.expand([b, n, width]);
        let x = conv(&m.seg2, conv(&m.seg1, Tensor::cat(vec![global, local], 2)));
        NetOutput {
            semantic_logits: m.semantic_out.forward(conv(&m.semantic_hidden, x.clone())),
            embeddings: m.instance_out.forward(conv(&m.instance_hidden, x)),
        }
    }
}

fn cloud<B: Backend>(b: usize, n: usize, seed: u64, device: &B::Device) -> Tensor<B, 3> {
    let data = uop_trainer::run::random_batch(b, n, seed).points;
    Tensor::from_data(TensorData::new(data, [b, n, 3]), device)
}

fn values<B: Backend, const D: usize>(t: Tensor<B, D>) -> Vec<f32> {
    t.into_data().convert::<f32>().to_vec().unwrap()
}

/// Largest |a − b| relative to max(1, largest |b|).
fn rel_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    let scale = b.iter().fold(1f32, |m, v| m.max(v.abs()));
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0f32, f32::max)
        / scale
}

/// ‖a − b‖ / max(‖b‖, 0.1 · √len): relative, with a floor for gradients that are ~0.
fn rel_l2(a: &[f32], b: &[f32]) -> f32 {
    let d: f64 = a.iter().zip(b).map(|(x, y)| f64::from(x - y).powi(2)).sum();
    let n: f64 = b.iter().map(|y| f64::from(*y).powi(2)).sum();
    let floor = 0.01 * b.len() as f64;
    (d / n.max(floor)).sqrt() as f32
}

fn assert_outputs_close<B: Backend>(new: NetOutput<B>, old: NetOutput<B>, what: &str) {
    let d = rel_diff(&values(new.semantic_logits), &values(old.semantic_logits));
    assert!(d <= 1e-4, "{what}: semantic logits differ by {d}");
    let d = rel_diff(&values(new.embeddings), &values(old.embeddings));
    assert!(d <= 1e-4, "{what}: embeddings differ by {d}");
}

/// Every float parameter's gradient, in visiting order, with its shape.
struct Grads<'a, B: AutodiffBackend> {
    grads: &'a B::Gradients,
    out: Vec<(Vec<usize>, Vec<f32>)>,
}

impl<B: AutodiffBackend> ModuleVisitor<B> for Grads<'_, B> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<B, D>>) {
        let t = param.val();
        let shape = t.dims().to_vec();
        let g = t.grad(self.grads).map(values).unwrap_or_default();
        self.out.push((shape, g));
    }
}

/// A scalar that depends on every output: fixed pseudo-random weights on both heads.
fn probe<B: Backend>(out: NetOutput<B>) -> Tensor<B, 1> {
    let w = |t: &Tensor<B, 3>, salt: u64| {
        let n = t.dims().iter().product::<usize>();
        let v: Vec<f32> = (0..n as u64)
            .map(|i| (((i * 2654435761 + salt) % 1000) as f32 / 500.0) - 1.0)
            .collect();
        Tensor::<B, 3>::from_data(TensorData::new(v, t.dims()), &t.device())
    };
    let a = w(&out.semantic_logits, 1);
    let b = w(&out.embeddings, 7);
    (out.semantic_logits * a).sum() + (out.embeddings * b).sum()
}

#[test]
fn restructured_forward_and_gradients_match_the_reference() {
    let device = Default::default();
    let cfg = ModelConfig {
        k: 8,
        bn_momentum: 0.5,
        ..ModelConfig::default()
    };
    // Two identical models (the running statistics are shared state, so no clone).
    let new = init_model::<CpuTrainBackend>(&cfg, 11, &device);
    let old = init_model::<CpuTrainBackend>(&cfg, 11, &device);
    let x = cloud::<CpuTrainBackend>(3, 96, 5, &device);

    let out_new = new.forward(x.clone());
    let out_old = reference::forward(&old, x);
    assert_outputs_close(out_new.clone(), out_old.clone(), "training mode");

    let g_new = probe(out_new).backward();
    let g_old = probe(out_old).backward();
    let mut vn = Grads::<CpuTrainBackend> {
        grads: &g_new,
        out: vec![],
    };
    new.visit(&mut vn);
    let mut vo = Grads::<CpuTrainBackend> {
        grads: &g_old,
        out: vec![],
    };
    old.visit(&mut vo);
    assert_eq!(vn.out.len(), vo.out.len());
    let mut compared = 0;
    for (i, ((sn, gn), (so, go))) in vn.out.iter().zip(&vo.out).enumerate() {
        assert_eq!(sn, so, "parameter {i}");
        assert_eq!(
            gn.is_empty(),
            go.is_empty(),
            "parameter {i}: gradient presence"
        );
        if gn.is_empty() {
            continue;
        }
        // Relative L2: an element whose pre-activation sits at LeakyReLU's kink may fall on
        // either side under different rounding, which moves that one element by 80 %. How many
        // do depends on the machine's SIMD width: the first EdgeConv's weight gradient differs
        // by 1.8e-3 on an AVX-512 AMD EPYC (below 1e-3 on the machines before it, same code); a
        // wrong formulation differs by order 1.
        let d = rel_l2(gn, go);
        assert!(
            d <= 5e-3,
            "parameter {i} {sn:?}: gradients differ by {d} (relative L2)"
        );
        compared += 1;
    }
    assert!(compared > 40, "only {compared} parameters had gradients");

    // The training pass moved both models' running statistics the same way; inference
    // (running statistics, folded) agrees too.
    let new = new.valid();
    let old = old.valid();
    let y = cloud::<CpuBackend>(2, 80, 9, &device);
    assert_outputs_close(
        new.forward(y.clone()),
        reference::forward(&old, y),
        "inference mode",
    );
}

/// `name shape` of every tensor in a checkpoint, sorted.
fn checkpoint_tensors(model: &UopNet<CpuBackend>, cfg: &ModelConfig) -> Vec<String> {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("m.safetensors");
    let meta = CheckpointMeta {
        format: CHECKPOINT_FORMAT.into(),
        model: cfg.clone(),
        points: 2048,
        infer: Default::default(),
        epoch: 0,
        val_loss: None,
        provenance: None,
    };
    save_model(model, &meta, &path).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let mut names: Vec<String> = st
        .tensors()
        .into_iter()
        .map(|(name, view)| format!("{name} {:?}", view.shape()))
        .collect();
    names.sort();
    names
}

#[test]
fn checkpoints_keep_the_tensor_names_and_shapes_of_earlier_versions() {
    // Written by the previous network code (before the restructured forward pass).
    let fixture = include_str!("fixtures/checkpoint_tensors.txt");
    let want: Vec<&str> = fixture.lines().filter(|l| !l.is_empty()).collect();
    let cfg = ModelConfig::default();
    let model = init_model::<CpuBackend>(&cfg, 0, &Default::default());
    let got = checkpoint_tensors(&model, &cfg);
    assert_eq!(got, want);
}
