//! `batchsim config`: print the effective config as TOML.

use crate::cli::ConfigArgs;
use anyhow::Result;
use std::process::ExitCode;

pub fn run(args: ConfigArgs) -> Result<ExitCode> {
    print!("{}", args.common.load()?.to_toml());
    Ok(ExitCode::SUCCESS)
}
