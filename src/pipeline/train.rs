//! Train a run folder (docs/MODEL.md §7): the batched merge environment of
//! the config, its validator, the SAC loop of `sac::trainer`, on a thread
//! pool of the requested size; and `train.json`, the run's summary.

use super::with_threads;
use crate::env::BatchEnv;
use crate::error::Result;
use crate::sac::resume::{RESUME, RESUME_NEXT};
use crate::sac::{trainer, PhaseTimes, TrainOptions, Validation};
use crate::Config;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;
use std::time::Instant;

/// What a finished training run reports.
#[derive(Debug, Clone)]
pub struct TrainSummary {
    /// Path of the policy to evaluate (the validated best, else the final
    /// checkpoint).
    pub checkpoint: PathBuf,
    /// Step and score of the validated best policy.
    pub best: Option<(u64, Validation)>,
    /// Wall time of the whole run, environment creation included \[s].
    pub wall_s: f64,
    /// Wall time per phase of the training loop \[s].
    pub times: PhaseTimes,
}

/// Train `cfg` (approach, steps, envs, seed from `cfg.run`) into
/// `opts.run_dir` on `threads` workers (0 = all cores).
pub fn train_run(cfg: &Config, threads: usize, opts: &TrainOptions) -> Result<TrainSummary> {
    let t0 = Instant::now();
    let resume_bytes = match opts.resume {
        true => [RESUME, RESUME_NEXT]
            .iter()
            .filter_map(|f| std::fs::metadata(opts.run_dir.join(f)).ok())
            .map(|m| m.len())
            .max()
            .unwrap_or(0),
        false => 0,
    };
    crate::mem::ensure_fits(&super::memory::train(cfg, resume_bytes))?;
    let report = with_threads(threads, || -> Result<trainer::TrainReport> {
        let _lock = match opts.lock {
            true => {
                crate::fsio::create_dir_all(&opts.run_dir)?;
                Some(crate::lock::RunLock::take(&opts.run_dir)?)
            }
            false => None,
        };
        let mut env = BatchEnv::new(cfg, cfg.run.envs, cfg.run.seed)?;
        let mut validate = crate::eval::validator(cfg)?;
        trainer::train_validated(&mut env, cfg, opts, Some(&mut validate))
    })??;
    Ok(TrainSummary {
        checkpoint: report.policy.clone(),
        best: report.best,
        wall_s: t0.elapsed().as_secs_f64(),
        times: report.times,
    })
}

/// `train.json` of a sweep run: what was trained and how long it took.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainRecord {
    /// The policy that was evaluated (absent for the sweep's fake executor).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub checkpoint: Option<String>,
    /// Training budget [env steps].
    pub steps: u64,
    /// Wall time of the run \[s].
    pub wall_s: f64,
    /// Wall time per phase \[s] (absent for the fake executor).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub phase_s: Option<PhaseSeconds>,
    /// Written by the sweep's fake executor (a testing aid).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fake: Option<bool>,
}

/// Wall time per phase of a training run \[s].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PhaseSeconds {
    pub env: f64,
    pub inference: f64,
    pub update: f64,
    pub validation: f64,
}

impl TrainRecord {
    /// The record of `summary`, a run of `steps` env steps.
    pub fn of(summary: &TrainSummary, steps: u64) -> Self {
        let t = &summary.times;
        TrainRecord {
            checkpoint: Some(summary.checkpoint.display().to_string()),
            steps,
            wall_s: summary.wall_s,
            phase_s: Some(PhaseSeconds {
                env: t.env_s,
                inference: t.inference_s,
                update: t.update_s,
                validation: t.validate_s,
            }),
            fake: None,
        }
    }
}
