//! The IDM pass over one lane (SPEC.md §2 steps 1–3), portable and AVX2
//! (the AVX-512 follower pass is `kernel512`).
//!
//! All vehicles plan from the old state, then all move. [`step_lane`] does
//! both in a single pass from the back of the lane to the front in chunks of
//! [`W`] vehicles: a chunk reads its leaders' old state before the next chunk
//! (further front) overwrites it, so plan and move fuse without a scratch
//! column. The last chunk may run past the last vehicle into the columns'
//! padding; those lanes compute garbage that is never read. The AVX2 kernel
//! performs the same IEEE operations in the same order as the portable one
//! (Rust never contracts to FMA), so both give bit-identical results.

use super::idm::{fmin, IdmConsts};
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
/// least `W − 1` padding slots: positions d [m], speeds v [m/s] and
/// accelerations a [m/s²] (updated), desired speeds v0 [m/s] and their
/// reciprocals [s/m].
pub struct LaneCols<'a> {
    pub d: &'a mut [f64],
    pub v: &'a mut [f64],
    pub a: &'a mut [f64],
    pub v0: &'a [f64],
    pub inv_v0: &'a [f64],
}

/// One traffic step of one lane (SPEC.md §2 steps 1–3): plan every vehicle
/// from the old state (vehicle 0 on a free road, vehicle i behind i − 1, and
/// the vehicle directly behind `extra` also behind it when `extra` is nearer
/// than its own leader), finalise, move.
///
/// The columns hold the lane's `n` vehicles front first followed by at least
/// `W − 1` padding slots, which the last chunk may overwrite with garbage.
/// Several leaders combine by the smallest v_pos; since finalising is
/// monotone in v_pos, the extra leader is applied as a smallest-speed fix-up
/// after the pass, which gives exactly the same result.
///
/// With `accel` false the reported accelerations `a` are not written (they
/// keep stale values): traffic steps whose accelerations nobody reads (the
/// warm-up and the inter-episode buffer, followed by a step that writes
/// them all) skip a subtraction, a multiplication and a store per vehicle.
/// Positions and speeds are the same either way.
#[inline(always)]
pub fn step_lane(
    c: &IdmConsts,
    isa: Isa,
    length: f64,
    cols: LaneCols<'_>,
    n: usize,
    extra: Option<ExtraLeader>,
    accel: bool,
) {
    match (c.delta == 4.0, accel) {
        (true, true) => step_lane_d::<true, true>(c, isa, length, cols, n, extra),
        (true, false) => step_lane_d::<true, false>(c, isa, length, cols, n, extra),
        (false, true) => step_lane_d::<false, true>(c, Isa::Portable, length, cols, n, extra),
        (false, false) => step_lane_d::<false, false>(c, Isa::Portable, length, cols, n, extra),
    }
}

#[inline(always)]
fn step_lane_d<const D4: bool, const ACCEL: bool>(
    c: &IdmConsts,
    isa: Isa,
    length: f64,
    cols: LaneCols<'_>,
    n: usize,
    extra: Option<ExtraLeader>,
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
    let inv_dt = c.inv_dt;
    // The extra leader's plan, from the old state of its follower.
    // (Plain control flow, not closures: a closure here was compiled out
    // of line, without the caller's AVX2 target features.)
    let mut fix = None;
    if let Some(x) = extra {
        if let Some(i) = d[..n].iter().position(|&di| di < x.d) {
            if i == 0 || d[i - 1] > x.d {
                let vp = c.follow_vpos_inv::<D4>(v[i], inv_v0[i], x.v, x.d - length - d[i]);
                fix = Some((i, v[i], d[i], vp));
            }
        }
    }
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
                followers_avx512::<ACCEL, true>(c, length, lane, n)
            } else {
                followers_avx512::<ACCEL, false>(c, length, lane, n)
            }
        };
    } else if D4 && isa == Isa::Avx2 {
        // SAFETY: `Isa::Avx2` is chosen only when the CPU has AVX2 and FMA
        // (`Road::isa`); the slices hold n + W − 1 values.
        unsafe {
            if c.tau == 1.0 {
                followers_avx2::<ACCEL, true>(c, length, lane, n)
            } else {
                followers_avx2::<ACCEL, false>(c, length, lane, n)
            }
        };
    } else {
        followers::<D4, ACCEL>(c, length, lane, n);
    }
    #[cfg(not(target_arch = "x86_64"))]
    followers::<D4, ACCEL>(c, length, lane, n);
    if ACCEL {
        a[0] = (vn0 - v[0]) * inv_dt;
    }
    v[0] = vn0;
    d[0] += vn0 * c.dt;
    if let Some((i, v_old, d_old, vp)) = fix {
        let vx = fmin(c.finalize(v_old, v0[i], vp), v[i]);
        if ACCEL {
            a[i] = (vx - v_old) * inv_dt;
        }
        v[i] = vx;
        d[i] = d_old + vx * c.dt;
    }
}

/// The follower part of [`step_lane`], portable: vehicles 1..n, back to
/// front in chunks of `W` (n + W − 1 slots).
#[inline(always)]
fn followers<const D4: bool, const ACCEL: bool>(
    c: &IdmConsts,
    length: f64,
    cols: LaneCols<'_>,
    n: usize,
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
        for l in 0..W {
            let vp = c.follow_vpos_inv::<D4>(vv[l], iv[l], vl[l], dl[l] - length - dd[l]);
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

/// [`followers`] for δ = 4 with AVX2 vectors of four f64: the same
/// operations in the same order (no FMA contraction), hence bit-identical
/// results, but for two that cannot change a result and that the two
/// multiply/min/max pipes of some CPUs pay for: the product v·T when T = 1
/// (`TAU1`), and the clamp of v_pos at 0, which finalising makes redundant
/// (the bit-identity test against the portable pass covers both).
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
unsafe fn followers_avx2<const ACCEL: bool, const TAU1: bool>(
    c: &IdmConsts,
    length: f64,
    cols: LaneCols<'_>,
    n: usize,
) {
    let LaneCols {
        d,
        v,
        a,
        v0,
        inv_v0,
    } = cols;
    use std::arch::x86_64::*;
    let m = n + W - 1;
    assert!(d.len() >= m && v.len() >= m && a.len() >= m && v0.len() >= m && inv_v0.len() >= m);
    let (pd, pv, pa, pv0, piv) = (
        d.as_mut_ptr(),
        v.as_mut_ptr(),
        a.as_mut_ptr(),
        v0.as_ptr(),
        inv_v0.as_ptr(),
    );
    let k = _mm256_set1_pd;
    let (len, tau, min_gap, inv2, eps) = (
        k(length),
        k(c.tau),
        k(c.min_gap),
        k(c.inv_two_sqrt_ab),
        k(super::idm::GAP_EPS),
    );
    let (accel, dt, inv_dt, edv) = (k(c.accel), k(c.dt), k(c.inv_dt), k(c.emergency_dv));
    let (zero, one) = (_mm256_setzero_pd(), k(1.0));
    let chunks = (n - 1).div_ceil(W);
    if chunks == 0 {
        return;
    }
    // SAFETY (all blocks below): the CPU has the features (the caller's
    // guarantee); each access covers W slots from i or i − W, where
    // i = 1 + j·W ≤ 1 + (chunks − 1)·W ≤ n − 1, so the last slot i + W − 1
    // lies below m (asserted above), and i − W ≥ 1 when j > 0.
    // Old state of the front vehicle, the first chunk's first leader.
    let (d_front, v_front) = unsafe { (_mm256_set1_pd(*pd), _mm256_set1_pd(*pv)) };
    // Own old d and v of the chunk being planned (the back one first).
    let i_back = 1 + (chunks - 1) * W;
    let (mut dd, mut vv) = unsafe {
        (
            _mm256_loadu_pd(pd.add(i_back)),
            _mm256_loadu_pd(pv.add(i_back)),
        )
    };
    for j in (0..chunks).rev() {
        let i = 1 + j * W;
        unsafe {
            // Old d and v of the chunk in front (its own vectors next iteration).
            let (df, vf) = if j > 0 {
                (
                    _mm256_loadu_pd(pd.add(i - W)),
                    _mm256_loadu_pd(pv.add(i - W)),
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
            let vv0 = _mm256_loadu_pd(pv0.add(i));
            let iv = _mm256_loadu_pd(piv.add(i));
            // IdmConsts::follow_vpos_inv::<true>, operation by operation.
            let gap = _mm256_sub_pd(_mm256_sub_pd(dl, len), dd);
            // v·T is v itself when T = 1 (a product with 1 is exact).
            let vt = if TAU1 { vv } else { _mm256_mul_pd(vv, tau) };
            let dyn_gap = _mm256_add_pd(
                vt,
                _mm256_mul_pd(_mm256_mul_pd(vv, _mm256_sub_pd(vv, vl)), inv2),
            );
            let s_star = _mm256_add_pd(min_gap, _mm256_max_pd(dyn_gap, zero));
            let s = _mm256_max_pd(gap, eps);
            let r = _mm256_mul_pd(vv, iv);
            let r2 = _mm256_mul_pd(r, r);
            let r4 = _mm256_mul_pd(r2, r2);
            let q = _mm256_div_pd(_mm256_mul_pd(s_star, s_star), _mm256_mul_pd(s, s));
            let acc = _mm256_mul_pd(accel, _mm256_sub_pd(_mm256_sub_pd(one, r4), q));
            // v_pos without its clamp at 0: finalising gives the same speed
            // (below 0 the result is v_lo ≥ +0 either way, and v + acc·Δt is
            // never −0 because v never is), so the clamp is left out here.
            let vpos = _mm256_add_pd(vv, _mm256_mul_pd(acc, dt));
            // IdmConsts::finalize.
            let v_hi = _mm256_min_pd(vpos, vv0);
            let v_lo = _mm256_max_pd(_mm256_sub_pd(vv, edv), zero);
            let vn = _mm256_max_pd(v_lo, v_hi);
            if ACCEL {
                _mm256_storeu_pd(pa.add(i), _mm256_mul_pd(_mm256_sub_pd(vn, vv), inv_dt));
            }
            _mm256_storeu_pd(pv.add(i), vn);
            _mm256_storeu_pd(pd.add(i), _mm256_add_pd(dd, _mm256_mul_pd(vn, dt)));
            (dd, vv) = (df, vf);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::{SeedableRng, Xoshiro256PlusPlus};
    use crate::traffic::idm::inv_speed;
    use crate::traffic::{cpu_has_avx2_fma, cpu_has_avx512};

    /// The builds of the pass this CPU can run.
    fn isas() -> Vec<Isa> {
        let mut v = vec![Isa::Portable];
        if cpu_has_avx2_fma() {
            v.push(Isa::Avx2);
        }
        if cpu_has_avx512() {
            v.push(Isa::Avx512);
        }
        v
    }

    /// A bare lane of `n` vehicles plus padding, stepped `steps` times.
    struct Lane {
        d: Vec<f64>,
        v: Vec<f64>,
        a: Vec<f64>,
        v0: Vec<f64>,
        iv: Vec<f64>,
    }

    impl Lane {
        fn new(d: &[f64], v: &[f64], v0: &[f64]) -> Self {
            let pad = |x: &[f64]| [x, &[0.0; W][..]].concat();
            Self {
                d: pad(d),
                v: pad(v),
                a: vec![0.0; d.len() + W],
                v0: pad(v0),
                iv: pad(&v0.iter().map(|&x| inv_speed(x)).collect::<Vec<_>>()),
            }
        }
        fn cols(&mut self) -> LaneCols<'_> {
            LaneCols {
                d: &mut self.d,
                v: &mut self.v,
                a: &mut self.a,
                v0: &self.v0,
                inv_v0: &self.iv,
            }
        }
        fn step(&mut self, c: &IdmConsts, n: usize) {
            step_lane(c, Isa::Portable, 5.0, self.cols(), n, None, true);
        }
    }

    #[test]
    fn empty_road_approaches_desired_speed() {
        let c = IdmConsts::new(&crate::config::Idm::default(), 0.1);
        let mut l = Lane::new(&[0.0], &[10.0], &[30.0]);
        for _ in 0..600 {
            l.step(&c, 1);
            assert!(l.v[0] <= 30.0 && l.a[0] <= 2.6 + 1e-12);
        }
        assert!((l.v[0] - 30.0).abs() < 0.3, "{}", l.v[0]);
    }

    #[test]
    fn follower_never_hits_stopped_leader() {
        let c = IdmConsts::new(&crate::config::Idm::default(), 0.1);
        // Leader stopped at 100 m; follower at 25 m/s from 0 m: emergency braking must suffice.
        let mut l = Lane::new(&[100.0, 0.0], &[0.0, 25.0], &[1e-9, 29.0]);
        for _ in 0..600 {
            l.step(&c, 2);
            let gap = l.d[0] - 5.0 - l.d[1];
            assert!(gap > 0.0, "collision: gap {gap}");
            assert!(l.a[1] >= -9.0 - 1e-9);
        }
        assert!(l.v[1] < 0.5 && l.d[0] - 5.0 - l.d[1] < 5.0);
    }

    /// The chunked back-to-front pass equals the textbook two-phase step
    /// (all plan from the old state, then all move), for every lane length
    /// around the chunk width, with and without the extra leader.
    #[test]
    fn chunked_pass_equals_two_phase_step() {
        // SUMO's T = 1 s (the AVX2 pass skips the product v·T) and another.
        for tau in [1.0, 1.3] {
            let p = crate::config::Idm {
                tau,
                ..Default::default()
            };
            chunked_pass_equals_two_phase_step_with(IdmConsts::new(&p, 0.1));
        }
    }

    fn chunked_pass_equals_two_phase_step_with(c: IdmConsts) {
        let mut g = Xoshiro256PlusPlus::seed_from_u64(5);
        let mut bound = 0;
        // Planned speeds below 0 (the AVX2 pass finalises them unclamped).
        let mut negative = 0;
        // Ordinary spacing, and tight spacing (gaps of 0.2–6 m: hard braking).
        // 1..=13 around the four-wide chunks; up to 41 for two-, three- and
        // four-chunk eight-wide passes with every remainder of four-wide ones.
        for (n, (s0, ds)) in (1..=41).flat_map(|n| [(n, (7.0, 40.0)), (n, (5.2, 5.8))]) {
            for with_extra in [false, true] {
                let mut d = vec![0.0; n];
                let mut x = 250.0;
                for di in d.iter_mut() {
                    *di = x;
                    x -= s0 + ds * crate::rng::uniform(&mut g);
                }
                let v: Vec<f64> = (0..n).map(|_| 29.0 * crate::rng::uniform(&mut g)).collect();
                let v0: Vec<f64> = (0..n)
                    .map(|_| 25.0 + 8.0 * crate::rng::uniform(&mut g))
                    .collect();
                let extra = with_extra.then(|| ExtraLeader {
                    d: (d[n / 2] + d[n - 1]) / 2.0 - 1.0,
                    v: 3.0,
                });
                // Reference: plan all from the old state, then move.
                let mut vpos: Vec<f64> = (0..n)
                    .map(|i| {
                        if i == 0 {
                            c.free_vpos(v[0], v0[0])
                        } else {
                            c.follow_vpos(v[i], v0[i], v[i - 1], d[i - 1] - 5.0 - d[i])
                        }
                    })
                    .collect();
                negative += (1..n).filter(|&i| vpos[i] == 0.0).count();
                if let Some(m) = extra {
                    if let Some(i) = d.iter().position(|&di| di < m.d) {
                        if i == 0 || d[i - 1] > m.d {
                            let vp = c.follow_vpos(v[i], v0[i], m.v, m.d - 5.0 - d[i]);
                            bound += (vp < vpos[i]) as usize;
                            vpos[i] = vpos[i].min(vp);
                        }
                    }
                }
                let vn: Vec<f64> = (0..n).map(|i| c.finalize(v[i], v0[i], vpos[i])).collect();
                // Every build the CPU has (portable, AVX2, AVX-512). With
                // `accel` off, the same positions and speeds and the
                // accelerations left as they were (a sentinel here).
                for isa in isas() {
                    for accel in [true, false] {
                        let mut l = Lane::new(&d, &v, &v0);
                        l.a.fill(-7.25);
                        step_lane(&c, isa, 5.0, l.cols(), n, extra, accel);
                        for i in 0..n {
                            let at = format!("n {n} i {i} extra {with_extra} {isa:?} {accel}");
                            assert_eq!(l.v[i], vn[i], "{at}");
                            assert_eq!(l.d[i], d[i] + vn[i] * 0.1, "{at}");
                            let a = if accel {
                                (vn[i] - v[i]) * (1.0 / 0.1)
                            } else {
                                -7.25
                            };
                            assert_eq!(l.a[i], a, "{at}");
                        }
                    }
                }
            }
        }
        // The extra leader bound (lowered the plan) in most lanes.
        assert!(bound >= 10, "{bound}");
        assert!(negative >= 10, "{negative}");
    }
}
