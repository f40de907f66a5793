//! `batchsim train`: SAC on the batched merge environment (issue 4).

use crate::Config;
use anyhow::Result;
use std::path::{Path, PathBuf};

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
}

/// What a finished training run reports.
#[derive(Debug, Clone)]
pub struct TrainSummary {
    /// Path of the final checkpoint.
    pub checkpoint: PathBuf,
    /// Wall time of the whole run [s].
    pub wall_s: f64,
    /// Wall time per phase [s]: env, inference, update.
    pub phase_s: [f64; 3],
}

/// Train `cfg` (approach, steps, envs, seed from `cfg.run`) into `run.out`.
pub fn train_run(_cfg: &Config, run: &TrainRun) -> Result<TrainSummary> {
    anyhow::bail!("{}: training is not wired yet", Path::new(&run.out).display())
}
