//! Validated policy selection during training (`run.validate_every`; the
//! practice of Stable-Baselines3's `EvalCallback` with a best-model path).
//!
//! Every `run.validate_every` environment steps after learning has started,
//! and at the end, the trainer hands its learner to a validator — for the
//! merge environment `eval::validate`: the evaluated policy (the actor
//! average when there is one) acting deterministically for
//! `run.validate_episodes` episodes of traffic of seed
//! `config::validation_seed(run.seed)`, never a test seed. A [`Tracker`]
//! writes one row per validation to `validation.csv` and keeps the best
//! learner so far — fewest failures (collisions + stops) per episode, then
//! highest mean return — as `best.safetensors`, the run's policy for
//! evaluation. The best one's score travels in the checkpoint's metadata, so
//! `--resume` goes on with the same best, and rows written after the last
//! checkpoint by a killed run are dropped.
//!
//! Why: single checkpoints 25 000 steps apart differ by an order of
//! magnitude in collision rate (0 to 53 collisions per 12 000 test
//! episodes late in a co-opt run), and a checkpoint's count on validation
//! traffic predicts its count on test traffic.

use super::learner::Learner;
use crate::error::{Error, Result};
use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};

/// File name of the validated best learner inside the run folder.
pub const BEST: &str = "best.safetensors";
/// File name of the validation log inside the run folder.
pub const CSV: &str = "validation.csv";

/// The outcome of one validation.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Validation {
    pub episodes: u64,
    pub collisions: u64,
    pub stops: u64,
    /// Mean undiscounted episodic reward.
    pub mean_return: f64,
}

/// Something that validates a learner's policy.
pub type Validator<'a> = dyn FnMut(&Learner) -> Result<Validation> + 'a;

impl Validation {
    /// Collisions + stops.
    pub fn failures(&self) -> u64 {
        self.collisions + self.stops
    }

    /// Strictly better than `other`: a lower failure rate, or the same rate
    /// and a higher mean return.
    pub fn better_than(&self, other: &Validation) -> bool {
        // Rates compared exactly by cross-multiplication (u128: no overflow).
        let a = u128::from(self.failures()) * u128::from(other.episodes.max(1));
        let b = u128::from(other.failures()) * u128::from(self.episodes.max(1));
        a < b || (a == b && self.mean_return > other.mean_return)
    }

    fn to_meta(self, step: u64, m: &mut BTreeMap<String, String>) {
        m.insert("validation.best_step".into(), step.to_string());
        m.insert("validation.episodes".into(), self.episodes.to_string());
        m.insert("validation.collisions".into(), self.collisions.to_string());
        m.insert("validation.stops".into(), self.stops.to_string());
        m.insert(
            "validation.mean_return_bits".into(),
            self.mean_return.to_bits().to_string(),
        );
    }

    /// The best validation recorded in a checkpoint's metadata, if any.
    pub fn from_meta(m: &BTreeMap<String, String>) -> Option<(u64, Validation)> {
        let get = |k: &str| m.get(k)?.parse::<u64>().ok();
        Some((
            get("validation.best_step")?,
            Validation {
                episodes: get("validation.episodes")?,
                collisions: get("validation.collisions")?,
                stops: get("validation.stops")?,
                mean_return: f64::from_bits(get("validation.mean_return_bits")?),
            },
        ))
    }
}

/// Validation schedule, log and best learner of one training run.
pub struct Tracker {
    every: u64,
    next: u64,
    last_step: Option<u64>,
    best: Option<(u64, Validation)>,
    csv: std::fs::File,
    csv_path: PathBuf,
    best_path: PathBuf,
}

impl Tracker {
    /// Open the run folder's log (fresh, or continued after `env_step` when
    /// resuming from a checkpoint with metadata `resumed`).
    pub fn open(
        dir: &Path,
        every: u64,
        env_step: u64,
        resumed: Option<&BTreeMap<String, String>>,
    ) -> Result<Self> {
        let csv_path = dir.join(CSV);
        let resumed_at = resumed.map(|_| env_step);
        if resumed_at.is_none() {
            // A fresh run must not leave an older run's best behind.
            Self::clear(dir)?;
        }
        let csv = super::train_log::open_log(
            &csv_path,
            "env_step,episodes,collisions,stops,collision_rate,stop_rate,mean_return,best",
            resumed_at,
        )?;
        Ok(Self {
            every,
            next: super::train_log::next_on_grid(env_step, every),
            last_step: None,
            best: resumed.and_then(Validation::from_meta),
            csv,
            csv_path,
            best_path: dir.join(BEST),
        })
    }

    /// Remove an older run's best and log from a run folder that a fresh
    /// run without validation now uses.
    pub fn clear(dir: &Path) -> Result<()> {
        for p in [dir.join(BEST), dir.join(CSV)] {
            if p.exists() {
                std::fs::remove_file(&p).map_err(|e| Error::io(&p, e))?;
            }
        }
        Ok(())
    }

    /// True when the policy at `env_step` is to be validated: on the grid
    /// (or at the end of the run) once learning has started.
    pub fn due(&mut self, env_step: u64, end: bool, learning_started: bool) -> bool {
        let on_grid = env_step >= self.next;
        while self.next <= env_step {
            self.next += self.every.max(1);
        }
        learning_started && (on_grid || end) && self.last_step != Some(env_step)
    }

    /// Log a validation of `learner` at `env_step`; save it as the best when
    /// it is better than the best so far. Returns true when it is the best.
    pub fn record(&mut self, env_step: u64, v: Validation, learner: &Learner) -> Result<bool> {
        self.last_step = Some(env_step);
        let best = self.best.is_none_or(|(_, b)| v.better_than(&b));
        if best {
            self.best = Some((env_step, v));
            let mut m = BTreeMap::new();
            m.insert("train.env_step".into(), env_step.to_string());
            v.to_meta(env_step, &mut m);
            learner.save_with(&self.best_path, &m)?;
        }
        let n = v.episodes.max(1) as f64;
        // One write per row (see `train_log`).
        let line = format!(
            "{env_step},{},{},{},{:.6},{:.6},{:.6},{}\n",
            v.episodes,
            v.collisions,
            v.stops,
            v.collisions as f64 / n,
            v.stops as f64 / n,
            v.mean_return,
            best as u8
        );
        self.csv
            .write_all(line.as_bytes())
            .map_err(|e| Error::io(&self.csv_path, e))?;
        self.csv.flush().map_err(|e| Error::io(&self.csv_path, e))?;
        Ok(best)
    }

    /// Flush the log's rows to the disk (`fsync`).
    pub fn sync(&self) -> Result<()> {
        self.csv
            .sync_data()
            .map_err(|e| Error::io(&self.csv_path, e))
    }

    /// The best validation so far, into a checkpoint's metadata (resume).
    pub fn meta(&self, m: &mut BTreeMap<String, String>) {
        if let Some((step, v)) = self.best {
            v.to_meta(step, m);
        }
    }

    /// Step and score of the best validation so far.
    pub fn best(&self) -> Option<(u64, Validation)> {
        self.best
    }

    /// The best learner's file, once there is one.
    pub fn best_path(&self) -> Option<&Path> {
        self.best.map(|_| self.best_path.as_path())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn v(episodes: u64, collisions: u64, stops: u64, mean_return: f64) -> Validation {
        Validation {
            episodes,
            collisions,
            stops,
            mean_return,
        }
    }

    #[test]
    fn fewer_failures_per_episode_win_then_return() {
        assert!(v(100, 1, 0, 0.0).better_than(&v(100, 2, 0, 0.9)));
        assert!(v(100, 0, 1, 0.0).better_than(&v(100, 1, 1, 0.9)));
        // Rates, not counts: 2 in 200 equals 1 in 100; then the return decides.
        assert!(v(200, 2, 0, 0.6).better_than(&v(100, 1, 0, 0.5)));
        assert!(!v(200, 2, 0, 0.5).better_than(&v(100, 1, 0, 0.5)));
        assert!(!v(100, 1, 0, 0.5).better_than(&v(100, 0, 0, 0.1)));
    }

    #[test]
    fn best_round_trips_through_metadata() {
        let b = v(20_000, 3, 1, -0.123456789);
        let mut m = BTreeMap::new();
        b.to_meta(75_000, &mut m);
        assert_eq!(Validation::from_meta(&m), Some((75_000, b)));
        assert_eq!(Validation::from_meta(&BTreeMap::new()), None);
    }
}
