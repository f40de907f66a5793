//! Subcommands: glue between the CLI and the library; no model logic here.

use crate::cli::{Cli, Command, CommonArgs};
use crate::config::{Approach, Config};
use anyhow::Result;
use std::process::ExitCode;

pub mod bench_sac;
pub mod config;
pub mod traffic;
pub mod vehicle;

/// Dispatch one parsed command line.
pub fn run(cli: Cli) -> Result<ExitCode> {
    match cli.command {
        Command::Config(a) => config::run(a),
        Command::Vehicle(a) => vehicle::run(a),
        Command::Traffic(a) => traffic::run(a),
        Command::BenchSac(a) => bench_sac::run(a),
    }
}

/// The effective config of a command: defaults, `--config`, `--set`, `--approach`.
pub fn load_config(common: &CommonArgs) -> Result<Config> {
    let mut sets = common.sets.clone();
    if let Some(a) = &common.approach {
        Approach::parse(a)?;
        sets.push(format!("run.approach=\"{a}\""));
    }
    Ok(Config::load(common.config.as_deref(), &sets)?)
}
