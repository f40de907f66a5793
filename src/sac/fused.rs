//! The fused SAC backend (docs/MODEL.md §7): [`batchsim_kernels::sac`] behind the same
//! interface as the candle [`Reference`](super::reference::Reference):
//! the same [`State`], the same batch and noise in, the same statistics out.
//! Owns its preallocated workspaces; inference reuses a scratch that grows
//! once to the largest observation count seen. With input batch norm,
//! inference normalises by the actor's running statistics.

use super::nets::{tensor_specs, Buf, Dims, State};
use super::reference::Grads;
use batchsim_kernels::batch_norm as bn;
use batchsim_kernels::sac::{self as k, Batch, Hyper, Stats, Workspace};
use batchsim_kernels::squashed_gaussian as sg;
use rayon::prelude::*;

/// Rows per parallel inference chunk (fixed, so results do not depend on
/// the thread count).
pub const INFER_CHUNK: usize = 256;

/// The fused learner.
pub struct Fused {
    pub state: State,
    hyper: Hyper,
    ws: Workspace,
    h0: Vec<f32>,
    h1: Vec<f32>,
    head: Vec<f32>,
    /// Normalised observations (batch norm only).
    xn: Vec<f32>,
}

impl Fused {
    /// From a state, for batches of `batch` rows.
    pub fn new(state: State, hyper: Hyper, batch: usize) -> Self {
        let mut ws = Workspace::new(state.dims, batch);
        ws.sync(&state);
        Self {
            state,
            hyper,
            ws,
            h0: vec![],
            h1: vec![],
            head: vec![],
            xn: vec![],
        }
    }

    /// Replace the state (after a load).
    pub fn set_state(&mut self, s: State) {
        self.state = s;
        self.ws.sync(&self.state);
    }

    /// One SAC update.
    pub fn update(&mut self, b: &Batch) -> Stats {
        k::update(&mut self.state, &self.hyper, b, &mut self.ws)
    }

    /// [`Self::update`], running `side` in parallel with it ([`k::update_with`]).
    pub fn update_with(&mut self, b: &Batch, side: &(dyn Fn() + Sync)) -> Stats {
        k::update_with(&mut self.state, &self.hyper, b, &mut self.ws, side)
    }

    /// Critic loss, mean Q1 and named gradients w.r.t. q1, q2 (no step).
    pub fn critic_grads(&mut self, b: &Batch) -> (f32, f32, Grads) {
        let (loss, mq) = k::critic_grads(&self.state, &self.hyper, b, &mut self.ws);
        (loss, mq, self.named(Buf::Q))
    }

    /// Actor loss, alpha loss, mean log π and named gradients w.r.t. the
    /// actor and log α (no step).
    pub fn actor_grads(&mut self, b: &Batch) -> (f32, f32, f32, Grads) {
        let (loss, al, lp) = k::actor_grads(&self.state, &self.hyper, b, &mut self.ws);
        let mut g = self.named(Buf::Actor);
        g.insert("log_alpha".into(), vec![self.ws.grad_log_alpha]);
        (loss, al, lp, g)
    }

    fn named(&self, buf: Buf) -> Grads {
        let src = match buf {
            Buf::Q => &self.ws.grad_q,
            _ => &self.ws.grad_actor,
        };
        tensor_specs(self.state.dims)
            .into_iter()
            .filter(|sp| sp.buf == buf)
            .map(|sp| (sp.name, src[sp.range].to_vec()))
            .collect()
    }

    /// Bytes [`Self::act`] allocates for `n` rows: the two hidden layers,
    /// the head and (with batch norm) the normalised input.
    pub fn act_bytes_for(d: Dims, n: usize) -> u64 {
        let per_row = (2 * d.hidden + 2 * d.act + d.obs) as u64 * 4;
        (n as u64).saturating_mul(per_row)
    }

    /// Actions for `n` observations `obs [n, obs_dim]` into `out [n, act]`:
    /// `tanh(mean)` when `eps` is `None`, else the squashed sample with
    /// noise `eps [n, act]`.
    pub fn act(&mut self, obs: &[f32], n: usize, eps: Option<&[f32]>, out: &mut [f32]) {
        let d: Dims = self.state.dims;
        let (h, od, ad) = (d.hidden, d.obs, d.act);
        assert!(obs.len() >= n * od && out.len() >= n * ad);
        let norm = self.state.batch_norm().then(|| self.ws.actor_norm());
        if self.h0.len() < n * h {
            self.h0.resize(n * h, 0.0);
            self.h1.resize(n * h, 0.0);
            self.head.resize(n * 2 * ad, 0.0);
        }
        if norm.is_some() && self.xn.len() < n * od {
            self.xn.resize(n * od, 0.0);
        }
        let c = INFER_CHUNK;
        let obs = match norm {
            Some((mean, std)) => {
                self.xn[..n * od]
                    .par_chunks_mut(c * od)
                    .zip(obs[..n * od].par_chunks(c * od))
                    .for_each(|(xn, o)| bn::normalize(o, o.len() / od, od, mean, std, xn));
                &self.xn[..n * od]
            }
            None => obs,
        };
        let at = self.ws.actor_t();
        let (ls_min, ls_max) = (self.hyper.log_std_min, self.hyper.log_std_max);
        self.h0[..n * h]
            .par_chunks_mut(c * h)
            .zip(self.h1[..n * h].par_chunks_mut(c * h))
            .zip(self.head[..n * 2 * ad].par_chunks_mut(c * 2 * ad))
            .zip(obs[..n * od].par_chunks(c * od))
            .zip(out[..n * ad].par_chunks_mut(c * ad))
            .enumerate()
            .for_each(|(i, ((((h0, h1), head), o), out))| {
                let rows = o.len() / od;
                k::policy_head(d, at, o, rows, h0, h1, head);
                match eps {
                    None => sg::deterministic(head, ad, rows, out),
                    Some(e) => {
                        // Per-row scratch on the stack (act ≤ 8), no allocation.
                        for r in 0..rows {
                            let mut a = [0f32; 8];
                            let (mut s, mut p, mut l) = ([0f32; 8], [0f32; 8], [0f32; 1]);
                            let mut cache = sg::SgCache {
                                action: &mut a[..ad],
                                std: &mut s[..ad],
                                pass: &mut p[..ad],
                                logp: &mut l,
                            };
                            let er = &e[(i * c + r) * ad..(i * c + r + 1) * ad];
                            sg::forward(&head[r * 2 * ad..], er, ad, 1, ls_min, ls_max, &mut cache);
                            out[r * ad..(r + 1) * ad].copy_from_slice(&a[..ad]);
                        }
                    }
                }
            });
    }
}
