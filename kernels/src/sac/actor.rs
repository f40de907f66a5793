//! The actor half of the fused SAC update (docs/MODEL.md §7; step 2 of the module
//! header in `sac/mod.rs`) as two tasks per piece: [`actor_front`], a ~ π(·|s)
//! by the reparameterisation trick, both (updated) critics on (s, a), the
//! loss `α log π(a|s) − min(Q1, Q2)(s, a)` and its gradient w.r.t. the
//! actor's head through the critics' input gradient and the squashed
//! Gaussian; then [`actor_back`], that gradient back through the actor to
//! its parameters. (Two tasks of about 2 : 1, so that the two team members
//! finish the actor phase closer together.)

use super::critic::actor_sample;
use super::workspace::{PieceMain, PieceQ};
use super::{concat, Batch, Ctx};
use crate::dense::{gemm, Init, Strided};
use crate::mlp::{mlp_backward, mlp_backward_rows, mlp_forward_live};
use crate::squashed_gaussian as sg;
use std::ops::Range;

/// The actor's partial gradient over the piece `rows` into `pm.ga` and its
/// `(loss, Σ log π)` into `pm.sums`: [`actor_front`] then [`actor_back`].
#[allow(clippy::too_many_arguments)]
pub(super) fn actor_task(
    c: &Ctx,
    b: &Batch,
    obs: &[f32],
    actor: &[f32],
    actor_t: &[f32],
    q: [&[f32]; 2],
    q_t: [&[f32]; 2],
    rows: Range<usize>,
    pm: &mut PieceMain,
    pq: [&mut PieceQ; 2],
) {
    actor_front(c, b, obs, actor_t, q, q_t, rows.clone(), pm, pq);
    actor_back(c, obs, actor, rows, pm);
}

/// The piece's `(loss, Σ log π)` into `pm.sums` and the loss gradient
/// w.r.t. the actor's head outputs into `pm.dhead` (the actor's forward
/// activations stay in `pm` for [`actor_back`]). `obs` are the (normalised)
/// observations of the whole batch; `q`, `q_t` the critics and their
/// transposed copies.
#[allow(clippy::too_many_arguments)]
pub(super) fn actor_front(
    c: &Ctx,
    b: &Batch,
    obs: &[f32],
    actor_t: &[f32],
    q: [&[f32]; 2],
    q_t: [&[f32]; 2],
    rows: Range<usize>,
    pm: &mut PieceMain,
    mut pq: [&mut PieceQ; 2],
) {
    let d = c.dims;
    let (od, ad, h) = (d.obs, d.act, d.hidden);
    let (r0, n) = (rows.start, rows.len());
    let net = d.critic();
    let obs = &obs[r0 * od..];
    actor_sample(c, actor_t, obs, &b.eps[r0 * ad..], n, pm, true);
    concat(obs, &pm.a, od, ad, n, &mut pm.x);
    for (k, pq) in pq.iter_mut().enumerate() {
        let p = &mut **pq;
        mlp_forward_live(
            net,
            q_t[k],
            &pm.x,
            n,
            &mut p.h0,
            &mut p.h1,
            &mut p.qo,
            &mut p.live,
        );
    }
    let (mut loss, mut sum_lp) = (0f64, 0f64);
    for r in 0..n {
        let (q1, q2) = (pq[0].qo[r], pq[1].qo[r]);
        loss += (c.alpha * pm.logp[r] - q1.min(q2)) as f64;
        sum_lp += pm.logp[r] as f64;
    }
    // min(Q1, Q2) passes its gradient to one critic per row: list each
    // critic's rows (in order) and back-propagate only those, reading the
    // forward pass's activations of those rows in place.
    pm.da[..n * ad].fill(0.0);
    let qin = od + ad;
    for k in 0..2 {
        let mut m = 0;
        for r in 0..n {
            let first = pq[0].qo[r] <= pq[1].qo[r];
            if first == (k == 0) {
                pm.sel[m] = r;
                pq[k].dq[m] = -c.inv_n;
                m += 1;
            }
        }
        if m == 0 {
            continue;
        }
        let p = &mut *pq[k];
        // The live units of all n rows, also those of the m selected ones.
        mlp_backward_rows(
            net,
            q[k],
            &pm.sel[..m],
            &p.h0,
            &p.h1,
            &p.dq,
            &mut p.dh0,
            &mut p.dh1,
            Some(&p.live),
        );
        // Only the action columns of the critic's input gradient are used:
        // dx[:, od..] = dh0 · W0[:, od..] (the same sums as those columns of
        // the full product, a narrow product instead of a 14-column one).
        let w0 = &q[k][net.w(0)];
        let dh0 = Strided {
            data: &p.dh0,
            rs: h,
            cs: 1,
        };
        gemm(
            m,
            ad,
            h,
            dh0,
            &w0[od..],
            qin,
            &mut pm.dx[od..],
            qin,
            Init::Zero,
            false,
        );
        for t in 0..m {
            let r = pm.sel[t];
            for j in 0..ad {
                pm.da[r * ad + j] += pm.dx[t * qin + od + j];
            }
        }
    }
    sg::backward(
        Some(&pm.da),
        c.alpha * c.inv_n,
        &b.eps[r0 * ad..],
        &pm.a,
        &pm.std,
        &pm.pass,
        ad,
        n,
        &mut pm.dhead,
    );
    pm.sums = [loss, sum_lp];
}

/// The actor's partial gradient over the piece `rows` into `pm.ga`, from
/// [`actor_front`]'s head gradient and activations.
pub(super) fn actor_back(
    c: &Ctx,
    obs: &[f32],
    actor: &[f32],
    rows: Range<usize>,
    pm: &mut PieceMain,
) {
    let d = c.dims;
    let (r0, n) = (rows.start, rows.len());
    let obs = &obs[r0 * d.obs..];
    mlp_backward(
        d.actor(),
        actor,
        obs,
        n,
        &pm.ah0,
        &pm.ah1,
        &pm.dhead,
        &mut pm.dh0,
        &mut pm.dh1,
        Some(&mut pm.ga),
        None,
        Some(&pm.alive),
    );
}
