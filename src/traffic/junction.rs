//! Whom a main-road vehicle follows around the junction and the merging
//! vehicle (docs/MODEL.md §1–2, step 1), as SUMO 1.28's planMove does on this
//! network.
//!
//! The main road is three lane segments in a row: `main_in` (d < start), the
//! junction's internal lane `:J_1_0` ([start, end)) and `main_out` (d ≥ end);
//! the ramp joins through the junction's `:J_0_0` over the same span. A
//! merging vehicle at d_m is a *route vehicle* once its front is on `main_out`
//! (d_m ≥ end), and *on the junction* while its front is at d_m ≥ start and
//! its back short of the end (d_m − L < end). Every leader is evaluated on the
//! old state; the smallest planned speed v_pos wins:
//!
//! 1. the nearest route vehicle ahead: the vehicle in front in the lane, or a
//!    merging vehicle on `main_out` between the two (a vehicle with none
//!    plans on a free road);
//! 2. the most upstream route vehicle of every later segment ("lasts"): for a
//!    vehicle on `main_in`, the last one on `:J_1_0` and the last one on
//!    `main_out` (which may be the merging vehicle), however far;
//! 3. for a vehicle upstream of the end (d < end), a merging vehicle on the
//!    junction whose back is at or ahead of its front (d_m − L − d ≥ 0), at
//!    the gap (d_m − L − gap_offset) − d (SUMO measures it through the
//!    lanes' conflict point).
//!
//! The lane pass (`kernel`) applies rule 1 with the vehicle in front in the
//! lane. [`Plan::make`] lists the other leaders of one step as [`Extra`]s,
//! each for all lane slots from one on. A slot's extra leader can lower its
//! speed only if its IDM interaction term exceeds the one of the vehicle in
//! front, and [`may_bind`] rules that out without a division for almost
//! every slot (a conservative test: the result is the full rule's, bit for
//! bit); the rest are evaluated exactly, near the junction here and behind
//! it inside the vector pass (`kernel::Check`). A slot that has a merging
//! vehicle as its nearest leader is replanned whole. [`reference_step`]
//! is the rule as written, slot by slot, for any number of merging vehicles.

use super::idm::{fmax, fmin, inv_speed, IdmConsts, GAP_EPS};
use super::kernel::Isa;
use super::lane::ExtraLeader;
use super::scan::{count_ahead, first_behind, segments};

/// The junction's span and gap geometry (`geometry.junction_*`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Junction {
    /// Where `:J_0_0` and `:J_1_0` begin \[m].
    pub start: f64,
    /// Where they end and `main_out` begins \[m].
    pub end: f64,
    /// How much shorter the gap to a merging vehicle on the junction is \[m].
    pub gap_offset: f64,
}

/// Margin \[m] by which [`may_bind`] moves an extra leader closer: far more
/// than the rounding of the gaps, so the test stays conservative.
pub(super) const MARGIN: f64 = 1e-6;

/// One extra leader of lane slots `from..`: its front minus the vehicle
/// length (minus the junction's gap offset) `dl` \[m] and speed `v` [m/s]; a
/// slot at d plans behind it at the gap `dl − d`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Extra {
    pub dl: f64,
    pub v: f64,
    pub from: usize,
}

/// A slot whose speed the lane pass does not give alone: its old position
/// \[m] and speed [m/s] and the smallest v_pos of its other leaders. With
/// `whole`, that is its whole plan (a merging vehicle is its nearest leader);
/// else it is combined with the pass's own.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Fix {
    pub i: usize,
    pub d: f64,
    pub v: f64,
    pub vpos: f64,
    pub whole: bool,
}

/// Most extras of a step with at most one merging vehicle (last on
/// `:J_1_0`, last on `main_out`, the merging vehicle on the junction).
const MAX_EXTRAS: usize = 3;
/// Most fixes planned before the pass; more (vehicles crowded at the
/// junction) fall back to [`reference_step`].
const MAX_FIXES: usize = 8;

/// No extra leader.
const NONE: Extra = Extra {
    dl: f64::INFINITY,
    v: f64::INFINITY,
    from: usize::MAX,
};

/// The extra leaders of one lane step (at most one merging vehicle): the
/// last main-road vehicle on `:J_1_0`, the last route vehicle on `main_out`
/// and the merging vehicle on the junction, each [`NONE`] when absent.
pub(super) struct Plan {
    pub xs: [Extra; MAX_EXTRAS],
    /// The passes test slots `vec_from..` against every extra (all apply
    /// there; `usize::MAX` when there is none).
    pub vec_from: usize,
    /// All extras at once for [`may_bind`]: the closest one's `dl` and the
    /// slowest one's speed.
    pub all: Extra,
}

/// The fixes of one lane step, filled by [`Plan::make`] (left uninitialised
/// beyond `n`: most steps have none, and the list is built every step).
pub(super) struct Fixes<'a> {
    items: &'a mut FixStore,
    n: usize,
    /// More than fit: step the lane with [`reference_step`] instead.
    pub overflow: bool,
}

/// Room for the fixes of one step (`Fixes`), left uninitialised: a list
/// built whole by value would be zeroed every step (LLVM fills its unset
/// part with the zeros of the counters).
pub(super) type FixStore = std::mem::MaybeUninit<[Fix; MAX_FIXES]>;

impl<'a> Fixes<'a> {
    #[inline(always)]
    pub fn new(items: &'a mut FixStore) -> Self {
        Self {
            items,
            n: 0,
            overflow: false,
        }
    }

    #[inline(always)]
    fn push_whole(&mut self, i: usize, d: f64, v: f64, vpos: f64) {
        self.push(Fix {
            i,
            d,
            v,
            vpos,
            whole: true,
        });
    }

    #[inline(always)]
    fn push(&mut self, f: Fix) {
        if self.n == MAX_FIXES {
            self.overflow = true;
        } else {
            // SAFETY: n < MAX_FIXES; the write initialises slot n.
            unsafe { (self.items.as_mut_ptr() as *mut Fix).add(self.n).write(f) };
            self.n += 1;
        }
    }

    /// The fixes pushed.
    #[inline(always)]
    pub fn as_slice(&self) -> &[Fix] {
        // SAFETY: items[..n] were written by `push`; MaybeUninit<Fix> has
        // Fix's layout.
        unsafe { std::slice::from_raw_parts(self.items.as_ptr() as *const Fix, self.n) }
    }
}

impl Plan {
    /// A plan without extras, to [`make`](Self::make).
    pub const EMPTY: Plan = Plan {
        xs: [NONE; MAX_EXTRAS],
        vec_from: usize::MAX,
        all: NONE,
    };

    /// Plan one lane step from the old state: `d`, `v` and `inv_v0` hold the
    /// lane's `n` vehicles front first plus the vector padding (`kernel::W`
    /// − 1 slots); `m` is the merging vehicle, if it takes part. The slots
    /// near the junction that only some extras apply to, and the one behind
    /// a merging vehicle on main_out, are planned here, into `fixes`.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    pub fn make<const D4: bool>(
        &mut self,
        c: &IdmConsts,
        isa: Isa,
        j: &Junction,
        length: f64,
        d: &[f64],
        v: &[f64],
        inv_v0: &[f64],
        n: usize,
        m: Option<ExtraLeader>,
        fixes: &mut Fixes<'_>,
    ) {
        // Slots [0, n_out) are on main_out, [n_out, n_in) on :J_1_0.
        let (n_out, n_in) = segments(isa, d, n, j.end, j.start);
        // The last main-road vehicles on :J_1_0 and on main_out (their
        // followers plan behind them anyway: their extras start one slot
        // further back). Written as selects, since which of them exist
        // varies from environment to environment; LLVM still compiles them
        // as branches, and a branch-free plan measured no faster
        // (docs/DESIGN.md, "Tried and rejected").
        let lane = |k: usize, here: bool| {
            let k = k.saturating_sub(1);
            Extra {
                dl: if here { d[k] - length } else { f64::INFINITY },
                v: if here { v[k] } else { f64::INFINITY },
                from: if here { k + 2 } else { usize::MAX },
            }
        };
        let on_j = n_in > n_out;
        let last_in = lane(n_in, on_j);
        let last_out = lane(n_out, n_out > 0);
        let Some(m) = m else {
            // Main-road vehicles only. Behind the last one on :J_1_0 both
            // apply; between the two (on :J_1_0, and that last one's
            // follower) only the last one on main_out.
            let both = Extra {
                dl: fmin(last_in.dl, last_out.dl),
                v: fmin(last_in.v, last_out.v),
                from: if on_j { last_in.from } else { last_out.from },
            };
            // Field by field into the plan's own place: an array built
            // apart and moved in would be copied by wide loads of narrow
            // stores, which wait for the stores to reach the cache.
            self.xs[0] = last_in;
            self.xs[1] = last_out;
            self.xs[2] = NONE;
            self.vec_from = both.from;
            self.all = both;
            if on_j && n_out > 0 && n_out + 1 < n {
                let hi = (n_in + 1).min(n);
                near_junction::<D4>(c, &self.xs, length, d, v, inv_v0, n_out + 1, hi, fixes);
            }
            return;
        };
        let mut xs = [last_in, last_out, NONE];
        let mut replace = None;
        if m.d >= j.end {
            // A route vehicle on main_out: the nearest leader of the first
            // main-road vehicle behind it, and the last on main_out when no
            // main-road vehicle is between it and the junction.
            let r = first_behind(isa, d, n, m.d).unwrap_or(n);
            if r == n_out {
                xs[1] = Extra {
                    dl: m.d - length,
                    v: m.v,
                    from: r + 1,
                };
            }
            replace = (r < n).then_some(r);
        }
        let back = m.d - length;
        if m.d >= j.start && back < j.end {
            // On the junction: a leader of every vehicle upstream of its end
            // and behind its back.
            xs[2] = Extra {
                dl: back - j.gap_offset,
                v: m.v,
                from: n_out.max(count_ahead(isa, d, n, back)),
            };
        }
        for x in &mut xs {
            if x.from >= n {
                *x = NONE;
            }
        }
        let present = |x: &&Extra| x.from < n;
        let lo = xs.iter().filter(present).map(|x| x.from).min().unwrap_or(n);
        let hi = xs.iter().filter(present).map(|x| x.from).max().unwrap_or(0);
        let any = xs.iter().any(|x| x.from < n);
        near_junction::<D4>(c, &xs, length, d, v, inv_v0, lo, hi.max(1).min(n), fixes);
        if let Some(r) = replace {
            // Its whole plan: the merging vehicle and the extras that apply.
            let mut vp = c.follow_vpos_inv::<D4>(v[r], inv_v0[r], m.v, m.d - length - d[r]);
            for x in xs.iter().filter(|x| x.from <= r) {
                vp = fmin(
                    vp,
                    c.follow_vpos_inv::<D4>(v[r], inv_v0[r], x.v, x.dl - d[r]),
                );
            }
            fixes.push_whole(r, d[r], v[r], vp);
        }
        self.xs = xs;
        self.vec_from = if any { hi.max(1) } else { usize::MAX };
        self.all = Extra {
            dl: xs.iter().map(|x| x.dl).fold(f64::INFINITY, fmin),
            v: xs.iter().map(|x| x.v).fold(f64::INFINITY, fmin),
            from: hi,
        };
    }

    /// The extras (absent ones have `from` = `usize::MAX`; every present
    /// one applies from `vec_from` on).
    #[inline(always)]
    pub fn extras(&self) -> &[Extra] {
        &self.xs
    }
}

/// Slots `lo..hi` (before `vec_from`, where only some extras apply):
/// each applicable extra that may bind is evaluated, into `fixes`.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn near_junction<const D4: bool>(
    c: &IdmConsts,
    xs: &[Extra; MAX_EXTRAS],
    length: f64,
    d: &[f64],
    v: &[f64],
    inv_v0: &[f64],
    lo: usize,
    hi: usize,
    fixes: &mut Fixes<'_>,
) {
    for i in lo..hi {
        let mut vp = f64::INFINITY;
        for x in xs.iter().filter(|x| x.from <= i) {
            if i == 0 || may_bind(c, v[i], v[i - 1], d[i - 1] - length - d[i], x, d[i]) {
                vp = fmin(
                    vp,
                    c.follow_vpos_inv::<D4>(v[i], inv_v0[i], x.v, x.dl - d[i]),
                );
            }
        }
        if vp < f64::INFINITY {
            fixes.push(Fix {
                i,
                d: d[i],
                v: v[i],
                vpos: vp,
                whole: false,
            });
        }
    }
}

/// Whether extra leader `x` can lower the planned speed of a vehicle at
/// (`d`, `v`) whose vehicle in front moves at `v_l` at the gap `gap`: false
/// only when its IDM interaction term is surely below the front one's.
///
/// With s* and s the desired and actual gaps to the vehicle in front and
/// s*_x, s_x to `x` (computed as `IdmConsts::follow_vpos_inv` does, s*_x
/// ≥ s0 > 0), the term (s*_x/s_x)² is below (s*/s)² when s*_x·s ≤ s*·(s_x −
/// MARGIN); the margin covers every rounding (the gaps lie within 1e9 m), and
/// each step of the IDM after the term is monotone, so then v_pos_x ≥ v_pos.
/// The lane passes evaluate the same test for all extras at once with the
/// closest `dl` and the slowest speed (`Plan::all`), which only makes it
/// flag more.
#[inline(always)]
pub(super) fn may_bind(c: &IdmConsts, v: f64, v_l: f64, gap: f64, x: &Extra, d: f64) -> bool {
    let vt = v * c.tau;
    let s_star = c.min_gap + fmax(vt + v * (v - v_l) * c.inv_two_sqrt_ab, 0.0);
    let s = fmax(gap, GAP_EPS);
    let s_star_x = c.min_gap + fmax(vt + v * (v - x.v) * c.inv_two_sqrt_ab, 0.0);
    s_star_x * s > s_star * ((x.dl - MARGIN) - d)
}

/// Apply a plan's fixes after the lane pass: each fixed slot gets the
/// smallest of its planned speeds, finalised, and moves from its old
/// position.
#[inline(always)]
pub(super) fn apply_fixes<const ACCEL: bool>(
    c: &IdmConsts,
    fixes: &Fixes<'_>,
    d: &mut [f64],
    v: &mut [f64],
    a: &mut [f64],
    v0: &[f64],
) {
    for f in fixes.as_slice() {
        let mut vx = c.finalize(f.v, v0[f.i], f.vpos);
        if !f.whole {
            vx = fmin(vx, v[f.i]);
        }
        if ACCEL {
            a[f.i] = (vx - f.v) * c.inv_dt;
        }
        v[f.i] = vx;
        d[f.i] = f.d + vx * c.dt;
    }
}

/// The smallest v_pos of the extras for the flagged lanes (`mask` bits) of
/// a pass's chunk, whose old positions and speeds are `dd`, `vv`: each
/// `vpos[l]` is lowered to it (the rare part of `kernel::Check`; every extra
/// applies to these slots). Inlined: a call inside the vector passes would
/// make them keep their constants on the stack.
#[inline(always)]
pub(super) fn lower_chunk<const D4: bool>(
    c: &IdmConsts,
    xs: &[Extra],
    mask: u32,
    dd: &[f64],
    vv: &[f64],
    inv_v0: &[f64],
    vpos: &mut [f64],
) {
    for l in 0..vpos.len() {
        if mask >> l & 1 == 1 {
            for x in xs.iter().filter(|x| x.from != usize::MAX) {
                let vp = c.follow_vpos_inv::<D4>(vv[l], inv_v0[l], x.v, x.dl - dd[l]);
                vpos[l] = fmin(vpos[l], vp);
            }
        }
    }
}

/// One traffic step of one lane by the rules as written (module header),
/// slot by slot: every vehicle planned from the old state with every leader
/// evaluated, then finalised and moved. `d`, `v`, `a` (written when
/// `accel`) and `v0` hold the lane's `n` vehicles front first; `ms` are the
/// merging vehicles (old state; any number, in any order). The lane pass
/// with its plan gives the same bits for at most one merging vehicle.
#[allow(clippy::too_many_arguments)]
pub fn reference_step(
    c: &IdmConsts,
    j: &Junction,
    length: f64,
    d: &mut [f64],
    v: &mut [f64],
    a: &mut [f64],
    v0: &[f64],
    n: usize,
    ms: &[ExtraLeader],
    accel: bool,
) {
    let route = |x: f64| x >= j.end;
    let last_in = (0..n).rev().find(|&k| d[k] >= j.start && !route(d[k]));
    // The last route vehicle on main_out: a lane slot or a merging vehicle
    // (a main-road vehicle at the same position counts as ahead of it).
    let lane_out = (0..n).rev().find(|&k| route(d[k]));
    let mut last_out = lane_out.map(|k| (d[k], v[k]));
    for m in ms.iter().filter(|m| route(m.d)) {
        if last_out.is_none_or(|(dl, _)| m.d <= dl) {
            last_out = Some((m.d, m.v));
        }
    }
    let vnew: Vec<f64> = (0..n)
        .map(|i| {
            let iv = inv_speed(v0[i]);
            let follow = |dl: f64, vx: f64| {
                if c.delta == 4.0 {
                    c.follow_vpos_inv::<true>(v[i], iv, vx, dl - d[i])
                } else {
                    c.follow_vpos_inv::<false>(v[i], iv, vx, dl - d[i])
                }
            };
            // Rule 1: the nearest route vehicle ahead.
            let mut near = (i > 0).then(|| (d[i - 1], v[i - 1]));
            for m in ms.iter().filter(|m| route(m.d) && m.d > d[i]) {
                if near.is_none_or(|(dn, _)| m.d <= dn) {
                    near = Some((m.d, m.v));
                }
            }
            let mut vp = match near {
                Some((dn, vn)) => follow(dn - length, vn),
                None => c.free_vpos_inv(v[i], v0[i], iv),
            };
            // Rule 2: the lasts ahead.
            if let Some(k) = last_in.filter(|&k| k < i) {
                vp = fmin(vp, follow(d[k] - length, v[k]));
            }
            if let Some((dl, vl)) = last_out.filter(|&(dl, _)| dl > d[i]) {
                vp = fmin(vp, follow(dl - length, vl));
            }
            // Rule 3: merging vehicles on the junction.
            for m in ms {
                let back = m.d - length;
                if m.d >= j.start && back < j.end && d[i] < j.end && d[i] <= back {
                    vp = fmin(vp, follow(back - j.gap_offset, m.v));
                }
            }
            c.finalize(v[i], v0[i], vp)
        })
        .collect();
    for (i, &vn) in vnew.iter().enumerate() {
        if accel {
            a[i] = (vn - v[i]) * c.inv_dt;
        }
        v[i] = vn;
        d[i] += vn * c.dt;
    }
}
