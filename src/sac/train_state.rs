//! The state of one training run and its named steps (docs/MODEL.md §7):
//! [`Run::collect`] one batch step of every environment into the replay
//! buffer, [`Run::update`] the gradient updates owed, [`Run::save`] the
//! checkpoint with the resume state, [`Run::restore`] both on `--resume`.
//! `super::trainer` strings them together.

use super::learner::{Learner, UpdateStats};
use super::replay::Replay;
use super::resume::{self, Loaded, RESUME, RESUME_NEXT};
use super::trainer::{PhaseTimes, TrainOptions, RECENT};
use super::validation::Tracker;
use crate::config::Config;
use crate::error::{Error, Result};
use crate::rng::{purpose_stream, uniform_in, Xoshiro256PlusPlus};
use crate::vecenv::{EpisodeLog, VecEnv};
use std::collections::{BTreeMap, VecDeque};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Mean reward and rates of the recent episodes.
/// Means over the recent episodes (the last [`RECENT`]).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub(super) struct Recent {
    /// Undiscounted episodic reward.
    pub(super) reward: f64,
    /// Of which the near-miss term.
    pub(super) near_miss: f64,
    pub(super) collision_rate: f64,
    pub(super) stop_rate: f64,
    pub(super) success_rate: f64,
}

pub(super) fn summary(recent: &VecDeque<EpisodeLog>) -> Recent {
    let n = recent.len().max(1) as f64;
    let rate = |f: fn(&EpisodeLog) -> bool| recent.iter().filter(|e| f(e)).count() as f64 / n;
    let mean = |f: fn(&EpisodeLog) -> f64| recent.iter().map(f).sum::<f64>() / n;
    Recent {
        reward: mean(|e| e.ret),
        near_miss: mean(|e| e.near_miss),
        collision_rate: rate(|e| e.collision),
        stop_rate: rate(|e| e.stop),
        success_rate: rate(|e| e.success),
    }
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

/// The counters a checkpoint carries.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct Counters {
    pub(super) env_step: u64,
    pub(super) updates: u64,
    pub(super) episodes: u64,
    /// Updates owed (fractional with `updates_per_step` < 1).
    pub(super) update_debt: f64,
}

/// Everything a run changes as it goes: the learner, its replay buffer and
/// action stream, the counters, the recent episodes, the scratch rows.
pub(super) struct Run<'a, E: VecEnv> {
    pub(super) env: &'a mut E,
    pub(super) learner: Learner,
    pub(super) replay: Replay,
    pub(super) act_rng: Xoshiro256PlusPlus,
    pub(super) c: Counters,
    pub(super) recent: VecDeque<EpisodeLog>,
    pub(super) last: UpdateStats,
    pub(super) obs: Vec<f32>,
    pub(super) act: Vec<f32>,
    pub(super) logs: Vec<EpisodeLog>,
    pub(super) times: PhaseTimes,
}

/// The run folder's files.
pub(super) struct Paths {
    pub(super) ckpt: PathBuf,
    pub(super) resume: PathBuf,
    /// The resume state of a checkpoint being committed (`RESUME_NEXT`).
    pub(super) next: PathBuf,
}

impl Paths {
    pub(super) fn new(dir: &Path) -> Self {
        Self {
            ckpt: dir.join(super::trainer::CHECKPOINT),
            resume: dir.join(RESUME),
            next: dir.join(RESUME_NEXT),
        }
    }
}

/// Checkpoint metadata keys naming the resume state saved with it.
const PAIR_STEP: &str = "resume.env_step";
const PAIR_SUM: &str = "resume.xxh3_64";

impl<'a, E: VecEnv> Run<'a, E> {
    pub(super) fn new(env: &'a mut E, cfg: &Config, opts: &TrainOptions) -> Result<Self> {
        let (n, od, ad) = (env.num_envs(), env.obs_dim(), env.act_dim());
        let (s, seed) = (&cfg.sac, cfg.run.seed);
        Ok(Self {
            env,
            learner: Learner::new(cfg, od, ad, seed, opts.backend)?,
            replay: Replay::new(od, ad, s.buffer_size, s.batch_size, seed),
            act_rng: purpose_stream(seed, crate::rng::tag::WARMUP_ACTIONS),
            c: Counters::default(),
            recent: VecDeque::with_capacity(RECENT),
            last: UpdateStats::default(),
            obs: vec![0f32; n * od],
            act: vec![0f32; n * ad],
            logs: Vec::with_capacity(n),
            times: PhaseTimes::default(),
        })
    }

    /// Continue from the checkpoint (and, when it matches, the resume
    /// state); returns the checkpoint's metadata.
    pub(super) fn restore(&mut self, paths: &Paths) -> Result<BTreeMap<String, String>> {
        let ckpt = &paths.ckpt;
        if !ckpt.exists() {
            return Err(Error::Input(format!(
                "--resume: no checkpoint {} to resume from",
                ckpt.display()
            )));
        }
        let meta = self.learner.load(ckpt)?;
        self.c = Counters {
            env_step: num(&meta, "train.env_step", ckpt)?,
            updates: num(&meta, "train.updates", ckpt)?,
            episodes: num(&meta, "train.episodes", ckpt)?,
            update_debt: f64::from_bits(num(&meta, "train.update_debt_bits", ckpt)?),
        };
        self.learner
            .set_rng(rng_from(&meta, "train.rng.learner", ckpt)?);
        self.replay
            .set_rng(rng_from(&meta, "train.rng.replay", ckpt)?);
        self.act_rng = rng_from(&meta, "train.rng.actions", ckpt)?;
        let env_step = self.c.env_step;
        let (replay, env) = (&mut self.replay, &mut *self.env);
        let loaded = match meta.get(PAIR_SUM) {
            // The checkpoint names its resume state: in resume.bin, or still
            // in resume.next.bin when a save stopped before its last rename.
            Some(sum) => {
                let want = crate::checksum::parse_hex(sum).ok_or_else(|| {
                    Error::Input(format!(
                        "{}: malformed `{PAIR_SUM}` {sum:?}",
                        ckpt.display()
                    ))
                })?;
                let cands = [paths.resume.as_path(), paths.next.as_path()];
                let (loaded, from) =
                    resume::load_paired(&cands, want, env_step, RECENT, replay, env)?;
                if from.as_deref() == Some(paths.next.as_path()) {
                    // Finish that save's commit.
                    crate::fsio::replace(&paths.next, &paths.resume)?;
                } else if matches!(loaded, Loaded::Restored(_)) && paths.next.exists() {
                    // A state written for a checkpoint that never followed.
                    std::fs::remove_file(&paths.next).map_err(|e| Error::io(&paths.next, e))?;
                }
                loaded
            }
            // Older checkpoints, and final ones saved without resume state:
            // resume.bin if it is of the checkpoint's step.
            None => resume::load(&paths.resume, env_step, RECENT, replay, env)?,
        };
        let why = match loaded {
            Loaded::Restored(r) => {
                (self.recent, self.last) = (r.recent, r.last);
                None
            }
            Loaded::Missing => Some(format!("no {RESUME} beside the checkpoint")),
            Loaded::Stale(why) => Some(why),
        };
        if let Some(why) = why {
            eprintln!(
                "warning: resuming {} at env step {env_step}: {why}; the replay buffer and \
                 environments start afresh, so the continuation is not bit-identical to an \
                 uninterrupted run",
                ckpt.display()
            );
        }
        Ok(meta)
    }

    /// One batch step of every environment: uniform-random actions before
    /// `learning_starts`, the stochastic policy after; the transitions into
    /// the replay buffer, finished episodes into the recent ones.
    pub(super) fn collect(&mut self, learning_starts: u64) {
        let n = self.env.num_envs();
        self.obs.copy_from_slice(self.env.observations());
        let t0 = Instant::now();
        if self.c.env_step < learning_starts {
            let g = &mut self.act_rng;
            self.act
                .iter_mut()
                .for_each(|a| *a = uniform_in(g, -1.0, 1.0) as f32);
        } else {
            self.learner.act(&self.obs, n, false, &mut self.act);
        }
        let t1 = Instant::now();
        self.env.step(&self.act);
        let t2 = Instant::now();
        self.replay.push_env(&self.obs, &self.act, self.env);
        self.env.drain_episodes(&mut self.logs);
        self.c.episodes += self.logs.len() as u64;
        for l in self.logs.drain(..) {
            if self.recent.len() == RECENT {
                self.recent.pop_front();
            }
            self.recent.push_back(l);
        }
        self.c.env_step += n as u64;
        self.times.inference_s += (t1 - t0).as_secs_f64();
        self.times.env_s += (t2 - t1).as_secs_f64();
        self.times.update_s += t2.elapsed().as_secs_f64();
    }

    /// The gradient updates owed after this batch step (none before
    /// learning starts); a non-finite loss stops the run.
    pub(super) fn update(&mut self, s: &crate::config::Sac, paths: &Paths) -> Result<()> {
        let t = Instant::now();
        let started = self.c.env_step >= s.learning_starts as u64;
        if started && self.replay.len() >= s.batch_size {
            self.c.update_debt += self.env.num_envs() as f64 * s.updates_per_step;
            while self.c.update_debt >= 1.0 {
                // The next update's batch is drawn during this one when
                // another update follows before the replay changes.
                let more = self.c.update_debt >= 2.0;
                self.last = self.learner.update_then(&mut self.replay, more);
                self.c.updates += 1;
                self.c.update_debt -= 1.0;
                self.check_finite(paths)?;
            }
        }
        self.times.update_s += t.elapsed().as_secs_f64();
        Ok(())
    }

    fn check_finite(&self, paths: &Paths) -> Result<()> {
        let l = &self.last;
        if [l.critic_loss, l.actor_loss, l.alpha_loss]
            .iter()
            .all(|x| x.is_finite())
        {
            return Ok(());
        }
        Err(Error::Input(format!(
            "non-finite loss at env step {} (critic {}, actor {}, alpha {}); \
             training stopped, last good checkpoint {} left intact",
            self.c.env_step,
            l.critic_loss,
            l.actor_loss,
            l.alpha_loss,
            paths.ckpt.display()
        )))
    }

    /// Save the checkpoint and, with `with_resume`, the resume state of the
    /// same step, as one pair that a crash or a failed write at any point
    /// leaves either complete or as it was (docs/DESIGN.md, "Resume is
    /// bit-identical"):
    /// 1. the resume state goes to `resume.next.bin` (temporary file,
    ///    `fsync`, rename), while `resume.bin` still holds the previous
    ///    checkpoint's;
    /// 2. the checkpoint, which names the new state's checksum and step,
    ///    replaces the old one (temporary file, `fsync`, rename): the commit;
    /// 3. `resume.next.bin` is moved over `resume.bin`.
    ///
    /// Resume looks for the checkpoint's state in both files, so a stop
    /// between 2 and 3 loses nothing, and one before 2 leaves the previous
    /// pair. A failed step 1 or 2 removes its temporary file and the new
    /// state, leaving the previous pair; the error names the file and the
    /// OS reason. Without resume state (`with_resume` false: final
    /// checkpoints of sweeps and `reproduce`), the checkpoint is written
    /// first and both resume files are removed after it.
    pub(super) fn save(
        &self,
        paths: &Paths,
        tracker: &Option<Tracker>,
        with_resume: bool,
    ) -> Result<()> {
        let c = &self.c;
        let mut m = BTreeMap::new();
        m.insert("train.env_step".into(), c.env_step.to_string());
        m.insert("train.updates".into(), c.updates.to_string());
        m.insert("train.episodes".into(), c.episodes.to_string());
        m.insert(
            "train.update_debt_bits".into(),
            c.update_debt.to_bits().to_string(),
        );
        m.insert("train.rng.learner".into(), rng_json(self.learner.rng()));
        m.insert("train.rng.replay".into(), rng_json(self.replay.rng()));
        m.insert("train.rng.actions".into(), rng_json(&self.act_rng));
        if let Some(t) = tracker {
            t.meta(&mut m);
        }
        if !with_resume {
            self.learner.save_with(&paths.ckpt, &m)?;
            for p in [&paths.next, &paths.resume] {
                if p.exists() {
                    std::fs::remove_file(p).map_err(|e| Error::io(p, e))?;
                }
            }
            return Ok(());
        }
        let sum = resume::save(
            &paths.next,
            c.env_step,
            &self.recent,
            &self.last,
            &self.replay,
            &*self.env,
        )?;
        m.insert(PAIR_STEP.into(), c.env_step.to_string());
        m.insert(PAIR_SUM.into(), crate::checksum::hex(sum));
        if let Err(e) = self.learner.save_with(&paths.ckpt, &m) {
            // The previous checkpoint stands, and resume.bin is its state.
            let _ = std::fs::remove_file(&paths.next);
            return Err(e);
        }
        crate::fsio::replace(&paths.next, &paths.resume)
    }
}
