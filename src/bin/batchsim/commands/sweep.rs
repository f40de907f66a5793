//! `batchsim sweep PLAN`: list a plan's runs, or run one shard of them into
//! an output folder (docs/SWEEPS.md). Exit code 2 on bad input, 1 when some
//! runs failed (the others still ran), 0 otherwise.

use crate::cli::SweepArgs;
use anyhow::{Context, Result};
use batchsim::sweep::runner::{run_sweep, SweepOptions};
use batchsim::sweep::{FakeExecutor, Plan, RealExecutor, RunExecutor, Shard};
use std::io::{IsTerminal, Write};
use std::process::ExitCode;

pub fn run(args: SweepArgs) -> Result<ExitCode> {
    let plan = Plan::from_file(&args.plan)?;
    let runs = plan.expand()?;
    if args.list {
        let text = if args.json {
            serde_json::to_string_pretty(&runs)? + "\n"
        } else {
            let mut t = String::new();
            for r in &runs {
                let axes: Vec<String> = r.axes.iter().map(|(k, v)| format!(" {k}={v}")).collect();
                t += &format!(
                    "{:>4}  {}  approach={} seed={}{}\n",
                    r.index,
                    r.id,
                    r.approach,
                    r.seed,
                    axes.concat()
                );
            }
            t
        };
        // A closed pipe (`| head`) is not an error.
        match std::io::stdout().lock().write_all(text.as_bytes()) {
            Err(e) if e.kind() != std::io::ErrorKind::BrokenPipe => return Err(e.into()),
            _ => {}
        }
        if !args.json {
            eprintln!("{} runs", runs.len());
        }
        return Ok(ExitCode::SUCCESS);
    }
    let out = args
        .out
        .context("give --out DIR to run the sweep, or --list to print its runs")?;
    anyhow::ensure!(args.jobs >= 1, "--jobs must be at least 1");
    let shard = Shard::resolve(args.shard.as_deref(), args.shards, &|k| {
        std::env::var(k).ok()
    })?;
    if let Ok(id) = std::env::var("SLURM_ARRAY_TASK_ID") {
        if args.shard.is_none() && shard.count == 1 && id.trim() != "0" {
            eprintln!(
                "warning: Slurm array task {id} is the only task of its array, so it runs every \
                 run of the plan (shard 0/1); to run one shard of an earlier array again, pass \
                 --shard K/N"
            );
        }
    }
    let opts = SweepOptions {
        out: out.clone(),
        shard,
        jobs: args.jobs,
        threads: args.threads,
        resume_incomplete: args.resume_incomplete,
        progress: !args.quiet && std::io::stderr().is_terminal(),
    };
    let fake = FakeExecutor::from_env();
    let exec: &dyn RunExecutor = match &fake {
        Some(f) => {
            eprintln!("note: BATCHSIM_SWEEP_FAKE=1: using the fake executor (testing aid)");
            f
        }
        None => &RealExecutor,
    };
    let outcome = run_sweep(&plan, &runs, &opts, exec)?;
    println!(
        "shard {shard}: {} runs — {} done, {} already complete, {} failed; results in {}",
        outcome.runs.len(),
        outcome.done(),
        outcome.skipped(),
        outcome.failed(),
        out.display()
    );
    if outcome.failed() > 0 {
        eprintln!(
            "error: {} runs failed (see error.txt in their folders)",
            outcome.failed()
        );
        return Ok(ExitCode::from(1));
    }
    Ok(ExitCode::SUCCESS)
}
