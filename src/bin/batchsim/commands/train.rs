//! `batchsim train`: SAC on the batched merge environment into a run folder
//! (`pipeline::train_run`; docs/MODEL.md §7).

use crate::cli::TrainArgs;
use anyhow::{Context, Result};
use batchsim::pipeline::policy::ConfigSource;
use batchsim::pipeline::train_run;
use batchsim::sac::resume::RESUME;
use batchsim::sac::trainer::CHECKPOINT;
use batchsim::sac::TrainOptions;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

pub fn run(args: TrainArgs) -> Result<ExitCode> {
    if args.envs == Some(0) {
        anyhow::bail!("--envs must be at least 1");
    }
    let mut cfg = load(&args, args.common.source())?;
    let out = args.out.clone().unwrap_or_else(|| {
        PathBuf::from(format!("runs/{}-seed{}", cfg.run.approach, cfg.run.seed))
    });
    // A resumed run starts from the config it was trained with (the library
    // refuses a resume whose config differs from it but for run.steps).
    let saved = out.join("config.toml");
    if args.resume && args.common.file.config.is_none() {
        if saved.is_file() {
            let mut source = args.common.source();
            source.file = Some(saved);
            cfg = load(&args, source)?;
        } else if let Some(f) = trained_file(&out) {
            // Without it the run would continue under the built-in defaults.
            anyhow::bail!(
                "cannot resume {}: it holds {f} but no config.toml (the config the run was \
                 trained with); restore it, or give that config with --config FILE",
                out.display()
            );
        }
    }
    if !args.resume {
        // A finished or interrupted run is continued with --resume, never
        // silently replaced.
        if let Some(f) = trained_file(&out) {
            anyhow::bail!(
                "{} already holds a trained run ({f}): continue it with --resume, or give \
                 another --out (or remove the folder)",
                out.display()
            );
        }
    }
    let opts = TrainOptions {
        backend: args.backend.into(),
        resume: args.resume,
        quiet: args.quiet,
        checkpoint_every: args.checkpoint_every,
        keep_checkpoints: args.keep_checkpoints,
        // One writer per run folder: a second train on it is refused.
        lock: true,
        ..TrainOptions::new(&out)
    };
    if cfg.sac.learning_starts as u64 >= cfg.run.steps && !args.quiet {
        eprintln!(
            "note: sac.learning_starts = {} ≥ run.steps = {}: no SAC update runs, the policy \
             saved is the untrained one",
            cfg.sac.learning_starts, cfg.run.steps
        );
    }
    let s = train_run(&cfg, args.threads, &opts)
        .with_context(|| format!("training into {}", out.display()))?;
    let t = &s.times;
    eprintln!(
        "done in {:.1} s (env {:.1} s, inference {:.1} s, update {:.1} s, validation {:.1} s); policy {}",
        s.wall_s,
        t.env_s,
        t.inference_s,
        t.update_s,
        t.validate_s,
        s.checkpoint.display()
    );
    if let Some((step, v)) = s.best {
        eprintln!(
            "validated best at env step {step}: {} collisions, {} stops in {} validation episodes, mean return {:.4}",
            v.collisions, v.stops, v.episodes, v.mean_return
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// The file that shows `out` holds a trained or interrupted run: its
/// checkpoint or its resume state.
fn trained_file(out: &Path) -> Option<&'static str> {
    [CHECKPOINT, RESUME]
        .into_iter()
        .find(|f| out.join(f).exists())
}

/// The config of `source` with the command's typed options applied.
fn load(args: &TrainArgs, source: ConfigSource) -> batchsim::Result<batchsim::Config> {
    source.load_with(|cfg| {
        if let Some(n) = args.envs {
            cfg.run.envs = n;
        }
        if let Some(s) = args.steps {
            cfg.run.steps = s;
        }
        if let Some(s) = args.seed {
            cfg.run.seed = s;
        }
        if let Some(u) = args.updates_per_step {
            cfg.sac.updates_per_step = u;
        }
    })
}
