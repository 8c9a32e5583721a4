//! `uop`: the uop-farm command line.

mod bench;
mod complete;
mod dataset;
mod eval;
mod farm;
mod label;
mod params_args;
mod synth;
mod tls_args;
mod train;

use clap::{Parser, Subcommand};
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "uop",
    version,
    about = "Physics-labelled stable placement planes for object meshes (UOP-Sim style)",
    long_about = "Physics-labelled stable placement planes for object meshes (UOP-Sim style).\n\n\
        Typical use: `uop farm local` generates meshes and labels them with a local \
        coordinator and two workers into a verified MCAP dataset; `uop label MESH --json` \
        labels one mesh.\n\
        Logs go to stderr; set RUST_LOG=debug for more."
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Write deterministic procedural meshes (OBJ) of everyday shapes and hard cases.
    Synth(synth::SynthArgs),
    /// Label meshes: drop trials, stable planes, tilt verification, support points.
    Label(label::LabelArgs),
    /// Run the farm's coordinator: catalog, shards, leases, durable state, gRPC, metrics.
    Coordinator(Box<farm::CoordinatorArgs>),
    /// Run a farm worker: lease shards from a coordinator, label them, commit MCAP shards.
    Worker(farm::WorkerArgs),
    /// Farm status, or a whole local farm (coordinator + workers) on this machine.
    #[command(subcommand)]
    Farm(farm::FarmCommand),
    /// Inspect, verify, print and export MCAP dataset shards.
    #[command(subcommand)]
    Dataset(dataset::DatasetCommand),
    /// Evaluate placement methods (CHSA, BBF, RPF, UOP-Net, Upright-Net, CHSA on a completed
    /// cloud) in simulation: tables and plots.
    Eval(eval::EvalArgs),
    /// Train UOP-Net (or Upright-Net, or the completion network) on a dataset directory of MCAP
    /// shards.
    Train(train::TrainArgs),
    /// Chamfer distances of the completion network's clouds on a dataset's partial views.
    Complete(complete::CompleteArgs),
    /// Placement planes and rotation for a point cloud from a trained UOP-Net.
    Predict(train::PredictArgs),
    /// Choose a trained UOP-Net's inference setting (stable threshold, points, fallback, resting
    /// on the cloud's hull) on the validation split.
    Calibrate(train::CalibrateArgs),
    /// Benchmarks that print throughput figures.
    #[command(subcommand)]
    Bench(bench::BenchCommand),
}

// glibc's malloc was a fifth of the coordinator's CPU at a thousand workers (`perf` on `uop
// bench coordinator`: `_int_malloc`, `malloc_consolidate`, `_int_free`): every RPC allocates
// its messages, strings and buffers. mimalloc's thread-local free lists make that small.
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

/// mimalloc's `mi_option_purge_delay`: its index in `mi_option_e`, the same in the v2 and v3
/// headers (`libmimalloc-sys` names no constant for it).
const MI_OPTION_PURGE_DELAY: libmimalloc_sys::mi_option_t = 15;

/// How soon mimalloc gives freed memory back to the system, by command.
///
/// Training: at once instead of a second later (mimalloc v3's default). A training step frees
/// and allocates tensors of hundreds of megabytes within milliseconds, and the delay kept both
/// mapped (peak 2.07 GB against 1.74 GB at once, `uop bench train --batch-size 8 --points 2048
/// --k 40`).
///
/// Inference (`predict`, `eval`, `calibrate`, `complete`, `bench infer`): never. A view's
/// tensors are a few megabytes, freed and asked for again every few milliseconds; at once, or
/// even a second later, their pages went back and came again as fresh ones that the kernel
/// faulted in and zeroed: 3,309 page faults and 2,671 ms of CPU against 673 and 2,341 ms for
/// `uop predict` on 128 views (`perf stat -e page-faults,task-clock`), and a fifth of its CPU
/// when the delay was 0. What it keeps is its peak, about 150 MB.
fn purge_delay_ms(command: &Command) -> Option<std::os::raw::c_long> {
    match command {
        Command::Train(_) | Command::Bench(bench::BenchCommand::Train(_)) => Some(0),
        Command::Predict(_)
        | Command::Eval(_)
        | Command::Calibrate(_)
        | Command::Complete(_)
        | Command::Bench(bench::BenchCommand::Infer(_)) => Some(-1),
        _ => None,
    }
}

fn set_purge_delay(ms: std::os::raw::c_long) {
    // SAFETY: sets an integer option of the allocator; any value is valid for it (negative:
    // never purge).
    unsafe { libmimalloc_sys::mi_option_set(MI_OPTION_PURGE_DELAY, ms) }
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn")),
        )
        .init();
    let cli = Cli::parse();
    if let Some(ms) = purge_delay_ms(&cli.command) {
        set_purge_delay(ms);
    }
    let result = match cli.command {
        Command::Synth(a) => synth::run(a),
        Command::Label(a) => label::run(a),
        Command::Coordinator(a) => farm::run_coordinator(*a),
        Command::Worker(a) => farm::run_worker(a),
        Command::Farm(f) => farm::run_farm(f),
        Command::Dataset(d) => dataset::run(d),
        Command::Eval(a) => eval::run(a),
        Command::Train(a) => train::run_train(a),
        Command::Complete(a) => complete::run(a),
        Command::Predict(a) => train::run_predict(a),
        Command::Calibrate(a) => train::run_calibrate(a),
        Command::Bench(b) => bench::run(b),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_purge_delay_option_is_the_one_set() {
        use libmimalloc_sys::{mi_option_get, mi_option_set};
        // SAFETY: reads and sets integer options of the allocator.
        unsafe {
            // Its default in the mimalloc built (v3: 1,000 ms, `src/options.c`; no neighbour
            // of index 15 has it), then what `set_purge_delay` sets, read back.
            assert_eq!(mi_option_get(super::MI_OPTION_PURGE_DELAY), 1000);
            super::set_purge_delay(0);
            assert_eq!(mi_option_get(super::MI_OPTION_PURGE_DELAY), 0);
            super::set_purge_delay(-1);
            assert_eq!(mi_option_get(super::MI_OPTION_PURGE_DELAY), -1);
            mi_option_set(super::MI_OPTION_PURGE_DELAY, 1000);
        }
    }
}
