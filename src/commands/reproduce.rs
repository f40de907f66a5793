//! `batchsim reproduce`: train, evaluate and report every approach and seed
//! of the study into one folder with `REPORT.md` (docs/MODEL.md §7–§9); the
//! pipeline is `report::reproduce`, wired here to the real trainer and
//! checkpoint loader.

use crate::cli::CommonArgs;
use crate::report::reproduce::{reproduce, ReproduceOptions};
use crate::Approach;
use anyhow::Result;
use clap::Args;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Debug, Args)]
pub struct ReproduceArgs {
    #[command(flatten)]
    pub common: CommonArgs,
    /// Training seeds per approach (the paper trained each approach twice).
    #[arg(long, default_value_t = 2)]
    pub seeds: u64,
    /// Training budget per run [env steps] (paper: 1 000 000).
    #[arg(long, default_value_t = 1_000_000)]
    pub steps: u64,
    /// Test budget per run [env steps] (paper: 1 000 000).
    #[arg(long, default_value_t = 1_000_000)]
    pub eval_steps: u64,
    /// Seed of the test environments of training seed 0 (seed k uses this + k).
    #[arg(long, default_value_t = 1000)]
    pub eval_seed: u64,
    /// Worker threads (0 = all cores).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    /// Output folder.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// No progress bars.
    #[arg(long)]
    pub quiet: bool,
}

pub fn run(args: ReproduceArgs) -> Result<ExitCode> {
    let cfg = super::load_config(&args.common)?;
    let approaches = match &args.common.approach {
        Some(a) => vec![Approach::parse(a)?],
        None => Approach::ALL.to_vec(),
    };
    let opts = ReproduceOptions {
        out: args.out,
        approaches,
        seeds: args.seeds,
        steps: args.steps,
        eval_steps: args.eval_steps,
        eval_seed: args.eval_seed,
        threads: args.threads,
        quiet: args.quiet,
    };
    let s = reproduce(
        &cfg,
        &opts,
        &super::train::train_run,
        &crate::policy::from_checkpoint,
    )?;
    for n in &s.notes {
        eprintln!("note: {n}");
    }
    println!(
        "{} ({} runs, {:.1} s)",
        s.report.display(),
        s.runs.len(),
        s.wall_s
    );
    Ok(ExitCode::SUCCESS)
}
