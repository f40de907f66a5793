//! `batchsim reproduce`: the paper's study, both rewards, every approach and
//! seed, into one folder with `REPORT.md` and `report.json` (docs/MODEL.md
//! §7–§9); the pipeline is `pipeline::reproduce`, wired here to the real
//! trainer and checkpoint loader.

use crate::cli::ReproduceArgs;
use anyhow::Result;
use batchsim::pipeline::reproduce::{reproduce, ReproduceOptions};
use batchsim::pipeline::train_run;
use batchsim::sac::TrainOptions;
use batchsim::sweep::Shard;
use batchsim::{Approach, Config};
use std::process::ExitCode;

pub fn run(args: ReproduceArgs) -> Result<ExitCode> {
    // The approach narrows the study; every run sets its own.
    let cfg = args.common.load()?;
    let approaches = match args.approach {
        Some(a) => vec![Approach::from(a)],
        None => Approach::ALL.to_vec(),
    };
    anyhow::ensure!(args.jobs >= 1, "--jobs must be at least 1");
    let shard = Shard::resolve(args.shard.as_deref(), None, &|k| std::env::var(k).ok())?;
    let opts = ReproduceOptions {
        out: args.out.clone(),
        approaches,
        seeds: args.seeds,
        steps: args.steps,
        eval_steps: args.eval_steps,
        eval_seed: args.eval_seed,
        shard,
        jobs: args.jobs,
        threads: args.threads,
        resume_incomplete: args.resume_incomplete,
        quiet: args.quiet,
        command: command_line(),
    };
    let train =
        |cfg: &Config, threads: usize, opts: &TrainOptions| Ok(train_run(cfg, threads, opts)?);
    let s = reproduce(&cfg, &opts, &train, &batchsim::policy::from_checkpoint)?;
    for n in &s.notes {
        eprintln!("note: {n}");
    }
    match &s.report {
        Some(md) => println!("{} ({} runs, {:.1} s)", md.display(), s.planned, s.wall_s),
        None => eprintln!(
            "{} of {} runs complete: run the same command again (or the other shards) to finish \
             the study and write its report",
            s.complete, s.planned
        ),
    }
    if !s.failed.is_empty() {
        eprintln!(
            "error: {} runs failed (see error.txt in their folders under {}/runs)",
            s.failed.len(),
            args.out.display()
        );
        return Ok(ExitCode::from(1));
    }
    Ok(ExitCode::SUCCESS)
}

/// The command as typed (program name shortened to `batchsim`).
fn command_line() -> String {
    let mut words: Vec<String> = std::env::args().skip(1).collect();
    words.insert(0, "batchsim".into());
    words.join(" ")
}
