//! `batchsim train`: SAC on the batched merge environment (issue 4). Glue
//! only: the environment is `env::BatchEnv`, the loop `sac::trainer::train`.

use crate::cli::TrainArgs;
use crate::env::BatchEnv;
use crate::sac::{trainer, Backend, TrainOptions};
use crate::Config;
use anyhow::{bail, Context, Result};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

/// Options of one training run.
#[derive(Debug, Clone)]
pub struct TrainRun {
    /// Run folder (config.toml, training.csv, checkpoint.safetensors).
    pub out: PathBuf,
    /// Worker threads (0 = all cores).
    pub threads: usize,
    /// Continue from the folder's last checkpoint.
    pub resume: bool,
    /// No progress bar.
    pub quiet: bool,
    /// Keep `resume.bin` (replay + environments, ≈ 114 MB at the defaults)
    /// after the run finished, so that it can be extended with `--resume`.
    /// Sweeps and `reproduce` drop it: their finished runs are final.
    pub keep_resume_state: bool,
}

/// What a finished training run reports.
#[derive(Debug, Clone)]
pub struct TrainSummary {
    /// Path of the policy to evaluate (the validated best, else the final
    /// checkpoint).
    pub checkpoint: PathBuf,
    /// Step and score of the validated best policy.
    pub best: Option<(u64, crate::sac::Validation)>,
    /// Wall time of the whole run [s].
    pub wall_s: f64,
    /// Wall time per phase [s]: env, inference, update, validation.
    pub phase_s: [f64; 4],
}

/// Train `cfg` (approach, steps, envs, seed from `cfg.run`) into `run.out`.
pub fn train_run(cfg: &Config, run: &TrainRun) -> Result<TrainSummary> {
    let mut opts = TrainOptions::new(&run.out);
    opts.resume = run.resume;
    opts.quiet = run.quiet;
    opts.keep_resume_state = run.keep_resume_state;
    train_with(cfg, run.threads, &opts)
}

fn train_with(cfg: &Config, threads: usize, opts: &TrainOptions) -> Result<TrainSummary> {
    let t0 = Instant::now();
    let report = super::with_threads(threads, || -> Result<trainer::TrainReport> {
        let mut env = BatchEnv::new(cfg, cfg.run.envs, cfg.run.seed)?;
        let mut validate = crate::eval::validator(cfg)?;
        Ok(trainer::train_validated(
            &mut env,
            cfg,
            opts,
            Some(&mut validate),
        )?)
    })??;
    let t = &report.times;
    Ok(TrainSummary {
        checkpoint: report.policy.clone(),
        best: report.best,
        wall_s: t0.elapsed().as_secs_f64(),
        phase_s: [t.env_s, t.inference_s, t.update_s, t.validate_s],
    })
}

pub fn run(args: TrainArgs) -> Result<ExitCode> {
    let mut sets = Vec::new();
    if let Some(n) = args.envs {
        if n == 0 {
            bail!("--envs must be at least 1");
        }
        sets.push(format!("run.envs={n}"));
    }
    if let Some(s) = args.steps {
        sets.push(format!("run.steps={s}"));
    }
    if let Some(s) = args.seed {
        sets.push(format!("run.seed={s}"));
    }
    if let Some(u) = args.updates_per_step {
        sets.push(format!("sac.updates_per_step={u}"));
    }
    let mut common = args.common.clone();
    common.sets.extend(sets);
    let cfg = super::load_config(&common)?;
    let backend = Backend::parse(&args.backend)?;
    let out = args.out.clone().unwrap_or_else(|| {
        PathBuf::from(format!("runs/{}-seed{}", cfg.run.approach, cfg.run.seed))
    });
    let mut opts = TrainOptions::new(&out);
    opts.backend = backend;
    opts.resume = args.resume;
    opts.quiet = args.quiet;
    opts.checkpoint_every = args.checkpoint_every;
    opts.keep_checkpoints = args.keep_checkpoints;
    let s = train_with(&cfg, args.threads, &opts)
        .with_context(|| format!("training into {}", out.display()))?;
    let [env_s, inf_s, upd_s, val_s] = s.phase_s;
    eprintln!(
        "done in {:.1} s (env {env_s:.1} s, inference {inf_s:.1} s, update {upd_s:.1} s, validation {val_s:.1} s); policy {}",
        s.wall_s,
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
