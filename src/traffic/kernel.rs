//! The IDM pass over one lane (docs/MODEL.md §2 steps 1–3), portable and AVX2
//! (the AVX-512 follower pass is `kernel512`; the vector chunk both share is
//! `chunk`).
//!
//! All vehicles plan from the old state, then all move. [`step_lane`] does
//! both in a single pass from the back of the lane to the front in chunks of
//! [`W`] vehicles: a chunk reads its leaders' old state before the next chunk
//! (further front) overwrites it, so plan and move fuse without a scratch
//! column. The last chunk may run past the last vehicle into the columns'
//! padding; those lanes compute garbage that is never read. The AVX2 kernel
//! performs the same IEEE operations in the same order as the portable one
//! (Rust never contracts to FMA), so both give bit-identical results.
//!
//! The other leaders of docs/MODEL.md §2 (the last vehicles of the later
//! lane segments, the merging vehicle) come from a `junction::Plan` made
//! before the pass: the pass tests each slot behind the junction against
//! them all at once ([`Check`]) and evaluates them only where they may bind;
//! the slots near the junction are fixed up after it.

#[cfg(target_arch = "x86_64")]
use super::chunk::{chunk, gt_mask4, map_consts, mask_min4, Consts};
use super::idm::IdmConsts;
use super::junction::{
    apply_fixes, lower_chunk, may_bind, reference_step, FixStore, Fixes, Junction, Plan,
};
#[cfg(target_arch = "x86_64")]
use super::kernel512::followers_avx512;
use super::lane::ExtraLeader;

/// Vehicles per chunk of the lane step (one AVX2 vector of f64).
pub const W: usize = 4;

/// Which build of the follower pass runs (all give bit-identical results).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Isa {
    /// Portable Rust (any CPU).
    Portable,
    /// AVX2 vectors of four (`followers_avx2`).
    Avx2,
    /// AVX-512 vectors of eight, the last one or two chunks of four
    /// (`kernel512::followers_avx512`).
    Avx512,
}

/// One lane's columns, front first, each holding the lane's vehicles plus at
/// least `W − 1` padding slots: positions d \[m], speeds v [m/s] and
/// accelerations a [m/s²] (updated), desired speeds v0 [m/s] and their
/// reciprocals [s/m].
pub struct LaneCols<'a> {
    pub d: &'a mut [f64],
    pub v: &'a mut [f64],
    pub a: &'a mut [f64],
    pub v0: &'a [f64],
    pub inv_v0: &'a [f64],
}

/// One traffic step of one lane (docs/MODEL.md §2 steps 1–3): plan every vehicle
/// from the old state (vehicle 0 on a free road, vehicle i behind i − 1, and
/// every one behind the leaders the junction rules add, `junction`, for the
/// merging vehicles `ms`), finalise, move.
///
/// The columns hold the lane's `n` vehicles front first followed by at least
/// `W − 1` padding slots, which the last chunk may overwrite with garbage.
/// Several leaders combine by the smallest v_pos, and finalising is monotone
/// in v_pos: the passes lower a slot's v_pos where an extra leader may bind
/// ([`Check`]), and the plan's fixes lower (or, where a merging vehicle is
/// the nearest leader, replace) slots' speeds after the pass, which gives
/// exactly the rule's result. More than one merging vehicle (replays only)
/// goes through `junction::reference_step`, which gives the same bits.
///
/// With `accel` false the reported accelerations `a` are not written (they
/// keep stale values): traffic steps whose accelerations nobody reads (the
/// warm-up and the inter-episode buffer, followed by a step that writes
/// them all) skip a subtraction, a multiplication and a store per vehicle.
/// Positions and speeds are the same either way.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
pub fn step_lane(
    c: &IdmConsts,
    isa: Isa,
    length: f64,
    j: &Junction,
    cols: LaneCols<'_>,
    n: usize,
    ms: &[ExtraLeader],
    accel: bool,
) {
    match (c.delta == 4.0, accel) {
        (true, true) => step_lane_d::<true, true>(c, isa, length, j, cols, n, ms),
        (true, false) => step_lane_d::<true, false>(c, isa, length, j, cols, n, ms),
        (false, true) => step_lane_d::<false, true>(c, Isa::Portable, length, j, cols, n, ms),
        (false, false) => step_lane_d::<false, false>(c, Isa::Portable, length, j, cols, n, ms),
    }
}

/// What the follower passes need of a [`Plan`]: slots `from..` (of `n`)
/// are tested against all extras at once (`Plan::all`, with `dl` already
/// less the margin) and lowered by the flagged ones.
#[derive(Clone, Copy)]
pub(super) struct Check<'a> {
    pub from: usize,
    pub n: usize,
    pub dl: f64,
    pub v: f64,
    pub plan: &'a Plan,
}

impl Check<'_> {
    /// The lanes of the chunk of `w` ≤ 8 slots at `i` (< n) that are
    /// tested, as mask bits (shifts without branches).
    #[inline(always)]
    pub(super) fn lanes(&self, i: usize, w: usize) -> u32 {
        let lo = self.from.saturating_sub(i).min(w) as u32;
        let hi = (self.n - i).min(w) as u32;
        (0xffu32 << lo) & !(0xffu32 << hi)
    }
}

#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn step_lane_d<const D4: bool, const ACCEL: bool>(
    c: &IdmConsts,
    isa: Isa,
    length: f64,
    j: &Junction,
    cols: LaneCols<'_>,
    n: usize,
    ms: &[ExtraLeader],
) {
    if n == 0 {
        return;
    }
    let m = n + W - 1;
    let LaneCols {
        d,
        v,
        a,
        v0,
        inv_v0,
    } = cols;
    let (d, v, a, v0, inv_v0) = (
        &mut d[..m],
        &mut v[..m],
        &mut a[..m],
        &v0[..m],
        &inv_v0[..m],
    );
    if ms.len() > 1 {
        return reference_step(c, j, length, d, v, a, v0, n, ms, ACCEL);
    }
    let mut store = FixStore::uninit();
    let mut fixes = Fixes::new(&mut store);
    let mut plan = Plan::EMPTY;
    plan.make::<D4>(
        c,
        isa,
        j,
        length,
        d,
        v,
        inv_v0,
        n,
        ms.first().copied(),
        &mut fixes,
    );
    if fixes.overflow {
        return reference_step(c, j, length, d, v, a, v0, n, ms, ACCEL);
    }
    let chk = Check {
        from: plan.vec_from,
        n,
        dl: plan.all.dl - super::junction::MARGIN,
        v: plan.all.v,
        plan: &plan,
    };
    let inv_dt = c.inv_dt;
    // The front vehicle drives on a free road. Planned first, so that its
    // dependency chain (one division) runs while the followers' pass is
    // issued instead of after it; stored after the pass, which reads its old
    // state (slot 0 is only read there).
    let vn0 = c.finalize(v[0], v0[0], c.free_vpos_inv(v[0], v0[0], inv_v0[0]));
    // Followers 1..n, back to front in chunks [k, k + W): each chunk reads
    // its leaders at k − 1 .. k + W − 1 before the next chunk writes them.
    let lane = LaneCols {
        d: &mut *d,
        v: &mut *v,
        a: &mut *a,
        v0,
        inv_v0,
    };
    #[cfg(target_arch = "x86_64")]
    if D4 && isa == Isa::Avx512 {
        // SAFETY: `Isa::Avx512` is chosen only when the CPU has AVX-512 F
        // and VL (`Road::isa`); the slices hold n + W − 1 values.
        unsafe {
            if c.tau == 1.0 {
                followers_avx512::<ACCEL, true>(c, length, lane, n, chk)
            } else {
                followers_avx512::<ACCEL, false>(c, length, lane, n, chk)
            }
        };
    } else if D4 && isa == Isa::Avx2 {
        // SAFETY: `Isa::Avx2` is chosen only when the CPU has AVX2 and FMA
        // (`Road::isa`); the slices hold n + W − 1 values.
        unsafe {
            if c.tau == 1.0 {
                followers_avx2::<ACCEL, true>(c, length, lane, n, chk)
            } else {
                followers_avx2::<ACCEL, false>(c, length, lane, n, chk)
            }
        };
    } else {
        followers::<D4, ACCEL>(c, length, lane, n, chk);
    }
    #[cfg(not(target_arch = "x86_64"))]
    followers::<D4, ACCEL>(c, length, lane, n, chk);
    if ACCEL {
        a[0] = (vn0 - v[0]) * inv_dt;
    }
    v[0] = vn0;
    d[0] += vn0 * c.dt;
    apply_fixes::<ACCEL>(c, &fixes, d, v, a, v0);
}

/// The follower part of [`step_lane`], portable: vehicles 1..n, back to
/// front in chunks of `W` (n + W − 1 slots).
#[inline(always)]
fn followers<const D4: bool, const ACCEL: bool>(
    c: &IdmConsts,
    length: f64,
    cols: LaneCols<'_>,
    n: usize,
    chk: Check<'_>,
) {
    let LaneCols {
        d,
        v,
        a,
        v0,
        inv_v0,
    } = cols;
    let inv_dt = c.inv_dt;
    for j in (0..(n - 1).div_ceil(W)).rev() {
        let k = 1 + j * W;
        let lead = k - 1..k - 1 + W;
        let own = k..k + W;
        let dl: [f64; W] = d[lead.clone()].try_into().unwrap();
        let vl: [f64; W] = v[lead].try_into().unwrap();
        let dd: [f64; W] = d[own.clone()].try_into().unwrap();
        let vv: [f64; W] = v[own.clone()].try_into().unwrap();
        let vv0: [f64; W] = v0[own.clone()].try_into().unwrap();
        let iv: [f64; W] = inv_v0[own].try_into().unwrap();
        let mut vn = [0.0; W];
        let tested = if k + W > chk.from { chk.lanes(k, W) } else { 0 };
        for l in 0..W {
            let gap = dl[l] - length - dd[l];
            let mut vp = c.follow_vpos_inv::<D4>(vv[l], iv[l], vl[l], gap);
            if tested >> l & 1 == 1 && may_bind(c, vv[l], vl[l], gap, &chk.plan.all, dd[l]) {
                let mut low = [vp];
                lower_chunk::<D4>(
                    c,
                    chk.plan.extras(),
                    1,
                    &dd[l..],
                    &vv[l..],
                    &iv[l..],
                    &mut low,
                );
                vp = low[0];
            }
            vn[l] = c.finalize(vv[l], vv0[l], vp);
        }
        for l in 0..W {
            if ACCEL {
                a[k + l] = (vn[l] - vv[l]) * inv_dt;
            }
            v[k + l] = vn[l];
            d[k + l] = dd[l] + vn[l] * c.dt;
        }
    }
}

/// Raw pointers to one lane's columns, for the vector passes.
#[cfg(target_arch = "x86_64")]
pub(super) struct Ptrs {
    pub d: *mut f64,
    pub v: *mut f64,
    pub a: *mut f64,
    pub v0: *const f64,
    pub iv: *const f64,
}

#[cfg(target_arch = "x86_64")]
impl LaneCols<'_> {
    /// The columns' pointers, after checking that every column holds `m`
    /// slots (what the vector passes' loads and stores may touch).
    #[inline(always)]
    pub(super) fn ptrs(self, m: usize) -> Ptrs {
        let LaneCols {
            d,
            v,
            a,
            v0,
            inv_v0,
        } = self;
        assert!(d.len() >= m && v.len() >= m && a.len() >= m && v0.len() >= m && inv_v0.len() >= m);
        Ptrs {
            d: d.as_mut_ptr(),
            v: v.as_mut_ptr(),
            a: a.as_mut_ptr(),
            v0: v0.as_ptr(),
            iv: inv_v0.as_ptr(),
        }
    }
}

/// [`followers`] for δ = 4 with AVX2 vectors of four f64 ([`chunk`]).
///
/// Each column is loaded once per chunk, at the chunk's own slots, which are
/// exactly the slots the previous step stored as one vector: the leaders
/// (one slot further front) are assembled in registers from the chunk and
/// the one in front of it (loaded as that chunk's own vector and carried to
/// the next iteration), the front vehicle's old state for the first chunk.
/// A load across two earlier vector stores cannot take its data from the
/// store buffer and waits for both stores to reach the cache; these loads
/// never straddle one (the values are the same as unaligned loads).
///
/// # Safety
/// The CPU must have AVX2 and FMA; every slice must hold n + W − 1 values.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[inline]
unsafe fn followers_avx2<const ACCEL: bool, const TAU1: bool>(
    c: &IdmConsts,
    length: f64,
    cols: LaneCols<'_>,
    n: usize,
    chk: Check<'_>,
) {
    use std::arch::x86_64::*;
    let p = cols.ptrs(n + W - 1);
    let k = map_consts!(Consts::new(c, length), _mm256_set1_pd);
    let (x_dl, x_v) = (_mm256_set1_pd(chk.dl), _mm256_set1_pd(chk.v));
    let chunks = (n - 1).div_ceil(W);
    if chunks == 0 {
        return;
    }
    // SAFETY (all blocks below): the CPU has the features (the caller's
    // guarantee); each access covers W slots from i or i − W, where
    // i = 1 + j·W ≤ 1 + (chunks − 1)·W ≤ n − 1, so the last slot i + W − 1
    // lies below n + W − 1 (checked by `ptrs`), and i − W ≥ 1 when j > 0.
    // Old state of the front vehicle, the first chunk's first leader.
    let (d_front, v_front) = unsafe { (_mm256_set1_pd(*p.d), _mm256_set1_pd(*p.v)) };
    // Own old d and v of the chunk being planned (the back one first).
    let i_back = 1 + (chunks - 1) * W;
    let (mut dd, mut vv) = unsafe {
        (
            _mm256_loadu_pd(p.d.add(i_back)),
            _mm256_loadu_pd(p.v.add(i_back)),
        )
    };
    for j in (0..chunks).rev() {
        let i = 1 + j * W;
        unsafe {
            // Old d and v of the chunk in front (its own vectors next iteration).
            let (df, vf) = if j > 0 {
                (
                    _mm256_loadu_pd(p.d.add(i - W)),
                    _mm256_loadu_pd(p.v.add(i - W)),
                )
            } else {
                (d_front, v_front)
            };
            // Leaders [x(i−1), x(i), x(i+1), x(i+2)]: rotate own up one lane,
            // lane 0 from the last lane of the chunk in front.
            const ROT: i32 = 0b10_01_00_11;
            let dl = _mm256_blend_pd::<0b0001>(
                _mm256_permute4x64_pd::<ROT>(dd),
                _mm256_permute4x64_pd::<ROT>(df),
            );
            let vl = _mm256_blend_pd::<0b0001>(
                _mm256_permute4x64_pd::<ROT>(vv),
                _mm256_permute4x64_pd::<ROT>(vf),
            );
            chunk!(4, k, ACCEL, TAU1, p, i, dd, vv, dl, vl, c, chk, x_dl, x_v);
            (dd, vv) = (df, vf);
        }
    }
}
