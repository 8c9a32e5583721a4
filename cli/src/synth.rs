//! `uop synth`: procedural meshes.

use anyhow::{Context, Result};
use clap::Args;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Args)]
pub struct SynthArgs {
    /// Output directory (created if missing); gets NAME.obj files and synth.json, or with
    /// --categories one folder per category and split.json.
    #[arg(long)]
    pub out: PathBuf,
    /// Number of objects (the default stream of 15 kinds).
    #[arg(long, default_value_t = 100, conflicts_with = "categories")]
    pub count: u64,
    /// Seed: the same seed and index always give the same mesh.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Write the category split of the paper's Table III instead (Upright-Net's scheme): 22
    /// categories, 15 seen (bed, bench, bottle, bowl, bus, cabinet, camera, cap, car, chair,
    /// jar, laptop, mug, printer, table) and 7 unseen (basket, helicopter, lamp, pot,
    /// skateboard, sofa, tower), --train and --eval objects of each, as
    /// OUT/CATEGORY/CATEGORY_NNN.obj with OUT/split.json listing each object's category,
    /// group, side of the split and parameters.
    #[arg(long)]
    pub categories: bool,
    /// With --categories: training objects per category (indices 0..TRAIN).
    #[arg(long, default_value_t = uop_synth::TRAIN_PER_CATEGORY, requires = "categories")]
    pub train: usize,
    /// With --categories: evaluation objects per category (the indices after the training ones).
    #[arg(long, default_value_t = uop_synth::EVAL_PER_CATEGORY, requires = "categories")]
    pub eval: usize,
}

pub fn run(a: SynthArgs) -> Result<ExitCode> {
    if a.categories {
        anyhow::ensure!(
            a.train + a.eval > 0,
            "--train and --eval are both 0: nothing to write"
        );
        anyhow::ensure!(
            a.train + a.eval <= 1000,
            "--train + --eval must be at most 1,000 per category (the files are numbered in 3 digits)"
        );
        let split = uop_synth::write_category_split(&a.out, a.train, a.eval, a.seed)
            .with_context(|| format!("writing the category split to {}", a.out.display()))?;
        eprintln!(
            "wrote {} meshes in {} categories ({} train + {} eval each) to {}, listed in {}",
            split.objects.len(),
            uop_synth::Category::ALL.len(),
            a.train,
            a.eval,
            a.out.display(),
            split.manifest.display()
        );
        return Ok(ExitCode::SUCCESS);
    }
    anyhow::ensure!(a.count > 0, "--count must be at least 1");
    anyhow::ensure!(a.count <= 10_000_000, "--count must be at most 10,000,000");
    let paths = uop_synth::write_dataset(&a.out, a.count, a.seed)
        .with_context(|| format!("writing meshes to {}", a.out.display()))?;
    eprintln!("wrote {} meshes to {}", paths.len(), a.out.display());
    Ok(ExitCode::SUCCESS)
}
