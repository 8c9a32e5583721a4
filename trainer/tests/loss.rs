//! The discriminative loss against a hand-computed value, and its gradient against finite
//! differences.

use burn::backend::{Autodiff, Flex};
use burn::prelude::*;
use uop_trainer::loss::{discriminative_loss, semantic_cross_entropy, InstanceTargets, LossConfig};

// burn's flex backend computes in f32; tolerances below are set for it.
type F64 = Flex;
type AdF64 = Autodiff<F64>;

fn emb<B: Backend>(v: Vec<f64>, shape: [usize; 3], device: &B::Device) -> Tensor<B, 3> {
    let v: Vec<f32> = v.into_iter().map(|x| x as f32).collect();
    Tensor::from_data(TensorData::new(v, shape), device)
}

fn value<B: Backend>(t: Tensor<B, 1>) -> f64 {
    t.into_scalar().elem::<f64>()
}

#[test]
fn discriminative_loss_matches_a_hand_computed_value() {
    let device = Default::default();
    let cfg = LossConfig::default();
    // Instance 0 at (0,0) and (2,0): mean (1,0), both 1 away, pull (1 − 0.5)² = 0.25 each →
    // 0.25. Instance 7 at (1,1) alone: 0. Var = (0.25 + 0) / 2 = 0.125.
    // Means 1 apart: push (2·1.5 − 1)² = 4 per ordered pair → dist = 8 / 2 = 4.
    // Reg = (|(1,0)| + |(1,1)|) / 2 = (1 + √2) / 2. The unlabelled point takes no part.
    let e = emb::<F64>(
        vec![0.0, 0.0, 2.0, 0.0, 1.0, 1.0, 9.0, -9.0],
        [1, 4, 2],
        &device,
    );
    let t = InstanceTargets::<F64>::new(&[vec![0, 0, 7, -1]], &device);
    let want = 0.125 + 4.0 + 0.001 * (1.0 + 2f64.sqrt()) / 2.0;
    let got = value(discriminative_loss(e.clone(), &t, &cfg));
    assert!((got - want).abs() < 1e-5, "{got} vs {want}");

    // A second cloud without instances contributes zero; the loss is a mean over clouds.
    let e2 = emb::<F64>(
        vec![
            0.0, 0.0, 2.0, 0.0, 1.0, 1.0, 9.0, -9.0, 5.0, 5.0, 1.0, 2.0, 3.0, 4.0, 0.0, 0.0,
        ],
        [2, 4, 2],
        &device,
    );
    let t2 = InstanceTargets::<F64>::new(&[vec![0, 0, 7, -1], vec![-1; 4]], &device);
    let got2 = value(discriminative_loss(e2, &t2, &cfg));
    assert!((got2 - want / 2.0).abs() < 1e-5, "{got2}");

    // Centres farther apart than 2·δ_d and points within δ_v: only the regulariser remains.
    let e3 = emb::<F64>(vec![0.0, 0.0, 0.2, 0.0, 4.0, 0.0], [1, 3, 2], &device);
    let t3 = InstanceTargets::<F64>::new(&[vec![1, 1, 2]], &device);
    let got3 = value(discriminative_loss(e3, &t3, &cfg));
    assert!((got3 - 0.001 * (0.1 + 4.0) / 2.0).abs() < 1e-5, "{got3}");
}

#[test]
fn cross_entropy_matches_a_hand_computed_value() {
    let device = Default::default();
    let logits = emb::<F64>(vec![0.0, 0.0, 2.0, 0.0], [1, 2, 2], &device);
    let targets = emb::<F64>(vec![1.0, 0.0, 0.0, 1.0], [1, 2, 2], &device);
    // −(ln ½ + ln(1 / (1 + e²))) / 2.
    let want = (2f64.ln() + (1.0 + 2f64.exp()).ln()) / 2.0;
    let got = value(semantic_cross_entropy(logits, targets));
    assert!((got - want).abs() < 1e-6, "{got} vs {want}");
}

#[test]
fn discriminative_gradient_matches_finite_differences() {
    let device = Default::default();
    let cfg = LossConfig::default();
    let (b, n, d) = (2, 7, 3);
    // Fixed pseudo-random embeddings spread so that every hinge is active and away from its kink.
    let mut x = Vec::new();
    let mut s = 12345u64;
    for _ in 0..b * n * d {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        x.push(((s >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 3.0);
    }
    let labels = vec![vec![0, 0, 0, 1, 1, 2, -1], vec![3, 3, 5, 5, 5, 5, -1]];
    let t_ad = InstanceTargets::<AdF64>::new(&labels, &device);
    let input = emb::<AdF64>(x.clone(), [b, n, d], &device).require_grad();
    let loss = discriminative_loss(input.clone(), &t_ad, &cfg);
    let grads = loss.backward();
    let g: Vec<f64> = input
        .grad(&grads)
        .unwrap()
        .into_data()
        .to_vec::<f32>()
        .unwrap()
        .into_iter()
        .map(f64::from)
        .collect();

    let t = InstanceTargets::<F64>::new(&labels, &device);
    let f = |v: Vec<f64>| {
        value(discriminative_loss(
            emb::<F64>(v, [b, n, d], &device),
            &t,
            &cfg,
        ))
    };
    // f32 central differences: step large enough that rounding (~1e-7 × loss / h) stays small.
    let h = 2e-3;
    let mut worst = 0f64;
    for i in 0..x.len() {
        let mut up = x.clone();
        let mut dn = x.clone();
        up[i] += h;
        dn[i] -= h;
        let fd = (f(up) - f(dn)) / (2.0 * h);
        worst = worst.max((fd - g[i]).abs() / (0.05 + fd.abs().max(g[i].abs())));
        // The unlabelled points get exactly no gradient.
        if i / d % n == n - 1 {
            assert_eq!(g[i], 0.0);
        }
    }
    assert!(worst < 5e-3, "worst gradient error {worst}");
    assert!(g.iter().any(|v| v.abs() > 1e-3));
}
