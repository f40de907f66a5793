//! One run of the study (docs/MODEL.md §7–§8): train, then evaluate the
//! validated best and the final checkpoint on the run's test traffic, and a
//! seq-accel run's two checkpoints again with the power limits lifted
//! (`phev.limits = false`, the paper's test "without power limits").

use super::EVAL_ENVS;
use crate::eval::EvalOptions;
use crate::pipeline::{evaluate_into, TrainSummary};
use crate::policy::Policy;
use crate::sac::trainer::CHECKPOINT;
use crate::sac::TrainOptions;
use crate::sweep::plan::RunSpec;
use crate::sweep::{RunContext, RunExecutor};
use crate::{Approach, Config};
use anyhow::Context;
use std::path::Path;

/// The trainer: [`crate::pipeline::train_run`] for real runs; threads, then options.
pub type TrainFn<'a> =
    &'a (dyn Fn(&Config, usize, &TrainOptions) -> anyhow::Result<TrainSummary> + Sync);
/// The checkpoint loader: `policy::from_checkpoint` for real runs.
pub type LoadFn<'a> = &'a (dyn Fn(&Path, &Config) -> crate::Result<Box<dyn Policy>> + Sync);

/// The study's per-run work, for the sweep runner.
pub struct ReproduceExecutor<'a> {
    pub train: TrainFn<'a>,
    pub load: LoadFn<'a>,
}

/// The evaluations of a run folder: file stem, which checkpoint, limits.
pub const EVALS: [(&str, Checkpoint, bool); 4] = [
    ("eval", Checkpoint::Best, true),
    ("eval-final", Checkpoint::Final, true),
    ("eval-nolimits", Checkpoint::Best, false),
    ("eval-final-nolimits", Checkpoint::Final, false),
];

/// Which checkpoint of a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Checkpoint {
    /// The validated best (`best.safetensors`, else the final one).
    Best,
    /// The last one (`checkpoint.safetensors`).
    Final,
}

/// The test run of a study run: `eval_steps` steps of seed `k + eval_seed`.
pub fn test_options(spec: &RunSpec) -> EvalOptions {
    EvalOptions {
        episodes: spec.eval.episodes,
        steps: spec.eval.steps,
        seed: spec.seed.wrapping_add(spec.eval.seed_offset),
        envs: spec.eval.envs.unwrap_or(EVAL_ENVS),
        progress: false,
    }
}

/// `cfg` with the power limits lifted.
pub fn without_limits(cfg: &Config) -> crate::Result<Config> {
    let mut c = cfg.clone();
    c.phev.limits = false;
    c.validate()?;
    Ok(c)
}

impl RunExecutor for ReproduceExecutor<'_> {
    fn memory(&self, spec: &RunSpec) -> (u64, String) {
        crate::sweep::executor::train_eval_memory(spec)
    }

    fn run(&self, spec: &RunSpec, ctx: &RunContext<'_>) -> anyhow::Result<()> {
        let cfg = &spec.config;
        let summary = crate::sweep::executor::train_into(spec, ctx, self.train)?;
        let test = test_options(spec);
        let no_limits = without_limits(cfg);
        for (name, which, limits) in EVALS {
            if !limits && cfg.run.approach != Approach::SeqAccel {
                continue;
            }
            let ck = match which {
                Checkpoint::Best => summary.checkpoint.clone(),
                Checkpoint::Final => ctx.dir.join(CHECKPOINT),
            };
            let c = if limits {
                cfg
            } else {
                no_limits.as_ref().map_err(|e| anyhow::anyhow!("{e}"))?
            };
            let mut policy =
                (self.load)(&ck, c).with_context(|| format!("loading {}", ck.display()))?;
            evaluate_into(ctx.dir, name, c, policy.as_mut(), &ck, &test, ctx.threads)
                .with_context(|| format!("evaluating {name}"))?;
        }
        Ok(())
    }
}
