//! `uop synth`: procedural meshes.

use anyhow::{Context, Result};
use clap::Args;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Args)]
pub struct SynthArgs {
    /// Output directory (created if missing); gets NAME.obj files and synth.json.
    #[arg(long)]
    pub out: PathBuf,
    /// Number of objects.
    #[arg(long, default_value_t = 100)]
    pub count: u64,
    /// Seed: the same seed and index always give the same mesh.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

pub fn run(a: SynthArgs) -> Result<ExitCode> {
    anyhow::ensure!(a.count > 0, "--count must be at least 1");
    anyhow::ensure!(a.count <= 10_000_000, "--count must be at most 10,000,000");
    let paths = uop_synth::write_dataset(&a.out, a.count, a.seed)
        .with_context(|| format!("writing meshes to {}", a.out.display()))?;
    eprintln!("wrote {} meshes to {}", paths.len(), a.out.display());
    Ok(ExitCode::SUCCESS)
}
