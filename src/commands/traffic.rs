//! placeholder
use anyhow::Result;
use std::process::ExitCode;
pub fn run(_a: crate::cli::TrafficArgs) -> Result<ExitCode> { anyhow::bail!("not yet") }
