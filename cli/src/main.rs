//! `uop`: the uop-farm command line.

mod bench;
mod dataset;
mod label;
mod params_args;
mod synth;

use clap::{Parser, Subcommand};
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "uop",
    version,
    about = "Physics-labelled stable placement planes for object meshes (UOP-Sim style)",
    long_about = "Physics-labelled stable placement planes for object meshes (UOP-Sim style).\n\n\
        Typical use: `uop synth --out meshes --count 100` makes procedural meshes, then \
        `uop label meshes --out labels.jsonl` labels every mesh on all cores.\n\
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
    /// Inspect, verify, print and export MCAP dataset shards.
    #[command(subcommand)]
    Dataset(dataset::DatasetCommand),
    /// Benchmarks that print throughput figures.
    #[command(subcommand)]
    Bench(bench::BenchCommand),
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
    let result = match cli.command {
        Command::Synth(a) => synth::run(a),
        Command::Label(a) => label::run(a),
        Command::Dataset(d) => dataset::run(d),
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
