//! The data of the fused SAC update (docs/MODEL.md §7): network sizes, hyper-parameters,
//! the flat learnable [`State`], one minibatch with its noise, and the losses
//! an update reports.

use crate::batch_norm;
use crate::mlp::Mlp;

/// Network sizes: observation, action and hidden widths.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Dims {
    pub obs: usize,
    pub act: usize,
    pub hidden: usize,
}

impl Dims {
    /// The actor: obs → h → h → [mean | log_std] (2·act).
    pub fn actor(&self) -> Mlp {
        Mlp {
            inp: self.obs,
            hidden: self.hidden,
            out: 2 * self.act,
        }
    }
    /// One critic: (obs, act) → h → h → 1.
    pub fn critic(&self) -> Mlp {
        Mlp {
            inp: self.obs + self.act,
            hidden: self.hidden,
            out: 1,
        }
    }
}

/// Hyper-parameters of the update.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hyper {
    pub gamma: f32,
    pub tau: f32,
    pub lr: f32,
    pub log_std_min: f32,
    pub log_std_max: f32,
    pub target_entropy: f32,
}

/// All learned state: online nets, targets, temperature, Adam moments and,
/// with input batch norm, the running statistics.
/// `q` and `q_target` hold critic 1 then critic 2 (each `Dims::critic().len()`).
#[derive(Debug, Clone, PartialEq)]
pub struct State {
    pub dims: Dims,
    pub actor: Vec<f32>,
    pub q: Vec<f32>,
    pub q_target: Vec<f32>,
    pub log_alpha: f32,
    /// Adam first / second moments, same shapes as the parameters.
    pub actor_m: Vec<f32>,
    pub actor_v: Vec<f32>,
    pub q_m: Vec<f32>,
    pub q_v: Vec<f32>,
    pub alpha_m: f32,
    pub alpha_v: f32,
    /// Adam step count (updates done), shared by the three optimisers.
    pub step: u64,
    /// Running statistics of the input batch norms ([`crate::batch_norm`]:
    /// per network `[mean | var]` over the observation features, networks in
    /// [`NET_NAMES`](crate::batch_norm::NET_NAMES) order); empty without batch norm.
    pub bn: Vec<f32>,
}

impl State {
    /// Zero parameters and moments of the right sizes.
    pub fn zeros(dims: Dims) -> Self {
        let (na, nq) = (dims.actor().len(), 2 * dims.critic().len());
        Self {
            dims,
            actor: vec![0.0; na],
            q: vec![0.0; nq],
            q_target: vec![0.0; nq],
            log_alpha: 0.0,
            actor_m: vec![0.0; na],
            actor_v: vec![0.0; na],
            q_m: vec![0.0; nq],
            q_v: vec![0.0; nq],
            alpha_m: 0.0,
            alpha_v: 0.0,
            step: 0,
            bn: vec![],
        }
    }

    /// The same state with input batch norm and fresh running statistics
    /// (mean 0, variance 1).
    pub fn with_batch_norm(mut self) -> Self {
        self.bn = batch_norm::init_running(self.dims.obs);
        self
    }

    /// Whether the networks normalise their observation inputs.
    pub fn batch_norm(&self) -> bool {
        !self.bn.is_empty()
    }
}

/// One minibatch, row-major columns of `n` rows, plus the reparameterisation
/// noise: `eps_next` for a' ~ π(·|s') and `eps` for a ~ π(·|s), `[n, act]`.
#[derive(Clone, Copy)]
pub struct Batch<'a> {
    pub n: usize,
    pub obs: &'a [f32],
    pub act: &'a [f32],
    pub rew: &'a [f32],
    pub next_obs: &'a [f32],
    /// 1 where the transition terminated (no bootstrap), else 0.
    pub term: &'a [f32],
    pub eps_next: &'a [f32],
    pub eps: &'a [f32],
}

/// Losses and diagnostics of one update (or one gradient evaluation).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Stats {
    pub critic_loss: f32,
    pub actor_loss: f32,
    /// α used in this update.
    pub alpha: f32,
    pub alpha_loss: f32,
    /// Mean of Q1(s, a) over the batch.
    pub mean_q: f32,
    /// −mean log π(a|s) over the batch.
    pub entropy: f32,
}
