//! Preallocated scratch of the fused SAC update (docs/MODEL.md §7): per-piece
//! activations, caches and partial gradients for the [`PIECES`] fixed pieces
//! of the batch, the reduced gradients, the transposed weight copies the
//! forward passes read and the normalised observations of the input batch
//! norms. Nothing here allocates after [`Workspace::new`].

use super::{Dims, State, PIECES};
use crate::batch_norm::{self as bn, NETS};
use crate::mlp::LiveUnits;
use crate::team::Team;
use std::ops::Range;
use std::sync::RwLock;

/// Per-piece scratch. The update's phases ([`crate::team`]) run tasks of
/// different pieces, and of the two critics of one piece, at the same time,
/// so each part a task writes sits behind its own lock (never contended:
/// the phase order keeps writers apart).
pub(super) struct Piece {
    pub(super) rows: Range<usize>,
    pub(super) main: RwLock<PieceMain>,
    /// Scratch and partial gradient of critic 1 and critic 2.
    pub(super) q: [RwLock<PieceQ>; 2],
}

/// The actor's activations and caches, the critic inputs, targets and the
/// actor's partial gradient of one piece.
pub(super) struct PieceMain {
    pub(super) ah0: Vec<f32>,
    pub(super) ah1: Vec<f32>,
    pub(super) head: Vec<f32>,
    pub(super) a: Vec<f32>,
    pub(super) std: Vec<f32>,
    pub(super) pass: Vec<f32>,
    pub(super) logp: Vec<f32>,
    /// Critic input rows `[obs | act]`.
    pub(super) x: Vec<f32>,
    /// Critic targets.
    pub(super) y: Vec<f32>,
    pub(super) dh0: Vec<f32>,
    pub(super) dh1: Vec<f32>,
    pub(super) dx: Vec<f32>,
    pub(super) sel: Vec<usize>,
    pub(super) da: Vec<f32>,
    pub(super) dhead: Vec<f32>,
    pub(super) ga: Vec<f32>,
    /// The live units of the actor's last forward pass over the piece.
    pub(super) alive: LiveUnits,
    /// (actor loss, Σ log π) of the piece's rows.
    pub(super) sums: [f64; 2],
}

/// One critic's activations, output, output gradient and partial parameter
/// gradient over one piece.
pub(super) struct PieceQ {
    pub(super) h0: Vec<f32>,
    pub(super) h1: Vec<f32>,
    pub(super) qo: Vec<f32>,
    pub(super) dq: Vec<f32>,
    pub(super) dh0: Vec<f32>,
    pub(super) dh1: Vec<f32>,
    pub(super) g: Vec<f32>,
    /// The live units of the critic's last forward pass over the piece.
    pub(super) live: LiveUnits,
}

/// Preallocated scratch of the update for one batch size.
pub struct Workspace {
    pub(super) dims: Dims,
    pub(super) batch: usize,
    pub(super) pieces: Vec<Piece>,
    pub(super) team: Team,
    /// Gradient of the critic loss w.r.t. `State::q` (after `critic_grads`).
    pub grad_q: Vec<f32>,
    /// Gradient of the actor loss w.r.t. `State::actor` (after `actor_grads`).
    pub grad_actor: Vec<f32>,
    /// Gradient of the temperature loss w.r.t. log α (after `actor_grads`).
    pub grad_log_alpha: f32,
    pub(super) actor_t: Vec<f32>,
    pub(super) q_t: Vec<f32>,
    pub(super) q_target_t: Vec<f32>,
    pub(super) bn: BnScratch,
}

/// Scratch of the input batch norms (used when the state has them).
pub(super) struct BnScratch {
    /// Mean, biased variance and √(σ² + ε) of the batch's observations, `[obs]` each.
    pub(super) mean: Vec<f32>,
    pub(super) var: Vec<f32>,
    pub(super) std: Vec<f32>,
    /// Per network `[running mean | √(running var + ε)]`, `[NETS × 2·obs]`.
    pub(super) running: Vec<f32>,
    /// The batch's observations normalised by the batch statistics, `[batch, obs]`.
    pub(super) obs: Vec<f32>,
    /// Next observations normalised by the actor's running statistics.
    pub(super) next_actor: Vec<f32>,
    /// Next observations normalised by each target critic's running statistics.
    pub(super) next_q: [Vec<f32>; 2],
}

/// `(mean, std)` normalising by network `net`'s running statistics, from
/// [`BnScratch::running`].
pub(super) fn running_norm(running: &[f32], net: usize, obs: usize) -> (&[f32], &[f32]) {
    running[bn::net_range(net, obs)].split_at(obs)
}

impl BnScratch {
    fn new(obs: usize, batch: usize) -> Self {
        let z = |n: usize| vec![0f32; n];
        Self {
            mean: z(obs),
            var: z(obs),
            std: z(obs),
            running: z(NETS * 2 * obs),
            obs: z(batch * obs),
            next_actor: z(batch * obs),
            next_q: [z(batch * obs), z(batch * obs)],
        }
    }

    /// Refresh the running normalisers from `State::bn` (`[mean | var]` per network).
    pub(super) fn refresh(&mut self, stats: &[f32], obs: usize) {
        for net in 0..NETS {
            let (mean, std) = self.running[bn::net_range(net, obs)].split_at_mut(obs);
            mean.copy_from_slice(&stats[bn::mean_range(net, obs)]);
            bn::std_of(&stats[bn::var_range(net, obs)], std);
        }
    }
}

impl Workspace {
    /// Scratch for batches of `batch` rows (`batch ≥ PIECES`).
    pub fn new(dims: Dims, batch: usize) -> Self {
        assert!(batch >= PIECES, "batch {batch} < {PIECES} pieces");
        let (h, act, qin) = (dims.hidden, dims.act, dims.obs + dims.act);
        let (na, nq) = (dims.actor().len(), 2 * dims.critic().len());
        let pieces = (0..PIECES)
            .map(|k| {
                let rows = k * batch / PIECES..(k + 1) * batch / PIECES;
                let p = rows.len();
                let z = |n: usize| vec![0f32; n];
                let q = || {
                    RwLock::new(PieceQ {
                        h0: z(p * h),
                        h1: z(p * h),
                        qo: z(p),
                        dq: z(p),
                        dh0: z(p * h),
                        dh1: z(p * h),
                        g: z(nq / 2),
                        live: LiveUnits::default(),
                    })
                };
                Piece {
                    rows,
                    main: RwLock::new(PieceMain {
                        ah0: z(p * h),
                        ah1: z(p * h),
                        head: z(p * 2 * act),
                        a: z(p * act),
                        std: z(p * act),
                        pass: z(p * act),
                        logp: z(p),
                        x: z(p * qin),
                        y: z(p),
                        dh0: z(p * h),
                        dh1: z(p * h),
                        dx: z(p * qin),
                        sel: vec![0; p],
                        da: z(p * act),
                        dhead: z(p * 2 * act),
                        ga: z(na),
                        alive: LiveUnits::default(),
                        sums: [0.0; 2],
                    }),
                    q: [q(), q()],
                }
            })
            .collect();
        Self {
            dims,
            batch,
            pieces,
            team: Team::default(),
            grad_q: vec![0.0; nq],
            grad_actor: vec![0.0; na],
            grad_log_alpha: 0.0,
            actor_t: vec![0.0; na],
            q_t: vec![0.0; nq],
            q_target_t: vec![0.0; nq],
            bn: BnScratch::new(dims.obs, batch),
        }
    }

    /// Refresh the transposed weight copies (and the batch-norm running
    /// normalisers) from `s`; call after any change of `s` made outside
    /// [`update`](super::update).
    pub fn sync(&mut self, s: &State) {
        let (a, c) = (self.dims.actor(), self.dims.critic());
        a.transposed(&s.actor, &mut self.actor_t);
        let n = c.len();
        for k in 0..2 {
            c.transposed(&s.q[k * n..(k + 1) * n], &mut self.q_t[k * n..(k + 1) * n]);
            c.transposed(
                &s.q_target[k * n..(k + 1) * n],
                &mut self.q_target_t[k * n..(k + 1) * n],
            );
        }
        if s.batch_norm() {
            self.bn.refresh(&s.bn, self.dims.obs);
        }
    }

    /// The transposed actor parameters (for inference from the same copy).
    pub fn actor_t(&self) -> &[f32] {
        &self.actor_t
    }

    /// `(mean, std)` of the actor's running statistics, for inference with
    /// input batch norm (meaningful after [`sync`](Self::sync) of such a state).
    pub fn actor_norm(&self) -> (&[f32], &[f32]) {
        running_norm(&self.bn.running, bn::ACTOR, self.dims.obs)
    }
}
