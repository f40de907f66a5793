//! `batchsim reproduce`: train, evaluate and report every approach and seed
//! of the study into one folder with `REPORT.md` (docs/MODEL.md §7–§9); the
//! pipeline is `pipeline::reproduce`, wired here to the real trainer and
//! checkpoint loader.

use crate::cli::ReproduceArgs;
use anyhow::Result;
use batchsim::pipeline::reproduce::{reproduce, ReproduceOptions};
use batchsim::pipeline::train_run;
use batchsim::Approach;
use std::process::ExitCode;

pub fn run(args: ReproduceArgs) -> Result<ExitCode> {
    let cfg = args.common.load()?;
    let approaches = match args.common.approach {
        Some(a) => vec![Approach::from(a)],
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
    let train = |cfg: &batchsim::Config, threads: usize, opts: &batchsim::sac::TrainOptions| {
        Ok(train_run(cfg, threads, opts)?)
    };
    let s = reproduce(&cfg, &opts, &train, &batchsim::policy::from_checkpoint)?;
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
