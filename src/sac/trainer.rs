//! The SAC training loop (docs/MODEL.md §7; CleanRL `sac_continuous_action.py`)
//! over any [`VecEnv`]: uniform-random actions for the first
//! `learning_starts` environment steps, then stochastic policy actions;
//! `updates_per_step` gradient updates per environment step (one `env.step`
//! of N environments is N environment steps). Writes into the run folder
//! `config.toml`, `training.csv` and `checkpoint.safetensors` (atomic;
//! intervals and end), the latter with the step counters and random streams
//! (optimiser state is part of every checkpoint). Just before each checkpoint
//! the rest of the run's state — replay buffer, environments, recent
//! episodes — goes to `resume.bin` (`super::resume`), so `--resume`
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

use super::learner::{Backend, Learner, UpdateStats};
use super::replay::Replay;
use super::resume::{self, Loaded, RESUME};
use super::validation::{Tracker, Validation, Validator};
use crate::config::Config;
use crate::error::{Error, Result};
use crate::rng::{purpose_stream, uniform_in, Xoshiro256PlusPlus};
use crate::vecenv::{EpisodeLog, VecEnv};
use std::collections::{BTreeMap, VecDeque};
use std::io::Write;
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
        }
    }
}

/// Wall time per phase [s].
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

/// Mean reward and rates of the recent episodes.
fn summary(recent: &VecDeque<EpisodeLog>) -> (f64, f64, f64, f64) {
    let n = recent.len().max(1) as f64;
    let rate = |f: fn(&EpisodeLog) -> bool| recent.iter().filter(|e| f(e)).count() as f64 / n;
    let ret = recent.iter().map(|e| e.ret).sum::<f64>() / n;
    (
        ret,
        rate(|e| e.collision),
        rate(|e| e.stop),
        rate(|e| e.success),
    )
}

fn rng_json(g: &Xoshiro256PlusPlus) -> String {
    serde_json::to_string(g).expect("rng serialises")
}

fn rng_from(meta: &BTreeMap<String, String>, key: &str, path: &Path) -> Result<Xoshiro256PlusPlus> {
    let s = meta
        .get(key)
        .ok_or_else(|| Error::Input(format!("{}: no resume state `{key}`", path.display())))?;
    serde_json::from_str(s).map_err(|e| Error::Input(format!("{}: `{key}`: {e}", path.display())))
}

fn num<T: std::str::FromStr>(meta: &BTreeMap<String, String>, key: &str, path: &Path) -> Result<T> {
    meta.get(key)
        .and_then(|v| v.parse().ok())
        .ok_or_else(|| Error::Input(format!("{}: no resume state `{key}`", path.display())))
}

/// The first multiple of `every` after `x` (the log / checkpoint grid, so
/// a resumed run logs and saves where an uninterrupted one does).
pub(super) fn next_on_grid(x: u64, every: u64) -> u64 {
    (x / every.max(1) + 1) * every.max(1)
}

/// Drop the rows of `training.csv` logged after `env_step` (by a run killed
/// after its last checkpoint), so that the resumed run's rows follow on.
fn trim_csv(path: &Path, env_step: u64) -> Result<()> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let keep = |l: &&str| {
        l.split(',')
            .next()
            .and_then(|f| f.parse::<u64>().ok())
            .is_none_or(|s| s <= env_step)
    };
    let kept: Vec<&str> = text.lines().filter(keep).collect();
    if kept.len() < text.lines().count() {
        let mut out = kept.join("\n");
        out.push('\n');
        crate::sac::checkpoint::write_atomic(path, out.as_bytes())?;
    }
    Ok(())
}

/// Open a csv log of the run folder: fresh with its `header`, or — when
/// resuming at `resumed_at` and the file exists — trimmed to the rows up to
/// that step and appended to.
pub(super) fn open_log(
    path: &Path,
    header: &str,
    resumed_at: Option<u64>,
) -> Result<std::fs::File> {
    let append = match resumed_at {
        Some(step) if path.exists() => {
            trim_csv(path, step)?;
            true
        }
        _ => false,
    };
    let mut f = std::fs::OpenOptions::new()
        .create(true)
        .append(append)
        .write(true)
        .truncate(!append)
        .open(path)
        .map_err(|e| Error::io(path, e))?;
    if !append {
        writeln!(f, "{header}").map_err(|e| Error::io(path, e))?;
    }
    Ok(f)
}

/// Copy the checkpoint just written to `checkpoints/step-<env_step>.safetensors`.
fn keep_copy(ckpt: &Path, env_step: u64) -> Result<()> {
    let dir = ckpt.with_file_name("checkpoints");
    std::fs::create_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
    let to = dir.join(format!("step-{env_step:08}.safetensors"));
    std::fs::copy(ckpt, &to).map_err(|e| Error::io(&to, e))?;
    Ok(())
}

/// Train a SAC agent on `env` with `cfg` (see the module header), without
/// validation.
pub fn train<E: VecEnv>(env: &mut E, cfg: &Config, opts: &TrainOptions) -> Result<TrainReport> {
    train_validated(env, cfg, opts, None)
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
    let (n, od, ad) = (env.num_envs(), env.obs_dim(), env.act_dim());
    let s = &cfg.sac;
    let total = opts.steps.unwrap_or(cfg.run.steps);
    let seed = cfg.run.seed;
    let dir = &opts.run_dir;
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    let ckpt = dir.join(CHECKPOINT);
    let resume_path = dir.join(RESUME);
    let mut learner = Learner::new(cfg, od, ad, seed, opts.backend)?;
    let mut replay = Replay::new(od, ad, s.buffer_size, s.batch_size, seed);
    let mut act_rng = purpose_stream(seed, 0xa11d);
    let (mut env_step, mut updates, mut episodes, mut debt) = (0u64, 0u64, 0u64, 0f64);
    let mut recent: VecDeque<EpisodeLog> = VecDeque::with_capacity(RECENT);
    let mut last = UpdateStats::default();
    let mut resumed_meta = None;
    if opts.resume {
        if !ckpt.exists() {
            return Err(Error::Input(format!(
                "--resume: no checkpoint {} to resume from",
                ckpt.display()
            )));
        }
        let meta = learner.load(&ckpt)?;
        env_step = num(&meta, "train.env_step", &ckpt)?;
        updates = num(&meta, "train.updates", &ckpt)?;
        episodes = num(&meta, "train.episodes", &ckpt)?;
        debt = f64::from_bits(num(&meta, "train.update_debt_bits", &ckpt)?);
        learner.set_rng(rng_from(&meta, "train.rng.learner", &ckpt)?);
        replay.set_rng(rng_from(&meta, "train.rng.replay", &ckpt)?);
        act_rng = rng_from(&meta, "train.rng.actions", &ckpt)?;
        resumed_meta = Some(meta);
        let why = match resume::load(&resume_path, env_step, RECENT, &mut replay, env)? {
            Loaded::Restored(r) => {
                (recent, last) = (r.recent, r.last);
                None
            }
            Loaded::Missing => Some(format!("no {RESUME} beside the checkpoint")),
            Loaded::Stale { saved_step } => Some(format!(
                "{RESUME} is of env step {saved_step}, the checkpoint of {env_step}"
            )),
        };
        if let Some(why) = why {
            eprintln!(
                "warning: resuming {} at env step {env_step}: {why}; the replay buffer and \
                 environments start afresh, so the continuation is not bit-identical to an \
                 uninterrupted run",
                ckpt.display()
            );
        }
    }
    crate::sac::checkpoint::write_atomic(&dir.join("config.toml"), cfg.to_toml().as_bytes())?;
    let csv_path = dir.join("training.csv");
    let mut csv = open_log(
        &csv_path,
        "env_step,episodes,episodic_reward,critic_loss,actor_loss,alpha,collision_rate,stop_rate,success_rate,steps_per_s",
        opts.resume.then_some(env_step),
    )?;
    let io = |e| Error::io(&csv_path, e);
    let bar = if opts.quiet || !std::io::IsTerminal::is_terminal(&std::io::stderr()) {
        indicatif::ProgressBar::hidden()
    } else {
        let b = indicatif::ProgressBar::new(total);
        b.set_style(
            indicatif::ProgressStyle::with_template("{bar:30} {pos}/{len} {msg}")
                .expect("template"),
        );
        b
    };
    bar.set_position(env_step);
    let every = cfg.run.validate_every;
    let mut tracker = match (&validator, every) {
        (Some(_), 1..) => Some(Tracker::open(dir, every, env_step, resumed_meta.as_ref())?),
        _ => {
            if !opts.resume {
                Tracker::clear(dir)?;
            }
            None
        }
    };
    // The resume state first: a kill between the two writes leaves a stale
    // checkpoint beside a newer resume.bin, which resume detects by env_step.
    let save = |l: &Learner,
                env: &E,
                (env_step, updates, episodes, debt): (u64, u64, u64, f64),
                replay: &Replay,
                act_rng: &Xoshiro256PlusPlus,
                recent: &VecDeque<EpisodeLog>,
                last: &UpdateStats,
                tracker: &Option<Tracker>,
                with_resume: bool| {
        if with_resume {
            resume::save(&resume_path, env_step, recent, last, replay, env)?;
        } else if resume_path.exists() {
            std::fs::remove_file(&resume_path).map_err(|e| Error::io(&resume_path, e))?;
        }
        let mut m = BTreeMap::new();
        m.insert("train.env_step".into(), env_step.to_string());
        m.insert("train.updates".into(), updates.to_string());
        m.insert("train.episodes".into(), episodes.to_string());
        m.insert("train.update_debt_bits".into(), debt.to_bits().to_string());
        m.insert("train.rng.learner".into(), rng_json(l.rng()));
        m.insert("train.rng.replay".into(), rng_json(replay.rng()));
        m.insert("train.rng.actions".into(), rng_json(act_rng));
        if let Some(t) = tracker {
            t.meta(&mut m);
        }
        l.save_with(&ckpt, &m)
    };
    let (mut obs, mut act) = (vec![0f32; n * od], vec![0f32; n * ad]);
    let mut logs = Vec::with_capacity(n);
    let mut times = PhaseTimes::default();
    let (mut next_log, mut next_ckpt) = (
        next_on_grid(env_step, opts.log_every),
        next_on_grid(env_step, opts.checkpoint_every),
    );
    let (mut log_t, mut log_step) = (Instant::now(), env_step);
    while env_step < total {
        obs.copy_from_slice(env.observations());
        let t0 = Instant::now();
        if env_step < s.learning_starts as u64 {
            act.iter_mut()
                .for_each(|a| *a = uniform_in(&mut act_rng, -1.0, 1.0) as f32);
        } else {
            learner.act(&obs, n, false, &mut act);
        }
        let t1 = Instant::now();
        env.step(&act);
        let t2 = Instant::now();
        replay.push_env(&obs, &act, env);
        env.drain_episodes(&mut logs);
        episodes += logs.len() as u64;
        for l in logs.drain(..) {
            if recent.len() == RECENT {
                recent.pop_front();
            }
            recent.push_back(l);
        }
        env_step += n as u64;
        if env_step >= s.learning_starts as u64 && replay.len() >= s.batch_size {
            debt += n as f64 * s.updates_per_step;
            while debt >= 1.0 {
                // The next update's batch is drawn during this one when
                // another update follows before the replay changes.
                last = learner.update_then(&mut replay, debt >= 2.0);
                updates += 1;
                debt -= 1.0;
                if ![last.critic_loss, last.actor_loss, last.alpha_loss]
                    .iter()
                    .all(|x| x.is_finite())
                {
                    bar.abandon();
                    return Err(Error::Input(format!(
                        "non-finite loss at env step {env_step} (critic {}, actor {}, alpha {}); \
                         training stopped, last good checkpoint {} left intact",
                        last.critic_loss,
                        last.actor_loss,
                        last.alpha_loss,
                        ckpt.display()
                    )));
                }
            }
        }
        let t3 = Instant::now();
        times.inference_s += (t1 - t0).as_secs_f64();
        times.env_s += (t2 - t1).as_secs_f64();
        times.update_s += (t3 - t2).as_secs_f64();
        let (ret, coll, stop, succ) = summary(&recent);
        if env_step >= next_log || env_step >= total {
            let sps = (env_step - log_step) as f64 / log_t.elapsed().as_secs_f64().max(1e-9);
            writeln!(
                csv,
                "{env_step},{episodes},{ret:.6},{},{},{},{coll:.4},{stop:.4},{succ:.4},{sps:.1}",
                last.critic_loss, last.actor_loss, last.alpha
            )
            .map_err(io)?;
            bar.set_message(format!(
                "{sps:.0} steps/s  R {ret:.3}  coll {:.1}%  stop {:.1}%",
                coll * 100.0,
                stop * 100.0
            ));
            (log_t, log_step) = (Instant::now(), env_step);
            next_log += opts.log_every.max(1);
        }
        bar.set_position(env_step.min(total));
        if let (Some(t), Some(f)) = (&mut tracker, &mut validator) {
            if t.due(
                env_step,
                env_step >= total,
                env_step >= s.learning_starts as u64,
            ) {
                let tv = Instant::now();
                let v = f(&learner)?;
                t.record(env_step, v, &learner)?;
                times.validate_s += tv.elapsed().as_secs_f64();
            }
        }
        if opts.checkpoint_every > 0 && env_step >= next_ckpt && env_step < total {
            save(
                &learner,
                &*env,
                (env_step, updates, episodes, debt),
                &replay,
                &act_rng,
                &recent,
                &last,
                &tracker,
                true,
            )?;
            if opts.keep_checkpoints {
                keep_copy(&ckpt, env_step)?;
            }
            next_ckpt += opts.checkpoint_every;
        }
    }
    save(
        &learner,
        &*env,
        (env_step, updates, episodes, debt),
        &replay,
        &act_rng,
        &recent,
        &last,
        &tracker,
        opts.keep_resume_state,
    )?;
    csv.flush().map_err(io)?;
    bar.finish_and_clear();
    times.total_s = t_start.elapsed().as_secs_f64();
    let (ret, coll, stop, succ) = summary(&recent);
    if !opts.quiet {
        eprintln!(
            "trained {env_step} env steps, {updates} updates in {:.1} s (env {:.1} s, inference {:.1} s, update {:.1} s, validation {:.1} s)",
            times.total_s, times.env_s, times.inference_s, times.update_s, times.validate_s
        );
    }
    let best = tracker.as_ref().and_then(|t| t.best());
    let policy = match tracker.as_ref().and_then(|t| t.best_path()) {
        Some(p) => p.to_path_buf(),
        None => ckpt.clone(),
    };
    Ok(TrainReport {
        env_steps: env_step,
        updates,
        episodes,
        recent_reward: ret,
        success_rate: succ,
        collision_rate: coll,
        stop_rate: stop,
        last,
        times,
        checkpoint: ckpt,
        policy,
        best,
    })
}
