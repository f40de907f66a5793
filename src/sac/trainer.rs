//! The SAC training loop (docs/MODEL.md §7; CleanRL `sac_continuous_action.py`)
//! over any [`VecEnv`]: uniform-random actions for the first
//! `learning_starts` environment steps, then stochastic policy actions;
//! `updates_per_step` gradient updates per environment step (one `env.step`
//! of N environments is N environment steps). Writes into the run folder
//! `config.toml`, `training.csv` and `checkpoint.safetensors` (atomic;
//! intervals and end), the latter with the step counters and random streams
//! (optimiser state is part of every checkpoint). With each checkpoint the
//! rest of the run's state — replay buffer, environments, recent episodes —
//! goes to `resume.bin` (`super::resume`; the two are written as one pair,
//! `train_state::Run::save`, and carry checksums), so `--resume`
//! continues bit-identically to an uninterrupted run: same checkpoint bytes,
//! same `training.csv` rows but for the timing column (rows logged after the
//! checkpoint by a killed run are dropped on resume). Without a matching
//! `resume.bin` (older run folder) resume restarts replay and environments
//! and warns that the continuation is not bit-identical.
//! With `keep_resume_state` off (sweeps, `reproduce`) the final save writes
//! no `resume.bin` and removes the last interval one.
//! A non-finite loss stops the run with an error and leaves the last good
//! checkpoint untouched. With a validator ([`train_validated`]) the policy
//! is validated every `run.validate_every` steps and at the end, and the best
//! is kept as `best.safetensors` (`super::validation`).
//!
//! The loop is a sequence of named steps: collect (`train_state::Run::collect`),
//! update (`Run::update`), log (`train_log::Log::row`), validate, checkpoint
//! (`Run::save`).

use super::learner::{Backend, UpdateStats};
use super::resume::{RESUME, RESUME_NEXT};
use super::train_log::{next_on_grid, progress_bar, Log};
use super::train_state::{summary, Paths, Run};
use super::validation::{Tracker, Validation, Validator, BEST, CSV};
use crate::config::Config;
use crate::error::{Error, Result};
use crate::vecenv::VecEnv;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// File name of the latest checkpoint inside the run folder.
pub const CHECKPOINT: &str = "checkpoint.safetensors";
/// Episodes averaged for the reported reward and rates.
pub const RECENT: usize = 100;

/// How to run training (the config holds the hyper-parameters).
#[derive(Debug, Clone)]
pub struct TrainOptions {
    /// Run folder (created if missing).
    pub run_dir: PathBuf,
    /// Update / inference backend.
    pub backend: Backend,
    /// Continue from `run_dir/checkpoint.safetensors`.
    pub resume: bool,
    /// No progress bar and no summary on stderr.
    pub quiet: bool,
    /// Environment steps between checkpoints (0 = only at the end).
    pub checkpoint_every: u64,
    /// Keep a copy of every interval checkpoint in `run_dir/checkpoints/`.
    pub keep_checkpoints: bool,
    /// Leave `resume.bin` beside the final checkpoint, so that a finished run
    /// can be extended with `resume`. When false the final save writes none
    /// and removes the interval one (sweeps, `reproduce`: their runs are final).
    pub keep_resume_state: bool,
    /// Environment steps between rows of `training.csv`.
    pub log_every: u64,
    /// Total environment steps; `None` = `cfg.run.steps`.
    pub steps: Option<u64>,
    /// Hold the run folder's lock (`crate::lock::RunLock`) while training,
    /// after every check of `pipeline::train_run`: a second writer is
    /// refused (`train`; a sweep locks its runs' folders itself).
    pub lock: bool,
}

impl TrainOptions {
    /// Defaults for `run_dir`: fused, fresh, 50 000-step checkpoints, 10 000-step log rows.
    pub fn new(run_dir: impl Into<PathBuf>) -> Self {
        Self {
            run_dir: run_dir.into(),
            backend: Backend::Fused,
            resume: false,
            quiet: false,
            checkpoint_every: 50_000,
            keep_checkpoints: false,
            keep_resume_state: true,
            log_every: 10_000,
            steps: None,
            lock: false,
        }
    }
}

/// Wall time per phase \[s].
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PhaseTimes {
    pub env_s: f64,
    pub inference_s: f64,
    pub update_s: f64,
    /// Validations of the policy (`super::validation`).
    pub validate_s: f64,
    pub total_s: f64,
}

/// What a finished run reports.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TrainReport {
    pub env_steps: u64,
    pub updates: u64,
    pub episodes: u64,
    /// Mean episodic reward of the last [`RECENT`] episodes.
    pub recent_reward: f64,
    pub success_rate: f64,
    pub collision_rate: f64,
    pub stop_rate: f64,
    pub last: UpdateStats,
    pub times: PhaseTimes,
    pub checkpoint: PathBuf,
    /// The policy to evaluate: `best.safetensors` when the run was
    /// validated (`super::validation`), else the final checkpoint.
    pub policy: PathBuf,
    /// Step and score of the validated best policy.
    pub best: Option<(u64, Validation)>,
}

/// Copy the checkpoint just written to `checkpoints/step-<env_step>.safetensors`.
fn keep_copy(ckpt: &Path, env_step: u64) -> Result<()> {
    let dir = ckpt.with_file_name("checkpoints");
    crate::fsio::create_dir_all(&dir)?;
    let to = dir.join(format!("step-{env_step:08}.safetensors"));
    let bytes = std::fs::read(ckpt).map_err(|e| Error::io(ckpt, e))?;
    crate::fsio::write_atomic(&to, &bytes)
}

/// Train a SAC agent on `env` with `cfg` (see the module header), without
/// validation.
pub fn train<E: VecEnv>(env: &mut E, cfg: &Config, opts: &TrainOptions) -> Result<TrainReport> {
    train_validated(env, cfg, opts, None)
}

/// The validation tracker of a run with a validator and a positive
/// `run.validate_every`; otherwise none, and a fresh run clears an older
/// run's best from the folder.
fn open_tracker(
    dir: &Path,
    cfg: &Config,
    validating: bool,
    env_step: u64,
    resumed: Option<&BTreeMap<String, String>>,
) -> Result<Option<Tracker>> {
    let every = cfg.run.validate_every;
    if validating && every > 0 {
        return Ok(Some(Tracker::open(dir, every, env_step, resumed)?));
    }
    if resumed.is_none() {
        Tracker::clear(dir)?;
    }
    Ok(None)
}

/// A resumed run continues under the config it was started with: `cfg` must
/// equal the run folder's `config.toml` but for `run.steps` (the budget a
/// resume may extend). A folder without one (nothing was trained) passes;
/// one that lacks a section the trainer writes is damaged and refused (an
/// empty file would read as the built-in defaults).
fn same_config_as_saved(dir: &Path, cfg: &Config) -> Result<()> {
    let path = dir.join("config.toml");
    let text = match std::fs::read_to_string(&path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(e) => return Err(Error::io(&path, e)),
    };
    // (A syntax error is reported by the parse below.)
    if let Ok(table) = text.parse::<toml::Table>() {
        let written = Config::default().to_table();
        if let Some(section) = written.keys().find(|s| !table.contains_key(*s)) {
            return Err(Error::Input(format!(
                "cannot resume {}: its config.toml has no [{section}] section, so it is not \
                 the file this run wrote (damaged or emptied?); restore it, or give the run's \
                 config with --config",
                dir.display()
            )));
        }
    }
    let mut saved = Config::from_toml_str(&text, &path.display().to_string())?;
    saved.run.steps = cfg.run.steps;
    match saved.first_difference(cfg) {
        None => Ok(()),
        Some((key, was, now)) => Err(Error::Input(format!(
            "cannot resume {}: `{key}` is {now} here but {was} in its config.toml; a resumed \
             run continues the config it was started with (only run.steps may grow): drop \
             the option that changes it, or train a new run folder",
            dir.display()
        ))),
    }
}

/// [`train`], validating the policy every `run.validate_every` environment
/// steps and at the end with `validator`, keeping the best
/// (`super::validation`; no validation when `run.validate_every` is 0).
pub fn train_validated<E: VecEnv>(
    env: &mut E,
    cfg: &Config,
    opts: &TrainOptions,
    mut validator: Option<&mut Validator<'_>>,
) -> Result<TrainReport> {
    let t_start = Instant::now();
    let s = &cfg.sac;
    let total = opts.steps.unwrap_or(cfg.run.steps);
    let dir = &opts.run_dir;
    crate::fsio::create_dir_all(dir)?;
    let paths = Paths::new(dir);
    // What a process killed in the middle of a write left (this run owns the folder).
    crate::fsio::remove_stale_temps(
        dir,
        &[
            CHECKPOINT,
            RESUME,
            RESUME_NEXT,
            BEST,
            CSV,
            "training.csv",
            "config.toml",
        ],
    );
    if opts.resume {
        same_config_as_saved(dir, cfg)?;
    }
    let batch = env.num_envs() as u64;
    let mut run = Run::new(env, cfg, opts)?;
    let resumed = match opts.resume {
        true => Some(run.restore(&paths)?),
        false => None,
    };
    if resumed.is_some() && total + batch <= run.c.env_step {
        // A budget no run that reached this checkpoint can have had.
        return Err(Error::Input(format!(
            "cannot resume {} with run.steps = {total}: it has trained {} env steps already; \
             a resume continues a run (give at least {})",
            dir.display(),
            run.c.env_step,
            run.c.env_step + 1 - batch
        )));
    }
    crate::fsio::write_atomic(&dir.join("config.toml"), cfg.to_toml().as_bytes())?;
    let mut log = Log::open(dir, opts.log_every, run.c.env_step, opts.resume)?;
    let bar = progress_bar(opts, total);
    bar.set_position(run.c.env_step);
    let mut tracker = open_tracker(
        dir,
        cfg,
        validator.is_some(),
        run.c.env_step,
        resumed.as_ref(),
    )?;
    let mut next_ckpt = next_on_grid(run.c.env_step, opts.checkpoint_every);
    let learning_starts = s.learning_starts as u64;
    while run.c.env_step < total {
        run.collect(learning_starts);
        if let Err(e) = run.update(s, &paths) {
            bar.abandon();
            return Err(e);
        }
        log.row(&run, total, &bar)?;
        let env_step = run.c.env_step;
        bar.set_position(env_step.min(total));
        if let (Some(t), Some(f)) = (&mut tracker, &mut validator) {
            if t.due(env_step, env_step >= total, env_step >= learning_starts) {
                let tv = Instant::now();
                let v = f(&run.learner)?;
                t.record(env_step, v, &run.learner)?;
                run.times.validate_s += tv.elapsed().as_secs_f64();
            }
        }
        if opts.checkpoint_every > 0 && env_step >= next_ckpt && env_step < total {
            save_with_logs(&mut run, &mut log, &tracker, &paths, true)?;
            if opts.keep_checkpoints {
                keep_copy(&paths.ckpt, env_step)?;
            }
            next_ckpt += opts.checkpoint_every;
        }
        if let Some(signal) = crate::stop::requested().filter(|_| env_step < total) {
            // Saved as a periodic checkpoint is, so that a resume continues
            // bit-identically.
            bar.abandon();
            save_with_logs(&mut run, &mut log, &tracker, &paths, true)?;
            return Err(stopped(signal, env_step, dir));
        }
    }
    save_with_logs(&mut run, &mut log, &tracker, &paths, opts.keep_resume_state)?;
    bar.finish_and_clear();
    run.times.total_s = t_start.elapsed().as_secs_f64();
    Ok(finish(run, paths, tracker, opts.quiet))
}

/// The stop asked for by `signal` (`crate::stop`) of a run saved at
/// `env_step` in `dir`: where it is and how to continue.
fn stopped(signal: i32, env_step: u64, dir: &Path) -> Error {
    Error::Stopped {
        signal,
        what: format!(
            "the run is saved at env step {env_step} in {} (checkpoint.safetensors, \
             resume.bin), from which a resume continues it bit-identically (train --resume; \
             sweep and reproduce --resume-incomplete)",
            dir.display()
        ),
    }
}

/// Save the checkpoint (with `resume.bin` when `keep_resume`), the logs'
/// rows put on disk first, so that a checkpoint never survives a power loss
/// that its rows do not.
fn save_with_logs<E: VecEnv>(
    run: &mut Run<'_, E>,
    log: &mut Log,
    tracker: &Option<Tracker>,
    paths: &Paths,
    keep_resume: bool,
) -> Result<()> {
    log.sync()?;
    tracker.as_ref().map_or(Ok(()), Tracker::sync)?;
    run.save(paths, tracker, keep_resume)
}

/// The report of a finished run (and its summary on stderr unless quiet).
fn finish<E: VecEnv>(
    run: Run<'_, E>,
    paths: Paths,
    tracker: Option<Tracker>,
    quiet: bool,
) -> TrainReport {
    let (c, times) = (run.c, run.times);
    if !quiet {
        eprintln!(
            "trained {} env steps, {} updates in {:.1} s (env {:.1} s, inference {:.1} s, update {:.1} s, validation {:.1} s)",
            c.env_step, c.updates, times.total_s, times.env_s, times.inference_s, times.update_s, times.validate_s
        );
    }
    let r = summary(&run.recent);
    let best = tracker.as_ref().and_then(|t| t.best());
    let policy = match tracker.as_ref().and_then(|t| t.best_path()) {
        Some(p) => p.to_path_buf(),
        None => paths.ckpt.clone(),
    };
    TrainReport {
        env_steps: c.env_step,
        updates: c.updates,
        episodes: c.episodes,
        recent_reward: r.reward,
        success_rate: r.success_rate,
        collision_rate: r.collision_rate,
        stop_rate: r.stop_rate,
        last: run.last,
        times,
        checkpoint: paths.ckpt,
        policy,
        best,
    }
}
