//! The interface between environments and learners: columns of floats.
//!
//! The environment knows nothing of SAC and the learner knows nothing of
//! traffic; both meet here. Gym-style auto-reset: after `step`, every row of
//! `observations()` is the first observation of the next step (a fresh
//! episode where one ended), and `final_observations()` keeps the true last
//! observation of the episodes that ended, so the learner can bootstrap
//! through truncation and stop at termination.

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
}

/// What a learner logs about one finished episode.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct EpisodeLog {
    /// Environment index.
    pub env: usize,
    /// Undiscounted episodic reward.
    pub ret: f64,
    /// Steps taken.
    pub len: u32,
    pub collision: bool,
    pub stop: bool,
    pub success: bool,
    pub truncated: bool,
}
