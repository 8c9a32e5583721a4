//! The farm's commands: `uop coordinator`, `uop worker`, and `uop farm status|local`.

mod commits;
mod coordinator;
mod health;
mod local;
mod runtime;
mod status;
mod worker;

pub use coordinator::{run_coordinator, CoordinatorArgs};
pub use worker::{run_worker, WorkerArgs};

use anyhow::Result;
use clap::Subcommand;
use health::HealthArgs;
use local::LocalArgs;
use status::StatusArgs;
use std::process::ExitCode;

/// Subcommands of `uop farm`.
#[derive(Subcommand)]
pub enum FarmCommand {
    /// Show a running coordinator's progress.
    Status(StatusArgs),
    /// Run a coordinator and workers on this machine and leave a verified dataset.
    Local(Box<LocalArgs>),
    /// Ask a gRPC health endpoint (the probes' `grpc.health.v1`) whether it is serving.
    Health(HealthArgs),
}

/// Runs a `uop farm` subcommand.
pub fn run_farm(cmd: FarmCommand) -> Result<ExitCode> {
    match cmd {
        FarmCommand::Status(a) => status::run(a),
        FarmCommand::Local(a) => local::run(*a),
        FarmCommand::Health(a) => health::run(a),
    }
}
