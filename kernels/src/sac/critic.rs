//! The critic half of the fused SAC update (docs/MODEL.md §7; step 1 of the module
//! header in `sac/mod.rs`), as tasks of the update's phases:
//!
//! - [`target_task`], per piece: a' ~ π(·|s'), both target critics,
//!   `y = r + γ(1 − term)(min(Q1ₜ, Q2ₜ)(s', a') − α log π(a'|s'))`, then the
//!   online critics' input rows `[s | a]`;
//! - [`critic_task`], per piece and critic: `Q(s, a)`, the gradient of
//!   `mean((Q − y)²)` w.r.t. the critic's parameters;
//! - [`critic_stats`]: the loss and mean Q1, summed in the order of the
//!   single-pass update this replaced (pieces, then critic 1 and 2, then rows).

use super::workspace::{Piece, PieceMain, PieceQ};
use super::{concat, Batch, Ctx, Inputs};
use crate::mlp::{mlp_backward, mlp_forward, mlp_forward_live};
use crate::squashed_gaussian::{self as sg, SgCache};
use std::ops::Range;

/// Actor forward + squashed-Gaussian sample of `rows` rows of `obs` into `pm`
/// (with `backward`, its live units too, for the actor's backward pass).
pub(super) fn actor_sample(
    c: &Ctx,
    actor_t: &[f32],
    obs: &[f32],
    eps: &[f32],
    rows: usize,
    pm: &mut PieceMain,
    backward: bool,
) {
    let d = c.dims;
    let (h0, h1, head) = (&mut pm.ah0, &mut pm.ah1, &mut pm.head);
    if backward {
        mlp_forward_live(d.actor(), actor_t, obs, rows, h0, h1, head, &mut pm.alive);
    } else {
        mlp_forward(d.actor(), actor_t, obs, rows, h0, h1, head);
    }
    let mut cache = SgCache {
        action: &mut pm.a,
        std: &mut pm.std,
        pass: &mut pm.pass,
        logp: &mut pm.logp,
    };
    let hy = &c.hy;
    sg::forward(
        &pm.head,
        eps,
        d.act,
        rows,
        hy.log_std_min,
        hy.log_std_max,
        &mut cache,
    );
}

/// Targets `y` of the piece `rows` and its online-critic input rows `x`.
/// `targets_t` are the transposed target critics.
#[allow(clippy::too_many_arguments)]
pub(super) fn target_task(
    c: &Ctx,
    b: &Batch,
    inp: &Inputs,
    actor_t: &[f32],
    targets_t: [&[f32]; 2],
    rows: Range<usize>,
    pm: &mut PieceMain,
    pq: [&mut PieceQ; 2],
) {
    let (od, ad) = (c.dims.obs, c.dims.act);
    let (r0, n) = (rows.start, rows.len());
    let next_obs = &inp.next_actor[r0 * od..];
    actor_sample(c, actor_t, next_obs, &b.eps_next[r0 * ad..], n, pm, false);
    let net = c.dims.critic();
    for (k, q) in pq.into_iter().enumerate() {
        // Without batch norm both target critics read the same s'.
        if k == 0 || c.batch_norm {
            concat(&inp.next_q[k][r0 * od..], &pm.a, od, ad, n, &mut pm.x);
        }
        mlp_forward(net, targets_t[k], &pm.x, n, &mut q.h0, &mut q.h1, &mut q.qo);
        if k == 0 {
            pm.y[..n].copy_from_slice(&q.qo[..n]);
        } else {
            for r in 0..n {
                let min_q = pm.y[r].min(q.qo[r]);
                let boot = 1.0 - b.term[r0 + r];
                pm.y[r] = b.rew[r0 + r] + c.hy.gamma * boot * (min_q - c.alpha * pm.logp[r]);
            }
        }
    }
    concat(&inp.obs[r0 * od..], &b.act[r0 * ad..], od, ad, n, &mut pm.x);
}

/// Critic `q` (parameters; `q_t` transposed) on the piece's rows `x`: its
/// output, output gradient and partial parameter gradient into `pq`.
pub(super) fn critic_task(
    c: &Ctx,
    q: &[f32],
    q_t: &[f32],
    rows: usize,
    pm: &PieceMain,
    pq: &mut PieceQ,
) {
    let net = c.dims.critic();
    let PieceQ {
        h0,
        h1,
        qo,
        dq,
        dh0,
        dh1,
        g,
        live,
    } = pq;
    mlp_forward_live(net, q_t, &pm.x, rows, h0, h1, qo, live);
    for r in 0..rows {
        dq[r] = 2.0 * (qo[r] - pm.y[r]) * c.inv_n;
    }
    mlp_backward(
        net,
        q,
        &pm.x,
        rows,
        h0,
        h1,
        dq,
        dh0,
        dh1,
        Some(g),
        None,
        Some(live),
    );
}

/// `(critic loss, mean Q1)` over the batch after the critic tasks.
pub(super) fn critic_stats(pieces: &[Piece], n: usize) -> (f32, f32) {
    let (mut loss, mut sum_q) = (0f64, 0f64);
    for pc in pieces {
        let (pm, rows) = (pc.main.read().unwrap(), pc.rows.len());
        let (mut l, mut s) = (0f64, 0f64);
        for (k, q) in pc.q.iter().enumerate() {
            let q = q.read().unwrap();
            for r in 0..rows {
                let e = q.qo[r] - pm.y[r];
                l += (e * e) as f64;
                if k == 0 {
                    s += q.qo[r] as f64;
                }
            }
        }
        loss += l;
        sum_q += s;
    }
    ((loss / n as f64) as f32, (sum_q / n as f64) as f32)
}
