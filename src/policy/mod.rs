//! Policies that act on observation columns: rule-based baselines and (with
//! the learner) the trained actor, behind one trait.

pub mod actor;
pub mod baselines;

pub use actor::ActorPolicy;
pub use baselines::{Baseline, RowPolicy, POLICY_NAMES};

use crate::vehicle::Powertrain;
use crate::{Approach, Config};

/// Anything that maps a batch of observation rows to action rows.
pub trait Policy: Send {
    /// `obs`: n × obs_dim rows; `out`: n × act_dim actions in [−1, 1].
    /// Evaluation policies are deterministic (the actor's mean).
    fn act(&mut self, obs: &[f32], out: &mut [f32]);
    /// A short name for reports.
    fn name(&self) -> String;
}

/// A [`Baseline`] bound to the powertrain and approach it converts for.
pub struct BaselinePolicy {
    pub baseline: Baseline,
    pub powertrain: Powertrain,
    pub approach: Approach,
    pub label: String,
}

impl BaselinePolicy {
    /// Parse a baseline name (`constant:A`, `random`, `idm`) for `cfg`.
    pub fn new(name: &str, cfg: &Config, seed: u64) -> crate::Result<Self> {
        Ok(Self {
            baseline: Baseline::parse(name, cfg, seed)?,
            powertrain: Powertrain::from_config(cfg)?,
            approach: cfg.run.approach,
            label: name.to_string(),
        })
    }
}

impl Policy for BaselinePolicy {
    fn act(&mut self, obs: &[f32], out: &mut [f32]) {
        self.baseline.act(&self.powertrain, self.approach, obs, out)
    }
    fn name(&self) -> String {
        self.label.clone()
    }
}

/// Load a trained actor from a checkpoint file or run folder as a
/// deterministic policy for `cfg`'s approach.
pub fn from_checkpoint(path: &std::path::Path, cfg: &Config) -> crate::Result<Box<dyn Policy>> {
    Ok(Box::new(actor::ActorPolicy::load(path, cfg)?))
}
