//! Helpers of the end-to-end suites under `tests/tests/`: the built `uop` binary, run as a user
//! runs it, and real coordinator and worker processes on loopback.
//!
//! These suites live in their own crate so that the CLI crate holds only its own tests, and so
//! that they can grow without each building against the CLI's internals: they see the farm
//! only through the binary, as a user or an operator does.

pub mod bin;
pub mod farm;

pub use bin::{uop, uop_bin, workspace_root};
