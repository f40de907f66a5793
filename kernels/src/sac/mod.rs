//! The fused Soft Actor-Critic update (Haarnoja et al. 2018; docs/MODEL.md §7) over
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
//!
//! The update runs as one task graph of a two-member [`crate::team`]:
//! targets (per piece), critic gradients (per piece and critic), critic
//! steps (Adam and transposed copy per critic) and the loss, actor gradients
//! (per piece), polyak (per critic), actor steps (by layer); each task waits
//! only for the tasks whose results it reads (see `Tasks::deps`). The
//! temperature step follows on the calling thread.

use crate::adam::{adam_step, AdamParams};
use crate::batch_norm as bn;
pub use crate::mlp::{mlp_backward, mlp_forward, Mlp};
use crate::polyak::polyak;
use graph::{Task, Tasks};
use std::sync::{Mutex, RwLock};
use steps::{reduce_actor, reduce_critic, ActorStep, PhaseSlice};
use workspace::{running_norm, Piece, PieceMain, PieceQ};

mod actor;
mod critic;
mod graph;
mod state;
mod steps;
mod workspace;
pub use state::{Batch, Dims, Hyper, State, Stats};
pub use workspace::Workspace;

/// Number of batch pieces (fixed, independent of the thread count).
pub const PIECES: usize = 4;

/// What every task of an update reads: sizes, hyper-parameters, α, 1/n.
#[derive(Clone, Copy)]
struct Ctx {
    dims: Dims,
    hy: Hyper,
    alpha: f32,
    inv_n: f32,
    batch_norm: bool,
}

impl Ctx {
    fn new(s: &State, hy: &Hyper, b: &Batch) -> Self {
        Self {
            dims: s.dims,
            hy: *hy,
            alpha: s.log_alpha.exp(),
            inv_n: 1.0 / b.n as f32,
            batch_norm: s.batch_norm(),
        }
    }
}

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
fn inputs<'a>(batch_norm: bool, b: &Batch<'a>, w: &'a workspace::BnScratch) -> Inputs<'a> {
    if batch_norm {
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

/// Write guards of both critic scratches of a piece.
fn lock_q(pc: &Piece) -> [std::sync::RwLockWriteGuard<'_, PieceQ>; 2] {
    [pc.q[0].write().unwrap(), pc.q[1].write().unwrap()]
}

/// Phase tasks 0..2·PIECES: (piece, critic) of task `i`.
fn piece_critic(i: usize) -> (usize, usize) {
    (i / 2, i % 2)
}

/// Gradient of the critic loss w.r.t. `s.q` into `ws.grad_q`; returns
/// `(critic_loss, mean Q1)`. Reads `ws`'s transposed copies (see `sync`).
pub fn critic_grads(s: &State, hy: &Hyper, b: &Batch, ws: &mut Workspace) -> (f32, f32) {
    assert_eq!(b.n, ws.batch);
    normalise_inputs(s, b, ws);
    let c = Ctx::new(s, hy, b);
    let nc = s.dims.critic().len();
    let ws_ = &mut *ws;
    let (pieces, inp) = (&ws_.pieces, inputs(c.batch_norm, b, &ws_.bn));
    let (actor_t, q_t, qt_t) = (&ws_.actor_t, &ws_.q_t, &ws_.q_target_t);
    let targets_t = [&qt_t[..nc], &qt_t[nc..]];
    ws_.team.run(|m| {
        m.phase(PIECES, |p| {
            target_piece(&c, b, &inp, actor_t, targets_t, &pieces[p]);
        });
        m.phase(2 * PIECES, |i| {
            let (p, k) = piece_critic(i);
            let range = k * nc..(k + 1) * nc;
            critic_piece(&c, &s.q[range.clone()], &q_t[range], &pieces[p], k);
        });
    });
    for k in 0..2 {
        reduce_critic(&ws.pieces, k, &mut ws.grad_q[k * nc..(k + 1) * nc]);
    }
    critic::critic_stats(&ws.pieces, b.n)
}

/// The targets task of piece `pc` (see [`critic::target_task`]).
fn target_piece(
    c: &Ctx,
    b: &Batch,
    inp: &Inputs,
    actor_t: &[f32],
    targets_t: [&[f32]; 2],
    pc: &Piece,
) {
    let [q0, q1] = lock_q(pc);
    let pm = &mut *pc.main.write().unwrap();
    let pq = [&mut *{ q0 }, &mut *{ q1 }];
    critic::target_task(c, b, inp, actor_t, targets_t, pc.rows.clone(), pm, pq);
}

/// The gradient task of critic `k` (parameters `q`, transposed `q_t`) over
/// piece `pc` (see [`critic::critic_task`]).
fn critic_piece(c: &Ctx, q: &[f32], q_t: &[f32], pc: &Piece, k: usize) {
    let pm = pc.main.read().unwrap();
    let pq = &mut *pc.q[k].write().unwrap();
    critic::critic_task(c, q, q_t, pc.rows.len(), &pm, pq);
}

/// The actor-pass phase's task for piece `p` (see [`actor::actor_task`]).
#[allow(clippy::too_many_arguments)]
fn actor_piece(
    c: &Ctx,
    b: &Batch,
    inp: &Inputs,
    actor: &[f32],
    actor_t: &[f32],
    q: [&[f32]; 2],
    q_t: [&[f32]; 2],
    pc: &Piece,
) {
    let [q0, q1] = lock_q(pc);
    let pm: &mut PieceMain = &mut pc.main.write().unwrap();
    let pq = [&mut *{ q0 }, &mut *{ q1 }];
    actor::actor_task(
        c,
        b,
        inp.obs,
        actor,
        actor_t,
        q,
        q_t,
        pc.rows.clone(),
        pm,
        pq,
    );
}

/// `(actor loss, mean log π)` over the batch after the actor tasks.
fn actor_stats(pieces: &[Piece], n: usize) -> (f32, f64) {
    let sums: [_; PIECES] = std::array::from_fn(|p| pieces[p].main.read().unwrap().sums);
    let loss: f64 = sums.iter().map(|s| s[0]).sum();
    let mean_lp = sums.iter().map(|s| s[1]).sum::<f64>() / n as f64;
    ((loss / n as f64) as f32, mean_lp)
}

/// Gradient of the actor loss w.r.t. `s.actor` into `ws.grad_actor` and of
/// the temperature loss into `ws.grad_log_alpha`; returns
/// `(actor_loss, alpha_loss, mean log π)`.
pub fn actor_grads(s: &State, hy: &Hyper, b: &Batch, ws: &mut Workspace) -> (f32, f32, f32) {
    assert_eq!(b.n, ws.batch);
    normalise_inputs(s, b, ws);
    let c = Ctx::new(s, hy, b);
    let nc = s.dims.critic().len();
    let ws_ = &mut *ws;
    let (pieces, inp) = (&ws_.pieces, inputs(c.batch_norm, b, &ws_.bn));
    let (actor_t, q_t) = (&ws_.actor_t[..], &ws_.q_t);
    let q = [&s.q[..nc], &s.q[nc..]];
    let q_t = [&q_t[..nc], &q_t[nc..]];
    ws_.team.run(|m| {
        m.phase(PIECES, |p| {
            actor_piece(&c, b, &inp, &s.actor, actor_t, q, q_t, &pieces[p])
        });
    });
    let r = 0..ws.grad_actor.len();
    reduce_actor(&ws.pieces, r, &mut ws.grad_actor);
    alpha_grad(s, hy, ws)
}

/// After the actor tasks: the temperature gradient into `ws` and
/// `(actor_loss, alpha_loss, mean log π)`.
fn alpha_grad(s: &State, hy: &Hyper, ws: &mut Workspace) -> (f32, f32, f32) {
    let (loss, mean_lp) = actor_stats(&ws.pieces, ws.batch);
    let h = mean_lp + hy.target_entropy as f64;
    ws.grad_log_alpha = -h as f32;
    let alpha_loss = -(s.log_alpha as f64) * h;
    (loss, alpha_loss as f32, mean_lp as f32)
}

/// One critic's parameters, Adam moments, gradient and transposed copy
/// (a lock of the update's critic-step phase).
struct CriticStep<'a> {
    p: &'a mut [f32],
    m: &'a mut [f32],
    v: &'a mut [f32],
    g: &'a mut [f32],
    t: &'a mut [f32],
}

/// The two halves (critic 1, critic 2) of a `[2 · nc]` slice.
fn halves(x: &mut [f32]) -> [&mut [f32]; 2] {
    let (a, b) = x.split_at_mut(x.len() / 2);
    [a, b]
}

/// One full SAC update of `s` on batch `b` (see the module header).
pub fn update(s: &mut State, hy: &Hyper, b: &Batch, ws: &mut Workspace) -> Stats {
    update_with(s, hy, b, ws, &|| {})
}

/// [`update`], also running `side` once as one more task of the update's
/// graph, in parallel with the update's own tasks (the trainer draws the
/// next batch there). `side` must not touch `s`, `b` or `ws`.
pub fn update_with(
    s: &mut State,
    hy: &Hyper,
    b: &Batch,
    ws: &mut Workspace,
    side: &(dyn Fn() + Sync),
) -> Stats {
    assert_eq!(b.n, ws.batch);
    let c = Ctx::new(s, hy, b);
    let adam = AdamParams::with_lr(hy.lr);
    normalise_inputs(s, b, ws);
    s.step += 1;
    let t = s.step;
    let net = s.dims.critic();
    let Workspace {
        pieces,
        team,
        grad_q,
        grad_actor,
        actor_t,
        q_t,
        q_target_t,
        bn: bns,
        ..
    } = ws;
    let (pieces, inp) = (&pieces[..], inputs(c.batch_norm, b, bns));
    let [p0, p1] = halves(&mut s.q);
    let [m0, m1] = halves(&mut s.q_m);
    let [v0, v1] = halves(&mut s.q_v);
    let [g0, g1] = halves(grad_q);
    let [t0, t1] = halves(q_t);
    let critics = [
        RwLock::new(CriticStep {
            p: p0,
            m: m0,
            v: v0,
            g: g0,
            t: t0,
        }),
        RwLock::new(CriticStep {
            p: p1,
            m: m1,
            v: v1,
            g: g1,
            t: t1,
        }),
    ];
    let [a0, a1] = halves(&mut s.q_target);
    let [b0, b1] = halves(q_target_t);
    let targets = [RwLock::new((a0, b0)), RwLock::new((a1, b1))];
    let critic_out = Mutex::new((0f32, 0f32));
    let an = s.dims.actor();
    let actor = ActorStep {
        p: PhaseSlice::new(&mut s.actor),
        m: PhaseSlice::new(&mut s.actor_m),
        v: PhaseSlice::new(&mut s.actor_v),
        g: PhaseSlice::new(grad_actor),
        t: PhaseSlice::new(actor_t),
    };
    // Task numbers of the update's graph (see `Tasks`).
    let g = Tasks::new();
    team.run(|m| {
        m.graph(
            g.len,
            |i| g.deps(i),
            |i| match g.kind(i) {
                Task::Target(p) => {
                    // SAFETY: the actor is written only by the actor steps, which
                    // come after every task that reads it (their prerequisites).
                    let actor_t = unsafe { actor.t.get() };
                    let (ta, tb) = (targets[0].read().unwrap(), targets[1].read().unwrap());
                    let tt = [&ta.1[..], &tb.1[..]];
                    target_piece(&c, b, &inp, actor_t, tt, &pieces[p]);
                }
                Task::Critic(p, k) => {
                    let cr = critics[k].read().unwrap();
                    critic_piece(&c, cr.p, cr.t, &pieces[p], k);
                }
                Task::CriticStep(k) => {
                    let cr = &mut *critics[k].write().unwrap();
                    reduce_critic(pieces, k, cr.g);
                    adam_step(&adam, t, cr.p, cr.g, cr.m, cr.v);
                    net.transposed(cr.p, cr.t);
                }
                Task::CriticStats => {
                    *critic_out.lock().unwrap() = critic::critic_stats(pieces, b.n);
                }
                Task::ActorFront(p) => {
                    let (c0, c1) = (critics[0].read().unwrap(), critics[1].read().unwrap());
                    let (q, q_t) = ([&c0.p[..], &c1.p[..]], [&c0.t[..], &c1.t[..]]);
                    // SAFETY: as for `Task::Target`.
                    let at = unsafe { actor.t.get() };
                    let pc = &pieces[p];
                    let [q0, q1] = lock_q(pc);
                    let pm: &mut PieceMain = &mut pc.main.write().unwrap();
                    let pq = [&mut *{ q0 }, &mut *{ q1 }];
                    actor::actor_front(&c, b, inp.obs, at, q, q_t, pc.rows.clone(), pm, pq);
                }
                Task::ActorBack(p) => {
                    // SAFETY: as for `Task::Target`.
                    let ap = unsafe { actor.p.get() };
                    let pc = &pieces[p];
                    let pm: &mut PieceMain = &mut pc.main.write().unwrap();
                    actor::actor_back(&c, inp.obs, ap, pc.rows.clone(), pm);
                }
                Task::Polyak(k) => {
                    // Polyak is elementwise, so stepping the transposed copy gives
                    // exactly the transpose of the stepped target.
                    let cr = critics[k].read().unwrap();
                    let tg = &mut *targets[k].write().unwrap();
                    polyak(hy.tau, cr.p, tg.0);
                    polyak(hy.tau, cr.t, tg.1);
                }
                Task::Side => side(),
                Task::ActorStep(j) => {
                    // SAFETY: the actor-step tasks take disjoint layers and run
                    // after every task that reads the actor.
                    unsafe {
                        steps::actor_step(&adam, t, an, steps::ACTOR_STEP_TASKS[j], pieces, &actor)
                    };
                }
            },
        );
    });
    let (critic_loss, mean_q) = critic_out.into_inner().unwrap();
    let (actor_loss, alpha_loss, mean_lp) = alpha_grad(s, hy, ws);
    let (mut la, mut am, mut av) = ([s.log_alpha], [s.alpha_m], [s.alpha_v]);
    adam_step(&adam, t, &mut la, &[ws.grad_log_alpha], &mut am, &mut av);
    (s.log_alpha, s.alpha_m, s.alpha_v) = (la[0], am[0], av[0]);
    if s.batch_norm() {
        step_running_stats(s, ws, b.n);
    }
    Stats {
        critic_loss,
        actor_loss,
        alpha: c.alpha,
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
