//! The trained SAC actor as a deterministic evaluation policy: tanh of the
//! Gaussian mean, batched straight from the observation columns. When the
//! checkpoint holds the moving average of the actor's weights (`sac::ema`)
//! and `sac.actor_ema_horizon` > 0, the average is the policy; otherwise the
//! last weights are.

use super::Policy;
use crate::error::{Error, Result};
use crate::sac::{trainer::CHECKPOINT, validation::BEST, Backend, Learner};
use crate::Config;
use std::path::{Path, PathBuf};

/// A trained actor loaded from a checkpoint.
pub struct ActorPolicy {
    learner: Learner,
    obs_dim: usize,
    label: String,
}

/// The policy file of a run folder — its validated best
/// (`best.safetensors`) when it has one, else its last checkpoint — or the
/// file itself.
pub fn checkpoint_path(path: &Path) -> PathBuf {
    if path.is_dir() {
        let best = path.join(BEST);
        if best.exists() {
            best
        } else {
            path.join(CHECKPOINT)
        }
    } else {
        path.to_path_buf()
    }
}

impl ActorPolicy {
    /// Load the actor of `path` (a run folder or a `.safetensors` file) for
    /// `cfg`'s approach; a checkpoint of another approach or shape is refused.
    pub fn load(path: &Path, cfg: &Config) -> Result<Self> {
        let file = checkpoint_path(path);
        if !file.exists() {
            return Err(Error::Input(format!(
                "{}: no such checkpoint",
                file.display()
            )));
        }
        let a = cfg.run.approach;
        let mut learner = Learner::new(cfg, a.obs_dim(), a.act_dim(), 0, Backend::Fused)?;
        learner.load(&file)?;
        let averaged = learner.act_with_average()?;
        Ok(Self {
            learner,
            obs_dim: a.obs_dim(),
            label: format!(
                "actor{}:{}",
                if averaged { " (average)" } else { "" },
                file.display()
            ),
        })
    }
}

impl ActorPolicy {
    /// An evaluation policy for `cfg`'s approach to be loaded with
    /// [`ActorPolicy::set_from`] (validation during training).
    pub fn for_validation(cfg: &Config) -> Result<Self> {
        let a = cfg.run.approach;
        Ok(Self {
            learner: Learner::new(cfg, a.obs_dim(), a.act_dim(), 0, Backend::Fused)?,
            obs_dim: a.obs_dim(),
            label: "actor (validation)".into(),
        })
    }

    /// Act as a training learner's evaluated policy: its actor average when
    /// it has one, else its last weights (what a checkpoint of it evaluates
    /// as).
    pub fn set_from(&mut self, l: &Learner) -> Result<()> {
        self.learner.set_state(l.evaluated_state().0)
    }
}

impl Policy for ActorPolicy {
    fn act(&mut self, obs: &[f32], out: &mut [f32]) {
        let n = obs.len() / self.obs_dim;
        self.learner.act(obs, n, true, out)
    }
    fn name(&self) -> String {
        self.label.clone()
    }
}
