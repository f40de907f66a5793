//! placeholder
use anyhow::Result;
use std::process::ExitCode;
pub fn run(_a: crate::cli::VehicleArgs) -> Result<ExitCode> { anyhow::bail!("not yet") }
