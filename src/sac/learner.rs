//! The SAC learner interface (docs/MODEL.md §7): one type over two backends, the
//! fused kernels (`fused`, fast) and candle autograd (`candle`, reference).
//! Both start from the same seeded initialisation, consume the same
//! reparameterisation noise from the learner's own stream, and save the same
//! safetensors checkpoint. With `sac.batch_norm` the state also carries the
//! input batch norms' running statistics (`batchsim_kernels::batch_norm`).
//! With `sac.actor_ema_horizon` > 0 the learner also keeps the moving
//! average of the actor's weights (`sac::ema`) after every update and saves
//! it with the checkpoint; [`Learner::act_with_average`] makes acting use it.

use super::checkpoint::{self, Identity};
use super::ema::ActorEma;
use super::fused::Fused;
use super::nets::{init_state, Dims, State};
use super::reference::{Reference, TBatch};
use super::replay::{Replay, Sample};
use crate::config::Config;
use crate::error::{Error, Result};
use crate::rng::{purpose_stream, Rng, Xoshiro256PlusPlus};
pub use batchsim_kernels::sac::Stats as UpdateStats;
use batchsim_kernels::sac::{Batch, Hyper};
use std::collections::BTreeMap;
use std::path::Path;

/// Which implementation performs updates and inference.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Backend {
    /// Fused kernels over flat slices (default).
    Fused,
    /// candle-nn autograd reference.
    Candle,
}

impl Backend {
    /// Parse `fused` or `candle`.
    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "fused" => Ok(Backend::Fused),
            "candle" => Ok(Backend::Candle),
            _ => Err(Error::invalid("backend", s, "fused, candle".into())),
        }
    }
}

enum Inner {
    Fused(Box<Fused>),
    Candle(Box<Reference>),
}

/// A SAC learner: networks, optimiser state and the noise stream.
pub struct Learner {
    id: Identity,
    hyper: Hyper,
    inner: Inner,
    rng: Xoshiro256PlusPlus,
    eps_next: Vec<f32>,
    eps: Vec<f32>,
    /// The next update's noise and whether it (and the replay's next batch)
    /// has been drawn ahead ([`Learner::update_then`]).
    ahead: Option<[Vec<f32>; 2]>,
    drawn_ahead: bool,
    act_eps: Vec<f32>,
    /// Kept when `sac.actor_ema_horizon` > 0.
    ema: Option<ActorEma>,
}

fn candle_err(e: candle_core::Error) -> Error {
    Error::Input(format!("candle: {e}"))
}

/// Fill `out` with standard normals (Box–Muller, both outputs of each pair:
/// out\[2i] = r·cos θ, out[2i+1] = r·sin θ), in f32 with the branch-free
/// `fastmath` functions. The uniforms are drawn in a fixed order (u1, u2 per
/// pair, 24 bits each, u1 in (0, 1]), a chunk at a time on the stack.
pub fn fill_normal(rng: &mut Xoshiro256PlusPlus, out: &mut [f32]) {
    const PAIRS: usize = 128;
    const SCALE: f32 = 1.0 / (1u32 << 24) as f32;
    let (mut u1, mut u2) = ([0f32; PAIRS], [0f32; PAIRS]);
    for chunk in out.chunks_mut(2 * PAIRS) {
        let pairs = chunk.len().div_ceil(2);
        for i in 0..pairs {
            u1[i] = ((rng.next_u64() >> 40) + 1) as f32 * SCALE;
            u2[i] = (rng.next_u64() >> 40) as f32 * SCALE;
        }
        batchsim_kernels::fastmath::box_muller_in_place(&mut u1[..pairs], &mut u2[..pairs]);
        for (i, x) in chunk.iter_mut().enumerate() {
            *x = if i % 2 == 0 { u1[i / 2] } else { u2[i / 2] };
        }
    }
}

impl Learner {
    /// A fresh learner for `cfg.run.approach` with the given widths.
    pub fn new(
        cfg: &Config,
        obs_dim: usize,
        act_dim: usize,
        seed: u64,
        backend: Backend,
    ) -> Result<Self> {
        let s = &cfg.sac;
        if !(1..=8).contains(&act_dim) || obs_dim == 0 {
            return Err(Error::invalid(
                "act_dim",
                act_dim,
                "1..=8 with obs_dim ≥ 1".into(),
            ));
        }
        let dims = Dims {
            obs: obs_dim,
            act: act_dim,
            hidden: s.hidden,
        };
        let hyper = Hyper {
            gamma: s.gamma as f32,
            tau: s.tau as f32,
            lr: s.lr as f32,
            log_std_min: s.log_std_min as f32,
            log_std_max: s.log_std_max as f32,
            target_entropy: if s.target_entropy.is_nan() {
                -(act_dim as f32)
            } else {
                s.target_entropy as f32
            },
        };
        let mut state = init_state(dims, seed, s.init_alpha);
        if s.batch_norm {
            state = state.with_batch_norm();
        }
        let n_actor = state.actor.len();
        let inner = Self::make(backend, state, hyper, s.batch_size)?;
        let id = Identity {
            approach: cfg.run.approach.name().to_string(),
            dims,
            batch_norm: s.batch_norm,
        };
        let b = s.batch_size * act_dim;
        Ok(Self {
            id,
            hyper,
            inner,
            rng: purpose_stream(seed, crate::rng::tag::LEARNER),
            eps_next: vec![0.0; b],
            eps: vec![0.0; b],
            ahead: Some([vec![0.0; b], vec![0.0; b]]),
            drawn_ahead: false,
            act_eps: vec![],
            ema: (s.actor_ema_horizon > 0.0).then(|| ActorEma::new(s.actor_ema_horizon, n_actor)),
        })
    }

    fn make(backend: Backend, state: State, hyper: Hyper, batch: usize) -> Result<Inner> {
        Ok(match backend {
            Backend::Fused => Inner::Fused(Box::new(Fused::new(state, hyper, batch))),
            Backend::Candle => Inner::Candle(Box::new(
                Reference::from_state(&state, hyper).map_err(candle_err)?,
            )),
        })
    }

    /// Network widths.
    pub fn dims(&self) -> Dims {
        self.id.dims
    }
    /// Approach and shape this learner is for.
    pub fn identity(&self) -> &Identity {
        &self.id
    }
    /// The backend in use.
    pub fn backend(&self) -> Backend {
        match self.inner {
            Inner::Fused(_) => Backend::Fused,
            Inner::Candle(_) => Backend::Candle,
        }
    }

    /// Bytes acting on `n` rows allocates (the fused path's layers and the
    /// sampling noise), for `cfg`'s networks of `obs_dim` → `act_dim`.
    pub fn act_bytes_for(cfg: &Config, obs_dim: usize, act_dim: usize, n: usize) -> u64 {
        let d = Dims {
            obs: obs_dim,
            act: act_dim,
            hidden: cfg.sac.hidden,
        };
        Fused::act_bytes_for(d, n).saturating_add((n as u64).saturating_mul(act_dim as u64 * 4))
    }

    /// Actions for `n` observations `obs [n, obs_dim]` into `out [n, act_dim]`,
    /// each in [−1, 1]: `tanh(mean)` when `deterministic`, else a sample with
    /// noise from the learner's stream.
    pub fn act(&mut self, obs: &[f32], n: usize, deterministic: bool, out: &mut [f32]) {
        let ad = self.id.dims.act;
        if !deterministic {
            self.act_eps.resize(n * ad, 0.0);
            fill_normal(&mut self.rng, &mut self.act_eps);
        }
        let eps = (!deterministic).then_some(&self.act_eps[..]);
        match &mut self.inner {
            Inner::Fused(f) => f.act(obs, n, eps, out),
            Inner::Candle(r) => {
                let (mean, log_std) = r.policy(obs, n).expect("candle inference");
                for i in 0..n * ad {
                    let u = mean[i] + eps.map_or(0.0, |e| log_std[i].exp() * e[i]);
                    out[i] = u.tanh();
                }
            }
        }
    }

    /// Sample a batch from `replay` and do one update.
    pub fn update(&mut self, replay: &mut Replay) -> UpdateStats {
        self.update_then(replay, false)
    }

    /// [`Self::update`]; with `more`, the next update's batch and noise are
    /// drawn during this one, in parallel with it (same streams, same
    /// order, so the same values as drawing them later). With `more` the
    /// next call must be `update` or `update_then`, with `replay` unchanged.
    pub fn update_then(&mut self, replay: &mut Replay, more: bool) -> UpdateStats {
        if self.drawn_ahead {
            replay.take_next();
            let [a, b] = self.ahead.as_mut().expect("noise buffers");
            std::mem::swap(&mut self.eps_next, a);
            std::mem::swap(&mut self.eps, b);
            self.drawn_ahead = false;
        } else {
            replay.sample();
            fill_normal(&mut self.rng, &mut self.eps_next);
            fill_normal(&mut self.rng, &mut self.eps);
        }
        let (batch, next) = replay.batch_and_next();
        let [a, b] = self.ahead.as_mut().expect("noise buffers");
        let rng = &mut self.rng;
        let job = std::sync::Mutex::new(more.then_some(move || {
            next.draw();
            fill_normal(rng, a);
            fill_normal(rng, b);
        }));
        let side = || {
            if let Some(f) = job.lock().expect("side job").take() {
                f()
            }
        };
        let stats = step(
            &mut self.inner,
            &mut self.ema,
            self.id.dims,
            [&self.eps_next, &self.eps],
            batch,
            &side,
        );
        side();
        self.drawn_ahead = more;
        stats
    }

    /// One update on a given batch, with fresh noise from the learner's stream.
    pub fn update_on(&mut self, s: &Sample) -> UpdateStats {
        assert!(!self.drawn_ahead, "update_on after update_then(.., true)");
        fill_normal(&mut self.rng, &mut self.eps_next);
        fill_normal(&mut self.rng, &mut self.eps);
        step(
            &mut self.inner,
            &mut self.ema,
            self.id.dims,
            [&self.eps_next, &self.eps],
            s,
            &|| {},
        )
    }

    /// The moving average of the actor's weights, if kept.
    pub fn actor_average(&self) -> Option<&ActorEma> {
        self.ema.as_ref()
    }

    /// Act with the moving average of the actor's weights instead of the
    /// last ones (evaluation). Returns false, changing nothing, when there is
    /// no average or it has seen no update.
    pub fn act_with_average(&mut self) -> Result<bool> {
        let (s, averaged) = self.evaluated_state();
        if averaged {
            self.set_state(s)?;
        }
        Ok(averaged)
    }

    /// The state as evaluation acts with it: the actor's moving average in
    /// place of its weights when there is one (then true), else the state.
    pub fn evaluated_state(&self) -> (State, bool) {
        let mut s = self.state();
        match self.ema.as_ref().filter(|e| e.updates() > 0) {
            Some(e) => {
                s.actor = e.weights_f32();
                (s, true)
            }
            None => (s, false),
        }
    }

    /// Parameters and optimiser state.
    pub fn state(&self) -> State {
        match &self.inner {
            Inner::Fused(f) => f.state.clone(),
            Inner::Candle(r) => r.to_state().expect("candle export"),
        }
    }

    /// Replace parameters and optimiser state (same shape and batch norm).
    pub fn set_state(&mut self, s: State) -> Result<()> {
        assert_eq!(s.dims, self.id.dims);
        assert_eq!(s.batch_norm(), self.id.batch_norm, "batch norm differs");
        match &mut self.inner {
            Inner::Fused(f) => f.set_state(s),
            Inner::Candle(r) => **r = Reference::from_state(&s, self.hyper).map_err(candle_err)?,
        }
        Ok(())
    }

    /// The noise stream (resume state).
    pub fn rng(&self) -> &Xoshiro256PlusPlus {
        &self.rng
    }
    /// Replace the noise stream (resume).
    pub fn set_rng(&mut self, rng: Xoshiro256PlusPlus) {
        self.rng = rng;
    }

    /// Save a checkpoint with extra metadata (atomic write).
    pub fn save_with(&self, path: &Path, extra: &BTreeMap<String, String>) -> Result<()> {
        checkpoint::save(path, &self.id, &self.state(), self.ema.as_ref(), extra)
    }
    /// Save a checkpoint (atomic write).
    pub fn save(&self, path: &Path) -> Result<()> {
        self.save_with(path, &BTreeMap::new())
    }
    /// Load a checkpoint of the same approach and shape; returns its metadata.
    /// Its actor average is restored when this learner keeps one; a file
    /// without one leaves the average empty (it restarts from the next update).
    pub fn load(&mut self, path: &Path) -> Result<BTreeMap<String, String>> {
        let horizon = self.ema.as_ref().map(ActorEma::horizon);
        let (s, meta, ema) = checkpoint::load(path, &self.id, horizon)?;
        let n_actor = s.actor.len();
        self.set_state(s)?;
        if let Some(h) = horizon {
            self.ema = Some(ema.unwrap_or_else(|| ActorEma::new(h, n_actor)));
        }
        Ok(meta)
    }

    /// The fused backend, if in use (tests, benches).
    pub fn fused_mut(&mut self) -> Option<&mut Fused> {
        match &mut self.inner {
            Inner::Fused(f) => Some(f),
            Inner::Candle(_) => None,
        }
    }
}

/// One update of `inner` on `s` with noise `[eps_next, eps]`, running
/// `side` alongside (the fused path runs it as a task of the update; candle
/// after it), then the actor's moving average when kept.
fn step(
    inner: &mut Inner,
    ema: &mut Option<ActorEma>,
    dims: Dims,
    [eps_next, eps]: [&[f32]; 2],
    s: &Sample,
    side: &(dyn Fn() + Sync),
) -> UpdateStats {
    let b = Batch {
        n: s.n,
        obs: &s.obs,
        act: &s.act,
        rew: &s.rew,
        next_obs: &s.next_obs,
        term: &s.term,
        eps_next,
        eps,
    };
    let stats = match inner {
        Inner::Fused(f) => f.update_with(&b, side),
        Inner::Candle(r) => {
            let tb = TBatch::new(dims, &b).expect("candle batch");
            let stats = r.update(&tb).expect("candle update");
            side();
            stats
        }
    };
    if let Some(e) = ema {
        match inner {
            Inner::Fused(f) => e.update(&f.state.actor),
            Inner::Candle(r) => e.update(&r.to_state().expect("candle export").actor),
        }
    }
    stats
}
