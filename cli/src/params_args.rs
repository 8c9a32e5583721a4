//! Labelling parameters from a TOML file and flags (flags win).

use anyhow::{Context, Result};
use clap::{Args, ValueEnum};
use std::path::PathBuf;
use uop_labeler::params::OrientationSampling;
use uop_labeler::Params;

#[derive(Clone, Copy, ValueEnum)]
pub enum Sampling {
    /// Roll, pitch, yaw each at 0°, 45°, …, 315° (512 drops).
    EulerGrid,
    /// Down directions spread uniformly over the sphere, random yaw (`--drops` of them).
    Sphere,
}

#[derive(Args, Clone, Default)]
pub struct ParamArgs {
    /// TOML file with labelling parameters (any field of the parameter set; see README).
    #[arg(long, value_name = "FILE")]
    pub params: Option<PathBuf>,
    /// Seed for every random choice.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Largest bounding-box side after normalisation, metres [default: 0.2].
    #[arg(long, value_name = "M", conflicts_with = "keep_units")]
    pub target_size: Option<f64>,
    /// Keep the source units (taken as metres) instead of normalising the size.
    #[arg(long)]
    pub keep_units: bool,
    /// Density, kg/m³ [default: 500].
    #[arg(long)]
    pub density: Option<f64>,
    /// How drop orientations are chosen [default: euler-grid].
    #[arg(long, value_enum)]
    pub sampling: Option<Sampling>,
    /// Number of drops with `--sampling sphere` [default: 512].
    #[arg(long)]
    pub drops: Option<usize>,
    /// Table tilt for verification, degrees [default: 10].
    #[arg(long, value_name = "DEG")]
    pub tilt_deg: Option<f64>,
    /// Physics time step, seconds [default: 1/240].
    #[arg(long)]
    pub dt: Option<f64>,
    /// Step limit of a drop [default: 2400].
    #[arg(long)]
    pub max_steps: Option<usize>,
    /// Window L of the instability measure, steps [default: 48].
    #[arg(long)]
    pub window: Option<usize>,
    /// Rest threshold ε₁ [default: 2e-5].
    #[arg(long)]
    pub eps_rest: Option<f64>,
    /// Tilt threshold ε₂ [default: 2e-5].
    #[arg(long)]
    pub eps_tilt: Option<f64>,
    /// Friction coefficient [default: 0.5].
    #[arg(long)]
    pub friction: Option<f64>,
    /// Surface samples for support labels [default: 10000].
    #[arg(long)]
    pub surface_points: Option<usize>,
}

impl ParamArgs {
    pub fn resolve(&self) -> Result<Params> {
        let mut p = match &self.params {
            Some(path) => {
                let text = std::fs::read_to_string(path)
                    .with_context(|| format!("cannot read parameter file {}", path.display()))?;
                Params::from_toml(&text)
                    .with_context(|| format!("in parameter file {}", path.display()))?
            }
            None => Params::default(),
        };
        macro_rules! set {
            ($($f:ident),*) => { $( if let Some(v) = self.$f { p.$f = v; } )* };
        }
        set!(
            seed,
            density,
            drops,
            tilt_deg,
            dt,
            max_steps,
            window,
            eps_rest,
            eps_tilt,
            friction,
            surface_points
        );
        if let Some(s) = self.target_size {
            p.target_size = Some(s);
        }
        if self.keep_units {
            p.target_size = None;
        }
        if let Some(s) = self.sampling {
            p.orientation_sampling = match s {
                Sampling::EulerGrid => OrientationSampling::EulerGrid,
                Sampling::Sphere => OrientationSampling::Sphere,
            };
        }
        p.validate()?;
        Ok(p)
    }
}
