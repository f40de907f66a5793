//! Reference SAC update with candle autograd (docs/MODEL.md §7), written to be read
//! top to bottom beside CleanRL's `sac_continuous_action.py`:
//!
//! 1. critic target `y = r + γ(1 − term)(min Q_target(s', a') − α log π(a'|s'))`
//!    (detached), `L_Q = mse(Q1, y) + mse(Q2, y)`, Adam on q1 and q2;
//! 2. actor loss `L_π = mean(α log π(a|s) − min Q(s, a))` with the updated
//!    critics, Adam on the actor;
//! 3. temperature loss `L_α = −mean(log α · (log π + H̄))` (log π detached),
//!    Adam on log α;
//! 4. polyak `target ← τ·online + (1 − τ)·target`.
//!
//! With input batch norm the observation inputs are normalised up front
//! ([`Inputs`]): s by its batch statistics for the online networks in their
//! losses, s' by the actor's running statistics for sampling a' and by each
//! target critic's own for the target; after step 4 the running statistics
//! of actor, q1 and q2 take one momentum step toward the batch's and the
//! target critics copy theirs (`batchsim_kernels::batch_norm`). Observations
//! are data, so no gradient passes through the normalisation.
//!
//! The reparameterisation noise ε is an input, so the fused path can be fed
//! identical noise. Parameters (and running statistics) live in candle
//! `Var`s named as in [`specs`](super::nets::specs); Adam (PyTorch's formula) is written out here so that its
//! state can be saved in the common checkpoint.

use super::nets::{moments_mut, param, param_mut, specs_of, Buf, Dims, State, TensorSpec};
use batchsim_kernels::batch_norm as bn;
use batchsim_kernels::sac::{Hyper, Stats};
use candle_core::{backprop::GradStore, Device, Result, Tensor, Var};
use candle_nn::{Linear, Module};
use std::collections::BTreeMap;

/// Gradients by tensor name.
pub type Grads = BTreeMap<String, Vec<f32>>;

/// Minibatch and noise as candle tensors.
pub struct TBatch {
    pub obs: Tensor,
    pub act: Tensor,
    pub rew: Tensor,
    pub next_obs: Tensor,
    pub term: Tensor,
    pub eps_next: Tensor,
    pub eps: Tensor,
}

impl TBatch {
    /// Upload a kernels batch (`n` rows) to the CPU device.
    pub fn new(d: Dims, b: &batchsim_kernels::sac::Batch) -> Result<Self> {
        let dev = Device::Cpu;
        let t = |v: &[f32], w: usize| Tensor::from_slice(&v[..b.n * w], (b.n, w), &dev);
        Ok(Self {
            obs: t(b.obs, d.obs)?,
            act: t(b.act, d.act)?,
            rew: t(b.rew, 1)?,
            next_obs: t(b.next_obs, d.obs)?,
            term: t(b.term, 1)?,
            eps_next: t(b.eps_next, d.act)?,
            eps: t(b.eps, d.act)?,
        })
    }
}

/// The observation inputs of one update's passes (the batch's own columns
/// without batch norm).
struct Inputs {
    /// s for the online networks in their losses (batch statistics).
    obs: Tensor,
    /// s' for the actor sampling a' (the actor's running statistics).
    next_actor: Tensor,
    /// s' for q1_target, q2_target (their running statistics).
    next_q: [Tensor; 2],
    /// Batch mean and biased variance of s, `[1, obs]` each (batch norm only).
    batch: Option<(Tensor, Tensor)>,
}

/// The candle-autograd SAC learner.
pub struct Reference {
    dims: Dims,
    batch_norm: bool,
    hyper: Hyper,
    specs: Vec<TensorSpec>,
    vars: Vec<Var>,
    index: BTreeMap<String, usize>,
    /// Adam moments per trainable tensor (None for targets).
    m: Vec<Option<Tensor>>,
    v: Vec<Option<Tensor>>,
    step: u64,
}

impl Reference {
    /// Build from a [`State`] (parameters and Adam state).
    pub fn from_state(s: &State, hyper: Hyper) -> Result<Self> {
        let specs = specs_of(s);
        let mut st = s.clone();
        let (mut vars, mut m, mut v, mut index) = (vec![], vec![], vec![], BTreeMap::new());
        for (i, sp) in specs.iter().enumerate() {
            vars.push(Var::from_slice(
                param(&st, sp),
                sp.shape.as_slice(),
                &Device::Cpu,
            )?);
            index.insert(sp.name.clone(), i);
            if sp.trainable {
                let (mm, vv) = moments_mut(&mut st, sp);
                m.push(Some(Tensor::from_slice(
                    mm,
                    sp.shape.as_slice(),
                    &Device::Cpu,
                )?));
                v.push(Some(Tensor::from_slice(
                    vv,
                    sp.shape.as_slice(),
                    &Device::Cpu,
                )?));
            } else {
                m.push(None);
                v.push(None);
            }
        }
        Ok(Self {
            dims: s.dims,
            batch_norm: s.batch_norm(),
            hyper,
            specs,
            vars,
            index,
            m,
            v,
            step: s.step,
        })
    }

    /// Export parameters and Adam state.
    pub fn to_state(&self) -> Result<State> {
        let mut s = State::zeros(self.dims);
        if self.batch_norm {
            s = s.with_batch_norm();
        }
        for (i, sp) in self.specs.iter().enumerate() {
            param_mut(&mut s, sp).copy_from_slice(&self.vars[i].flatten_all()?.to_vec1::<f32>()?);
            if let (Some(m), Some(v)) = (&self.m[i], &self.v[i]) {
                let (mm, vv) = moments_mut(&mut s, sp);
                mm.copy_from_slice(&m.flatten_all()?.to_vec1::<f32>()?);
                vv.copy_from_slice(&v.flatten_all()?.to_vec1::<f32>()?);
            }
        }
        s.step = self.step;
        Ok(s)
    }

    fn var(&self, name: &str) -> &Tensor {
        self.vars[self.index[name]].as_tensor()
    }

    /// `obs` normalised by network `net`'s running statistics (unchanged
    /// without batch norm).
    fn norm_running(&self, net: &str, obs: &Tensor) -> Result<Tensor> {
        if !self.batch_norm {
            return Ok(obs.clone());
        }
        let mean = self.var(&format!("{net}.bn.running_mean")).detach();
        let var = self.var(&format!("{net}.bn.running_var")).detach();
        obs.broadcast_sub(&mean)?
            .broadcast_div(&(var + bn::EPS as f64)?.sqrt()?)
    }

    /// The observation inputs of an update's passes for batch `b`.
    fn inputs(&self, b: &TBatch) -> Result<Inputs> {
        let (obs, batch) = if self.batch_norm {
            let mean = b.obs.mean_keepdim(0)?;
            let dev = b.obs.broadcast_sub(&mean)?;
            let var = dev.sqr()?.mean_keepdim(0)?;
            let obs = dev.broadcast_div(&(&var + bn::EPS as f64)?.sqrt()?)?;
            (obs, Some((mean, var)))
        } else {
            (b.obs.clone(), None)
        };
        Ok(Inputs {
            obs,
            next_actor: self.norm_running("actor", &b.next_obs)?,
            next_q: [
                self.norm_running("q1_target", &b.next_obs)?,
                self.norm_running("q2_target", &b.next_obs)?,
            ],
            batch,
        })
    }

    /// One momentum step of the running statistics of actor, q1 and q2
    /// toward the batch's `(mean, var)` over `n` rows; targets copy q1, q2.
    fn step_running_stats(&mut self, mean: &Tensor, var: &Tensor, n: usize) -> Result<()> {
        let m = bn::MOMENTUM as f64;
        let unbiased = n as f64 / (n as f64 - 1.0);
        for net in ["actor", "q1", "q2"] {
            for (stat, batch, w) in [("mean", mean, m), ("var", var, m * unbiased)] {
                let name = format!("{net}.bn.running_{stat}");
                let new = ((self.var(&name) * (1.0 - m))? + (batch.flatten_all()? * w)?)?;
                self.vars[self.index[&name]].set(&new)?;
            }
        }
        for (net, target) in [("q1", "q1_target"), ("q2", "q2_target")] {
            for stat in ["mean", "var"] {
                let src = self.var(&format!("{net}.bn.running_{stat}"));
                self.vars[self.index[&format!("{target}.bn.running_{stat}")]].set(src)?;
            }
        }
        Ok(())
    }

    fn linear(&self, prefix: &str) -> Linear {
        let w = self.var(&format!("{prefix}.weight")).clone();
        let b = self.var(&format!("{prefix}.bias")).clone();
        Linear::new(w, Some(b))
    }

    /// Actor on (normalised) observations: `(mean, log_std)` each `[n, act]`,
    /// log_std clamped.
    pub fn actor(&self, obs: &Tensor) -> Result<(Tensor, Tensor)> {
        let h = self.linear("actor.l0").forward(obs)?.relu()?;
        let h = self.linear("actor.l1").forward(&h)?.relu()?;
        let mean = self.linear("actor.mean").forward(&h)?;
        let log_std = self.linear("actor.log_std").forward(&h)?;
        let log_std = log_std.clamp(self.hyper.log_std_min, self.hyper.log_std_max)?;
        Ok((mean, log_std))
    }

    /// Reparameterised squashed-Gaussian sample: `(a [n, act], log π [n, 1])`.
    pub fn sample(&self, obs: &Tensor, eps: &Tensor) -> Result<(Tensor, Tensor)> {
        let (mean, log_std) = self.actor(obs)?;
        let std = log_std.exp()?;
        let x = (&mean + (&std * eps)?)?;
        let a = x.tanh()?;
        // Normal(mean, std).log_prob(x), written from the density.
        let z = ((&x - &mean)? / &std)?;
        let normal = ((z.sqr()? * -0.5)? - &log_std)?
            .affine(1.0, -0.5 * (2.0 * std::f64::consts::PI).ln())?;
        let jac = a.sqr()?.affine(-1.0, 1.0 + 1e-6)?.log()?;
        let logp = (normal - jac)?.sum_keepdim(1)?;
        Ok((a, logp))
    }

    /// Critic `net` ("q1", "q2", "q1_target", "q2_target") on (normalised)
    /// observations and actions: `[n, 1]`.
    pub fn critic(&self, net: &str, obs: &Tensor, act: &Tensor) -> Result<Tensor> {
        let x = Tensor::cat(&[obs, act], 1)?;
        let h = self.linear(&format!("{net}.l0")).forward(&x)?.relu()?;
        let h = self.linear(&format!("{net}.l1")).forward(&h)?.relu()?;
        self.linear(&format!("{net}.l2")).forward(&h)
    }

    fn alpha(&self) -> Result<f32> {
        self.var("log_alpha")
            .exp()?
            .flatten_all()?
            .to_vec1::<f32>()
            .map(|v| v[0])
    }

    /// Critic loss and its gradient store; also mean Q1.
    fn critic_loss(&self, b: &TBatch, inp: &Inputs) -> Result<(Tensor, f32)> {
        let alpha = self.alpha()? as f64;
        let (a_next, logp_next) = self.sample(&inp.next_actor, &b.eps_next)?;
        let q_next = self
            .critic("q1_target", &inp.next_q[0], &a_next)?
            .minimum(&self.critic("q2_target", &inp.next_q[1], &a_next)?)?;
        let soft = (q_next - (logp_next * alpha)?)?;
        let boot = (b.term.affine(-1.0, 1.0)? * soft)?.affine(self.hyper.gamma as f64, 0.0)?;
        let y = (&b.rew + boot)?.detach();
        let q1 = self.critic("q1", &inp.obs, &b.act)?;
        let q2 = self.critic("q2", &inp.obs, &b.act)?;
        let mean_q = q1.mean_all()?.to_scalar::<f32>()?;
        let loss = ((&q1 - &y)?.sqr()?.mean_all()? + (&q2 - &y)?.sqr()?.mean_all()?)?;
        Ok((loss, mean_q))
    }

    /// Actor loss and log π (for the temperature loss).
    fn actor_loss(&self, b: &TBatch, inp: &Inputs) -> Result<(Tensor, Tensor)> {
        let alpha = self.alpha()? as f64;
        let (a, logp) = self.sample(&inp.obs, &b.eps)?;
        let q = self
            .critic("q1", &inp.obs, &a)?
            .minimum(&self.critic("q2", &inp.obs, &a)?)?;
        let loss = ((&logp * alpha)? - q)?.mean_all()?;
        Ok((loss, logp))
    }

    fn alpha_loss(&self, logp: &Tensor) -> Result<Tensor> {
        let h = logp
            .detach()
            .affine(1.0, self.hyper.target_entropy as f64)?;
        (h.broadcast_mul(self.var("log_alpha"))? * -1.0)?.mean_all()
    }

    fn grads_of(&self, g: &GradStore, keep: impl Fn(&TensorSpec) -> bool) -> Result<Grads> {
        let mut out = Grads::new();
        for (i, sp) in self.specs.iter().enumerate().filter(|(_, sp)| keep(sp)) {
            let t = match g.get(self.vars[i].as_tensor()) {
                Some(t) => t.flatten_all()?.to_vec1::<f32>()?,
                None => vec![0.0; sp.range.len()],
            };
            out.insert(sp.name.clone(), t);
        }
        Ok(out)
    }

    /// Critic loss, mean Q1 and gradients w.r.t. q1, q2 (for alignment tests).
    pub fn critic_grads(&self, b: &TBatch) -> Result<(f32, f32, Grads)> {
        let (loss, mean_q) = self.critic_loss(b, &self.inputs(b)?)?;
        let g = loss.backward()?;
        Ok((
            loss.to_scalar()?,
            mean_q,
            self.grads_of(&g, |sp| sp.buf == Buf::Q)?,
        ))
    }

    /// Actor loss, alpha loss and gradients w.r.t. the actor and log α.
    pub fn actor_grads(&self, b: &TBatch) -> Result<(f32, f32, f32, Grads)> {
        let (loss, logp) = self.actor_loss(b, &self.inputs(b)?)?;
        let mut grads = self.grads_of(&loss.backward()?, |sp| sp.buf == Buf::Actor)?;
        let la = self.alpha_loss(&logp)?;
        grads.extend(self.grads_of(&la.backward()?, |sp| sp.buf == Buf::LogAlpha)?);
        let mean_lp = logp.mean_all()?.to_scalar::<f32>()?;
        Ok((loss.to_scalar()?, la.to_scalar()?, mean_lp, grads))
    }

    /// Adam (PyTorch formula) on every trainable tensor of `buf` with grads `g`.
    fn adam(&mut self, g: &GradStore, buf: Buf) -> Result<()> {
        let (b1, b2, eps, lr) = (0.9f64, 0.999f64, 1e-8f64, self.hyper.lr as f64);
        let t = self.step as i32;
        let (bc1, bc2) = (1.0 - b1.powi(t), 1.0 - b2.powi(t));
        for i in 0..self.specs.len() {
            if self.specs[i].buf != buf {
                continue;
            }
            let Some(grad) = g.get(self.vars[i].as_tensor()) else {
                continue;
            };
            let m = ((self.m[i].as_ref().expect("m") * b1)? + (grad * (1.0 - b1))?)?;
            let v = ((self.v[i].as_ref().expect("v") * b2)? + (grad.sqr()? * (1.0 - b2))?)?;
            let denom = (v.sqrt()? * (1.0 / bc2.sqrt()))?.affine(1.0, eps)?;
            let p = (self.vars[i].as_tensor() - ((&m * (lr / bc1))? / denom)?)?;
            self.vars[i].set(&p)?;
            (self.m[i], self.v[i]) = (Some(m), Some(v));
        }
        Ok(())
    }

    /// One SAC update on `b` (see the module header).
    pub fn update(&mut self, b: &TBatch) -> Result<Stats> {
        let alpha = self.alpha()?;
        self.step += 1;
        let inp = self.inputs(b)?;
        let (q_loss, mean_q) = self.critic_loss(b, &inp)?;
        self.adam(&q_loss.backward()?, Buf::Q)?;
        let (pi_loss, logp) = self.actor_loss(b, &inp)?;
        self.adam(&pi_loss.backward()?, Buf::Actor)?;
        let a_loss = self.alpha_loss(&logp)?;
        self.adam(&a_loss.backward()?, Buf::LogAlpha)?;
        let tau = self.hyper.tau as f64;
        for (net, target) in [("q1", "q1_target"), ("q2", "q2_target")] {
            for l in 0..3 {
                for kind in ["weight", "bias"] {
                    let (src, dst) = (
                        format!("{net}.l{l}.{kind}"),
                        format!("{target}.l{l}.{kind}"),
                    );
                    let new = ((self.var(&src) * tau)? + (self.var(&dst) * (1.0 - tau))?)?;
                    self.vars[self.index[&dst]].set(&new)?;
                }
            }
        }
        if let Some((mean, var)) = &inp.batch {
            self.step_running_stats(mean, var, b.obs.dim(0)?)?;
        }
        let mean_lp = logp.mean_all()?.to_scalar::<f32>()?;
        Ok(Stats {
            critic_loss: q_loss.to_scalar()?,
            actor_loss: pi_loss.to_scalar()?,
            alpha,
            alpha_loss: a_loss.to_scalar()?,
            mean_q,
            entropy: -mean_lp,
        })
    }

    /// Actor head for inference: `(mean, log_std)` as flat `[n, act]` vectors.
    pub fn policy(&self, obs: &[f32], n: usize) -> Result<(Vec<f32>, Vec<f32>)> {
        let o = Tensor::from_slice(&obs[..n * self.dims.obs], (n, self.dims.obs), &Device::Cpu)?;
        let (mean, log_std) = self.actor(&self.norm_running("actor", &o)?)?;
        Ok((
            mean.flatten_all()?.to_vec1()?,
            log_std.flatten_all()?.to_vec1()?,
        ))
    }
}
