//! Subcommands: glue between the CLI and the library; no model logic here.

use crate::cli::{Cli, Command, CommonArgs};
use crate::config::{Approach, Config};
use anyhow::Result;
use std::process::ExitCode;

pub mod bench;
pub mod bench_sac;
pub mod config;
pub mod episode;
pub mod eval;
pub mod plot;
pub mod report;
pub mod reproduce;
pub mod sweep;
pub mod traffic;
pub mod train;
pub mod vehicle;

/// Dispatch one parsed command line.
pub fn run(cli: Cli) -> Result<ExitCode> {
    match cli.command {
        Command::Config(a) => config::run(a),
        Command::Vehicle(a) => vehicle::run(a),
        Command::Traffic(a) => traffic::run(a),
        Command::Train(a) => train::run(a),
        Command::Bench(a) => bench::run(a),
        Command::Sweep(a) => sweep::run(a),
        Command::Report(a) => report::run(a),
        Command::Eval(a) => eval::run(a),
        Command::Episode(a) => episode::run(a),
        Command::Plot(a) => plot::run(a),
        Command::Reproduce(a) => reproduce::run(a),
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

/// Run `f` on a rayon pool of `threads` workers (0 = one per core).
pub fn with_threads<T: Send>(threads: usize, f: impl FnOnce() -> T + Send) -> Result<T> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()?;
    Ok(pool.install(f))
}
