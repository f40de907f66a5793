//! The fused Soft Actor-Critic update (Haarnoja et al. 2018; SPEC §7) over
//! flat `f32` parameter slices, in CleanRL `sac_continuous_action.py` order:
//!
//! 1. critic: `y = r + γ(1 − term)(min(Q1ₜ, Q2ₜ)(s', a') − α log π(a'|s'))`,
//!    `L_Q = mean((Q1 − y)²) + mean((Q2 − y)²)`, Adam on both critics;
//! 2. actor (with the updated critics): `L_π = mean(α log π(a|s) − min(Q1, Q2)(s, a))`,
//!    Adam on the actor;
//! 3. temperature: `L_α = −log α · mean(log π + H̄)` (log π detached, from step 2),
//!    Adam on `log α`;
//! 4. polyak τ on the target critics.
//!
//! With input batch norm (`State::bn` non-empty; [`crate::batch_norm`] says
//! which statistics each pass uses) the passes read normalised copies of the
//! observation columns, prepared once per update before the pieces run, and
//! the running statistics step at the end of the update.
//!
//! α = exp(log α) as it stood at the start of the update. The batch is cut
//! into [`PIECES`] fixed pieces whatever the thread count; each piece writes
//! its own partial gradients and the pieces are summed in index order, so
//! results are bit-identical for any rayon pool size. Nothing allocates
//! after [`Workspace::new`].

use crate::adam::{adam_step, AdamParams};
use crate::batch_norm as bn;
pub use crate::mlp::{mlp_backward, mlp_forward, Mlp};
use crate::polyak::polyak;
use crate::squashed_gaussian::{self as sg, SgCache};
use rayon::prelude::*;
use workspace::{running_norm, Piece};

mod state;
mod workspace;
pub use state::{Batch, Dims, Hyper, State, Stats};
pub use workspace::Workspace;

/// Number of batch pieces (fixed, independent of the thread count).
pub const PIECES: usize = 4;

/// Rows `[obs | act]` into `x [rows, obs + act]`.
fn concat(obs: &[f32], act: &[f32], od: usize, ad: usize, rows: usize, x: &mut [f32]) {
    for r in 0..rows {
        x[r * (od + ad)..r * (od + ad) + od].copy_from_slice(&obs[r * od..(r + 1) * od]);
        x[r * (od + ad) + od..(r + 1) * (od + ad)].copy_from_slice(&act[r * ad..(r + 1) * ad]);
    }
}

/// The observation columns the passes of an update read: the batch's own
/// without batch norm, else the normalised copies in the workspace.
struct Inputs<'a> {
    /// s, for the online networks in their losses.
    obs: &'a [f32],
    /// s', for the actor sampling a' for the critic target.
    next_actor: &'a [f32],
    /// s', for each target critic.
    next_q: [&'a [f32]; 2],
}

/// Normalise the observation columns of `b` into `ws` (no-op without batch
/// norm): batch statistics of s, running statistics for the s' passes.
fn normalise_inputs(s: &State, b: &Batch, ws: &mut Workspace) {
    if !s.batch_norm() {
        return;
    }
    let (od, n, w) = (s.dims.obs, b.n, &mut ws.bn);
    bn::batch_stats(b.obs, n, od, &mut w.mean, &mut w.var);
    bn::std_of(&w.var, &mut w.std);
    bn::normalize(b.obs, n, od, &w.mean, &w.std, &mut w.obs);
    let (mean, std) = running_norm(&w.running, bn::ACTOR, od);
    bn::normalize(b.next_obs, n, od, mean, std, &mut w.next_actor);
    for (k, out) in w.next_q.iter_mut().enumerate() {
        let (mean, std) = running_norm(&w.running, bn::Q_TARGET[k], od);
        bn::normalize(b.next_obs, n, od, mean, std, out);
    }
}

/// The inputs of the passes (after [`normalise_inputs`]).
fn inputs<'a>(s: &State, b: &Batch<'a>, w: &'a workspace::BnScratch) -> Inputs<'a> {
    if s.batch_norm() {
        Inputs {
            obs: &w.obs,
            next_actor: &w.next_actor,
            next_q: [&w.next_q[0], &w.next_q[1]],
        }
    } else {
        Inputs {
            obs: b.obs,
            next_actor: b.next_obs,
            next_q: [b.next_obs, b.next_obs],
        }
    }
}

/// Actor forward + squashed-Gaussian sample for one piece.
fn actor_sample(
    s: &State,
    ws_actor_t: &[f32],
    hy: &Hyper,
    obs: &[f32],
    eps: &[f32],
    pc: &mut Piece,
) {
    let d = s.dims;
    let rows = pc.rows.len();
    mlp_forward(
        d.actor(),
        ws_actor_t,
        obs,
        rows,
        &mut pc.ah0,
        &mut pc.ah1,
        &mut pc.head,
    );
    let mut c = SgCache {
        action: &mut pc.a,
        std: &mut pc.std,
        pass: &mut pc.pass,
        logp: &mut pc.logp,
    };
    sg::forward(
        &pc.head,
        eps,
        d.act,
        rows,
        hy.log_std_min,
        hy.log_std_max,
        &mut c,
    );
}

/// Gradient of the critic loss w.r.t. `s.q` into `ws.grad_q`; returns
/// `(critic_loss, mean Q1)`. Reads `ws`'s transposed copies (see `sync`).
pub fn critic_grads(s: &State, hy: &Hyper, b: &Batch, ws: &mut Workspace) -> (f32, f32) {
    normalise_inputs(s, b, ws);
    critic_pass(s, hy, b, ws)
}

/// [`critic_grads`] on inputs already normalised by [`normalise_inputs`].
fn critic_pass(s: &State, hy: &Hyper, b: &Batch, ws: &mut Workspace) -> (f32, f32) {
    let d = s.dims;
    assert_eq!(b.n, ws.batch);
    let (c, nc) = (d.critic(), d.critic().len());
    let (od, ad) = (d.obs, d.act);
    let alpha = s.log_alpha.exp();
    let inv_n = 1.0 / b.n as f32;
    let (actor_t, q_t, qt_t) = (&ws.actor_t, &ws.q_t, &ws.q_target_t);
    let inp = inputs(s, b, &ws.bn);
    ws.pieces.par_iter_mut().for_each(|pc| {
        let (r0, rows) = (pc.rows.start, pc.rows.len());
        let next_obs = &inp.next_actor[r0 * od..];
        actor_sample(s, actor_t, hy, next_obs, &b.eps_next[r0 * ad..], pc);
        for k in 0..2 {
            // Without batch norm both target critics read the same s'.
            if k == 0 || s.batch_norm() {
                concat(&inp.next_q[k][r0 * od..], &pc.a, od, ad, rows, &mut pc.x);
            }
            let [h0, h1] = &mut pc.qh[k];
            mlp_forward(c, &qt_t[k * nc..], &pc.x, rows, h0, h1, &mut pc.qo[k]);
        }
        for r in 0..rows {
            let min_q = pc.qo[0][r].min(pc.qo[1][r]);
            let boot = 1.0 - b.term[r0 + r];
            pc.y[r] = b.rew[r0 + r] + hy.gamma * boot * (min_q - alpha * pc.logp[r]);
        }
        concat(
            &inp.obs[r0 * od..],
            &b.act[r0 * ad..],
            od,
            ad,
            rows,
            &mut pc.x,
        );
        let (mut loss, mut sum_q) = (0f64, 0f64);
        for k in 0..2 {
            let [h0, h1] = &mut pc.qh[k];
            mlp_forward(c, &q_t[k * nc..], &pc.x, rows, h0, h1, &mut pc.qo[k]);
            for r in 0..rows {
                let e = pc.qo[k][r] - pc.y[r];
                loss += (e * e) as f64;
                pc.dq[r] = 2.0 * e * inv_n;
                if k == 0 {
                    sum_q += pc.qo[k][r] as f64;
                }
            }
            let g = &mut pc.gq[k * nc..(k + 1) * nc];
            let q = &s.q[k * nc..(k + 1) * nc];
            mlp_backward(
                c,
                q,
                &pc.x,
                rows,
                h0,
                h1,
                &pc.dq,
                &mut pc.dh0,
                &mut pc.dh1,
                Some(g),
                None,
            );
        }
        pc.sums = [loss, sum_q];
    });
    reduce(&ws.pieces, |p| &p.gq, &mut ws.grad_q);
    let loss: f64 = ws.pieces.iter().map(|p| p.sums[0]).sum();
    let sq: f64 = ws.pieces.iter().map(|p| p.sums[1]).sum();
    ((loss / b.n as f64) as f32, (sq / b.n as f64) as f32)
}

/// Gradient of the actor loss w.r.t. `s.actor` into `ws.grad_actor` and of
/// the temperature loss into `ws.grad_log_alpha`; returns
/// `(actor_loss, alpha_loss, mean log π)`.
pub fn actor_grads(s: &State, hy: &Hyper, b: &Batch, ws: &mut Workspace) -> (f32, f32, f32) {
    normalise_inputs(s, b, ws);
    actor_pass(s, hy, b, ws)
}

/// [`actor_grads`] on inputs already normalised by [`normalise_inputs`].
fn actor_pass(s: &State, hy: &Hyper, b: &Batch, ws: &mut Workspace) -> (f32, f32, f32) {
    let d = s.dims;
    assert_eq!(b.n, ws.batch);
    let (c, nc) = (d.critic(), d.critic().len());
    let (od, ad) = (d.obs, d.act);
    let alpha = s.log_alpha.exp();
    let inv_n = 1.0 / b.n as f32;
    let (actor_t, q_t) = (&ws.actor_t, &ws.q_t);
    let inp = inputs(s, b, &ws.bn);
    ws.pieces.par_iter_mut().for_each(|pc| {
        let (r0, rows) = (pc.rows.start, pc.rows.len());
        let obs = &inp.obs[r0 * od..];
        actor_sample(s, actor_t, hy, obs, &b.eps[r0 * ad..], pc);
        concat(obs, &pc.a, od, ad, rows, &mut pc.x);
        for k in 0..2 {
            let [h0, h1] = &mut pc.qh[k];
            mlp_forward(c, &q_t[k * nc..], &pc.x, rows, h0, h1, &mut pc.qo[k]);
        }
        let (mut loss, mut sum_lp) = (0f64, 0f64);
        for r in 0..rows {
            let (q1, q2) = (pc.qo[0][r], pc.qo[1][r]);
            loss += (alpha * pc.logp[r] - q1.min(q2)) as f64;
            sum_lp += pc.logp[r] as f64;
        }
        // min(Q1, Q2) passes its gradient to one critic per row: gather each
        // critic's rows (stable order) and back-propagate only those.
        pc.da[..rows * ad].fill(0.0);
        let qin = od + ad;
        for k in 0..2 {
            let [h0, h1] = &mut pc.qh[k];
            let mut m = 0;
            for r in 0..rows {
                let first = pc.qo[0][r] <= pc.qo[1][r];
                if first == (k == 0) {
                    h0.copy_within(r * d.hidden..(r + 1) * d.hidden, m * d.hidden);
                    h1.copy_within(r * d.hidden..(r + 1) * d.hidden, m * d.hidden);
                    pc.xc[m * qin..(m + 1) * qin].copy_from_slice(&pc.x[r * qin..(r + 1) * qin]);
                    pc.sel[m] = r;
                    pc.dq[m] = -inv_n;
                    m += 1;
                }
            }
            if m == 0 {
                continue;
            }
            let q = &s.q[k * nc..(k + 1) * nc];
            let (dh0, dh1, dx) = (&mut pc.dh0, &mut pc.dh1, &mut pc.dx);
            mlp_backward(c, q, &pc.xc, m, h0, h1, &pc.dq, dh0, dh1, None, Some(dx));
            for t in 0..m {
                let r = pc.sel[t];
                for j in 0..ad {
                    pc.da[r * ad + j] += pc.dx[t * qin + od + j];
                }
            }
        }
        sg::backward(
            Some(&pc.da),
            alpha * inv_n,
            &b.eps[r0 * ad..],
            &pc.a,
            &pc.std,
            &pc.pass,
            ad,
            rows,
            &mut pc.dhead,
        );
        let (ah0, ah1) = (&pc.ah0, &pc.ah1);
        mlp_backward(
            d.actor(),
            &s.actor,
            obs,
            rows,
            ah0,
            ah1,
            &pc.dhead,
            &mut pc.dh0,
            &mut pc.dh1,
            Some(&mut pc.ga),
            None,
        );
        pc.sums = [loss, sum_lp];
    });
    reduce(&ws.pieces, |p| &p.ga, &mut ws.grad_actor);
    let loss: f64 = ws.pieces.iter().map(|p| p.sums[0]).sum();
    let mean_lp = ws.pieces.iter().map(|p| p.sums[1]).sum::<f64>() / b.n as f64;
    let h = mean_lp + hy.target_entropy as f64;
    ws.grad_log_alpha = -h as f32;
    let alpha_loss = -(s.log_alpha as f64) * h;
    (
        (loss / b.n as f64) as f32,
        alpha_loss as f32,
        mean_lp as f32,
    )
}

/// Elements per chunk of the parallel elementwise steps (reduce, Adam,
/// polyak). Every element is computed by the same operations whatever the
/// chunking or thread count, so results do not depend on either.
const CHUNK: usize = 2048;

/// `out = Σ_k pieces[k].field` in piece order, in parallel over chunks.
fn reduce(pieces: &[Piece], field: impl Fn(&Piece) -> &Vec<f32> + Sync, out: &mut [f32]) {
    out.par_chunks_mut(CHUNK).enumerate().for_each(|(c, o)| {
        let r = c * CHUNK..c * CHUNK + o.len();
        o.copy_from_slice(&field(&pieces[0])[r.clone()]);
        for p in &pieces[1..] {
            for (x, v) in o.iter_mut().zip(&field(p)[r.clone()]) {
                *x += *v;
            }
        }
    });
}

/// [`adam_step`] in parallel over chunks of the parameters (elementwise).
fn adam_par(h: &AdamParams, t: u64, p: &mut [f32], g: &[f32], m: &mut [f32], v: &mut [f32]) {
    (
        p.par_chunks_mut(CHUNK),
        g.par_chunks(CHUNK),
        m.par_chunks_mut(CHUNK),
        v.par_chunks_mut(CHUNK),
    )
        .into_par_iter()
        .for_each(|(p, g, m, v)| adam_step(h, t, p, g, m, v));
}

/// [`polyak`] in parallel over chunks (elementwise).
fn polyak_par(tau: f32, online: &[f32], target: &mut [f32]) {
    target
        .par_chunks_mut(CHUNK)
        .zip(online.par_chunks(CHUNK))
        .for_each(|(t, o)| polyak(tau, o, t));
}

/// One full SAC update of `s` on batch `b` (see the module header).
pub fn update(s: &mut State, hy: &Hyper, b: &Batch, ws: &mut Workspace) -> Stats {
    let alpha = s.log_alpha.exp();
    let adam = AdamParams::with_lr(hy.lr);
    normalise_inputs(s, b, ws);
    let (critic_loss, mean_q) = critic_pass(s, hy, b, ws);
    s.step += 1;
    let t = s.step;
    adam_par(&adam, t, &mut s.q, &ws.grad_q, &mut s.q_m, &mut s.q_v);
    let c = s.dims.critic();
    let nc = c.len();
    ws.q_t
        .par_chunks_mut(nc)
        .zip(s.q.par_chunks(nc))
        .for_each(|(dst, src)| c.transposed(src, dst));
    let (actor_loss, alpha_loss, mean_lp) = actor_pass(s, hy, b, ws);
    adam_par(
        &adam,
        t,
        &mut s.actor,
        &ws.grad_actor,
        &mut s.actor_m,
        &mut s.actor_v,
    );
    s.dims.actor().transposed(&s.actor, &mut ws.actor_t);
    let (mut la, mut am, mut av) = ([s.log_alpha], [s.alpha_m], [s.alpha_v]);
    adam_step(&adam, t, &mut la, &[ws.grad_log_alpha], &mut am, &mut av);
    (s.log_alpha, s.alpha_m, s.alpha_v) = (la[0], am[0], av[0]);
    // Polyak is elementwise, so stepping the transposed copies gives exactly
    // the transpose of the stepped targets (no transpose needed).
    let (q, qt, q_t, qt_t) = (&s.q, &mut s.q_target, &ws.q_t, &mut ws.q_target_t);
    rayon::join(
        || polyak_par(hy.tau, q, qt),
        || polyak_par(hy.tau, q_t, qt_t),
    );
    if s.batch_norm() {
        step_running_stats(s, ws, b.n);
    }
    Stats {
        critic_loss,
        actor_loss,
        alpha,
        alpha_loss,
        mean_q,
        entropy: -mean_lp,
    }
}

/// The end-of-update step of the batch-norm running statistics: actor, q1
/// and q2 one momentum step toward the batch's (μ, σ²), each target critic
/// a copy of its online critic; then the workspace's normalisers refresh.
fn step_running_stats(s: &mut State, ws: &mut Workspace, n: usize) {
    let od = s.dims.obs;
    let w = &ws.bn;
    for net in [bn::ACTOR, bn::Q[0], bn::Q[1]] {
        let (mean, var) = s.bn[bn::net_range(net, od)].split_at_mut(od);
        bn::update_running(mean, var, &w.mean, &w.var, n);
    }
    for k in 0..2 {
        let target = bn::net_range(bn::Q_TARGET[k], od).start;
        s.bn.copy_within(bn::net_range(bn::Q[k], od), target);
    }
    ws.bn.refresh(&s.bn, od);
}

/// Policy forward for inference over `rows` rows of `obs` with transposed
/// actor parameters `actor_t`; `h0`, `h1` `[rows, hidden]`, `head [rows, 2·act]`.
pub fn policy_head(
    d: Dims,
    actor_t: &[f32],
    obs: &[f32],
    rows: usize,
    h0: &mut [f32],
    h1: &mut [f32],
    head: &mut [f32],
) {
    mlp_forward(d.actor(), actor_t, obs, rows, h0, h1, head);
}
