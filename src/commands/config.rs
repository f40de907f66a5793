//! `batchsim config`: print the effective config as TOML.

use crate::cli::ConfigArgs;
use anyhow::Result;
use std::process::ExitCode;

pub fn run(args: ConfigArgs) -> Result<ExitCode> {
    let cfg = super::load_config(&args.common)?;
    print!("{}", cfg.to_toml());
    Ok(ExitCode::SUCCESS)
}
