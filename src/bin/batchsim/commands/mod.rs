//! Subcommands: glue between the command line and the library; no model
//! logic here. Each turns its arguments (`crate::cli`) into the library's
//! typed options, calls the library, and prints a table or JSON.

use crate::cli::{Cli, Command};
use anyhow::Result;
use std::path::{Path, PathBuf};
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
    // The long jobs stop at their next checkpoint on SIGTERM or Ctrl-C
    // (batchsim::stop); every other command ends as the signal ends it.
    if matches!(
        cli.command,
        Command::Train(_) | Command::Sweep(_) | Command::Reproduce(_)
    ) {
        batchsim::stop::install_handlers();
    }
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

/// Refuse to write `out` (the value of `option`) over one of the files the
/// command reads (`inputs`; missing ones are skipped).
pub fn refuse_overwrite(out: &Path, inputs: &[PathBuf], option: &str) -> Result<()> {
    let Ok(o) = out.canonicalize() else {
        return Ok(()); // a new file is no input
    };
    for i in inputs {
        if i.canonicalize().is_ok_and(|i| i == o) {
            anyhow::bail!(
                "{option} {} is a file this command reads; write the output elsewhere",
                out.display()
            );
        }
    }
    Ok(())
}

/// Print `value` as the JSON every command prints with `--json`
/// (`fsio::json_text`: pretty, keys sorted).
pub fn print_json<T: serde::Serialize + ?Sized>(value: &T) {
    print!("{}", batchsim::fsio::json_text(value));
}
