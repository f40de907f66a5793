//! The interface between environments and learners: columns of floats.
//!
//! The environment knows nothing of SAC and the learner knows nothing of
//! traffic; both meet here. Gym-style auto-reset: after `step`, every row of
//! `observations()` is the first observation of the next step (a fresh
//! episode where one ended), and `final_observations()` keeps the true last
//! observation of the episodes that ended, so the learner can bootstrap
//! through truncation and stop at termination.
//!
//! For bit-identical resume an environment exports and imports its whole
//! dynamic state (`save_state` / `load_state`, a [`snapshot`](crate::snapshot)):
//! stepping a loaded copy gives exactly what stepping the original would.

use crate::error::Result;
use crate::snapshot::bool_of;

/// A vector of environments stepped together, one action row per environment.
pub trait VecEnv {
    /// Number of environments N.
    fn num_envs(&self) -> usize;
    /// Observation width (network input, already scaled).
    fn obs_dim(&self) -> usize;
    /// Action width; actions lie in [−1, 1].
    fn act_dim(&self) -> usize;
    /// Current observations, N × obs_dim, row-major.
    fn observations(&self) -> &[f32];
    /// Step every environment with `actions` (N × act_dim, row-major, each in
    /// [−1, 1]). Callers validate shape and finiteness before calling.
    fn step(&mut self, actions: &[f32]);
    /// Reward of the last step, N values.
    fn rewards(&self) -> &[f32];
    /// 1 where the last step terminated the episode (stop, collision, success).
    fn terminated(&self) -> &[u8];
    /// 1 where the last step truncated the episode (time limit).
    fn truncated(&self) -> &[u8];
    /// The observation reached by the last step, before any auto-reset
    /// (equal to `observations()` in rows whose episode did not end).
    fn final_observations(&self) -> &[f32];
    /// Append a summary of every episode that ended in the last step.
    fn drain_episodes(&mut self, out: &mut Vec<EpisodeLog>);
    /// Everything that affects future steps and outputs (streams, traffic,
    /// episode accumulators, output rows), losslessly, as a snapshot.
    fn save_state(&self) -> Vec<u8>;
    /// Restore a state written by `save_state` of an environment of the same
    /// kind and shape. A mismatch (number of environments, widths, layout) or
    /// corrupt input is an `Error::Input` naming it; `self` is then unchanged.
    fn load_state(&mut self, bytes: &[u8]) -> Result<()>;
}

/// What a learner logs about one finished episode.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct EpisodeLog {
    /// Environment index.
    pub env: usize,
    /// Undiscounted episodic reward.
    pub ret: f64,
    /// Of which the near-miss term (docs/MODEL.md §6; 0 in the paper's reward).
    pub near_miss: f64,
    /// Steps taken.
    pub len: u32,
    pub collision: bool,
    pub stop: bool,
    pub success: bool,
    pub truncated: bool,
}

/// Words per [`EpisodeLog`] in a snapshot.
pub const EPISODE_LOG_WORDS: usize = 8;
/// Words per [`EpisodeLog`] in snapshots of `batchsim-resume-1` (no near-miss term).
pub const EPISODE_LOG_WORDS_V1: usize = 7;

impl EpisodeLog {
    /// Lossless words for a snapshot (the return as its f64 bits).
    pub fn to_words(&self) -> [u64; EPISODE_LOG_WORDS] {
        let EpisodeLog {
            env,
            ret,
            near_miss,
            len,
            collision,
            stop,
            success,
            truncated,
        } = *self;
        [
            env as u64,
            ret.to_bits(),
            near_miss.to_bits(),
            len as u64,
            collision as u64,
            stop as u64,
            success as u64,
            truncated as u64,
        ]
    }

    /// Inverse of [`to_words`](Self::to_words), also of the seven words of
    /// `batchsim-resume-1` (near-miss term 0); `None` when corrupt.
    pub fn from_words(w: &[u64]) -> Option<Self> {
        let [env, ret, near_miss, len, collision, stop, success, truncated] = match *w {
            [env, ret, len, collision, stop, success, truncated] => [
                env,
                ret,
                0f64.to_bits(),
                len,
                collision,
                stop,
                success,
                truncated,
            ],
            [..] => w.try_into().ok()?,
        };
        Some(Self {
            env: usize::try_from(env).ok()?,
            ret: f64::from_bits(ret),
            near_miss: f64::from_bits(near_miss),
            len: u32::try_from(len).ok()?,
            collision: bool_of(collision)?,
            stop: bool_of(stop)?,
            success: bool_of(success)?,
            truncated: bool_of(truncated)?,
        })
    }

    /// Many logs as one word list.
    pub fn list_to_words<'a>(logs: impl IntoIterator<Item = &'a EpisodeLog>) -> Vec<u64> {
        logs.into_iter().flat_map(|l| l.to_words()).collect()
    }

    /// Inverse of [`list_to_words`](Self::list_to_words) for logs of
    /// `per_log` words each; `None` when corrupt.
    pub fn list_from_words(w: &[u64], per_log: usize) -> Option<Vec<Self>> {
        if per_log == 0 || !w.len().is_multiple_of(per_log) {
            return None;
        }
        w.chunks_exact(per_log).map(Self::from_words).collect()
    }
}
