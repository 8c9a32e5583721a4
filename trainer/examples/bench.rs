//! `uop bench train` and `uop bench infer` without the rest of the `uop` binary (it builds only
//! the trainer's dependencies): `cargo run --release -p uop-trainer --example bench -- train 8 8`
//! times training steps of batch 8 in micro-batches of 8 (2048 points, k 40, 2 timed steps after
//! one warm-up); `... -- infer` times inference of one 2048-point cloud.

use uop_trainer::run::{bench_inference, bench_network, bench_train, DeviceKind};
use uop_trainer::train::TrainConfig;

fn mean(t: &[f64]) -> f64 {
    t.iter().sum::<f64>() / t.len().max(1) as f64
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let arg =
        |i: usize, default: usize| args.get(i).and_then(|a| a.parse().ok()).unwrap_or(default);
    let mut cfg = TrainConfig::default();
    match args.first().map(String::as_str) {
        Some("infer") => {
            let t = bench_inference(&cfg, 2048, 6);
            let n = bench_network(&cfg, 2048, 6);
            println!(
                "inference per cloud (CPU, 2048 points, k 40, {} rayon threads): mean {:.1} ms; network alone {:.1} ms",
                rayon::current_num_threads(),
                mean(&t[1..]),
                mean(&n[1..])
            );
        }
        _ => {
            cfg.data.batch_size = arg(1, 8);
            cfg.micro_batch = arg(2, 8);
            let steps = arg(3, 2);
            let t = bench_train(&cfg, steps + 1, DeviceKind::Cpu).expect("cpu backend");
            println!(
                "train step, Cpu, batch {} (micro-batches of {}) x 2048 points, k 40, {} rayon threads: first (warm-up) {:.3} s; {} steps mean {:.3} s",
                cfg.data.batch_size,
                cfg.micro_batch,
                rayon::current_num_threads(),
                t[0],
                steps,
                mean(&t[1..])
            );
        }
    }
}
