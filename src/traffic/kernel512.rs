//! The follower part of the lane step (SPEC.md §2 steps 1–3) with AVX-512:
//! the same IEEE operations in the same order as `kernel::followers` (and
//! its AVX2 form), eight vehicles per vector, hence bit-identical results.
//!
//! Followers are slots 1..n, front first. Slots 1 .. 1 + 8q (q = ⌊(n−1)/8⌋)
//! go in chunks of eight; the r = (n−1) mod 8 behind them in one or two
//! chunks of four, the last of which may run up to three slots into the
//! columns' padding (the padding `kernel::W − 1` the AVX2 pass needs, so
//! the column layout does not change). Chunks start on a fixed grid, so a
//! step's loads meet exactly the vectors the previous step stored (a load
//! across two stores still in the store buffer would wait for both to reach
//! the cache), except just after the vehicle count crosses a multiple of 8.
//!
//! The pass runs back to front: each chunk reads its leaders' old state
//! before the next chunk (further front) overwrites it. A chunk's leaders
//! are its own vector moved up one lane with lane 0 from the chunk in front
//! (`valignq`), which is loaded as that chunk's own vector and carried.
//!
//! A chunk of eight costs the same instructions as a chunk of four, and on
//! a CPU with 512-bit units (Zen 5) the same issue slots. The pass only
//! pays when it is inlined into a step compiled with the features
//! (`EnvBlock::step_avx512`); see DESIGN.md (session 22) for what it gains.

use super::idm::{IdmConsts, GAP_EPS};
use super::kernel::LaneCols;

/// True when the CPU can run [`followers_avx512`] (AVX-512 F and VL, besides
/// the AVX2 and FMA of the rest of the step).
pub fn cpu_has_avx512() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::is_x86_feature_detected!("avx512f")
            && std::is_x86_feature_detected!("avx512vl")
            && super::lane::cpu_has_avx2_fma()
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// The IDM plan, finalisation and move of one chunk, operation by operation
/// as `IdmConsts::follow_vpos_inv::<true>` and `IdmConsts::finalize`, at
/// either width (`$p` is the intrinsics' prefix): the AVX2 pass's form,
/// which leaves out v·T when T = 1 and the clamp of v_pos at 0 (neither can
/// change a result; `kernel`'s bit-identity test covers both).
#[cfg(target_arch = "x86_64")]
macro_rules! chunk {
    ($k:ident, $accel:expr, $tau1:expr, $dd:expr, $vv:expr, $dl:expr, $vl:expr,
     $pd:expr, $pv:expr, $pa:expr, $pv0:expr, $piv:expr, $i:expr,
     $load:ident, $store:ident, $sub:ident, $add:ident, $mul:ident, $div:ident,
     $max:ident, $min:ident) => {{
        let (dd, vv, dl, vl) = ($dd, $vv, $dl, $vl);
        let vv0 = $load($pv0.add($i));
        let iv = $load($piv.add($i));
        let gap = $sub($sub(dl, $k.len), dd);
        let vt = if $tau1 { vv } else { $mul(vv, $k.tau) };
        let dyn_gap = $add(vt, $mul($mul(vv, $sub(vv, vl)), $k.inv2));
        let s_star = $add($k.min_gap, $max(dyn_gap, $k.zero));
        let s = $max(gap, $k.eps);
        let r = $mul(vv, iv);
        let r2 = $mul(r, r);
        let r4 = $mul(r2, r2);
        let q = $div($mul(s_star, s_star), $mul(s, s));
        let acc = $mul($k.accel, $sub($sub($k.one, r4), q));
        let vpos = $add(vv, $mul(acc, $k.dt));
        let v_hi = $min(vpos, vv0);
        let v_lo = $max($sub(vv, $k.edv), $k.zero);
        let vn = $max(v_lo, v_hi);
        if $accel {
            $store($pa.add($i), $mul($sub(vn, vv), $k.inv_dt));
        }
        $store($pv.add($i), vn);
        $store($pd.add($i), $add(dd, $mul(vn, $k.dt)));
    }};
}

/// The pass's constants at one width.
#[cfg(target_arch = "x86_64")]
#[derive(Clone, Copy)]
struct Consts<T> {
    len: T,
    tau: T,
    min_gap: T,
    inv2: T,
    eps: T,
    accel: T,
    dt: T,
    inv_dt: T,
    edv: T,
    zero: T,
    one: T,
}

/// Vehicles 1..n of one lane, back to front (see the module header).
///
/// Not itself compiled with the features but always inlined: the step that
/// calls it (`EnvBlock::step_avx512`) is, so its intrinsics inline there
/// (a `#[target_feature]` function was left out of line by LLVM, at a call
/// and a spill of the caller's vectors per lane step). Called from code
/// without the features, it still gives the same results, slowly.
///
/// # Safety
/// The CPU must have AVX-512 F and VL ([`cpu_has_avx512`]); every slice
/// must hold n + 3 values.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
pub unsafe fn followers_avx512<const ACCEL: bool, const TAU1: bool>(
    c: &IdmConsts,
    length: f64,
    cols: LaneCols<'_>,
    n: usize,
) {
    use std::arch::x86_64::*;
    let LaneCols {
        d,
        v,
        a,
        v0,
        inv_v0,
    } = cols;
    let m = n + 3;
    assert!(d.len() >= m && v.len() >= m && a.len() >= m && v0.len() >= m && inv_v0.len() >= m);
    if n < 2 {
        return;
    }
    let (pd, pv, pa, pv0, piv) = (
        d.as_mut_ptr(),
        v.as_mut_ptr(),
        a.as_mut_ptr(),
        v0.as_ptr(),
        inv_v0.as_ptr(),
    );
    let z = _mm512_set1_pd;
    let k = Consts {
        len: z(length),
        tau: z(c.tau),
        min_gap: z(c.min_gap),
        inv2: z(c.inv_two_sqrt_ab),
        eps: z(GAP_EPS),
        accel: z(c.accel),
        dt: z(c.dt),
        inv_dt: z(c.inv_dt),
        edv: z(c.emergency_dv),
        zero: _mm512_setzero_pd(),
        one: z(1.0),
    };
    let h = _mm512_castpd512_pd256;
    let y = Consts {
        len: h(k.len),
        tau: h(k.tau),
        min_gap: h(k.min_gap),
        inv2: h(k.inv2),
        eps: h(k.eps),
        accel: h(k.accel),
        dt: h(k.dt),
        inv_dt: h(k.inv_dt),
        edv: h(k.edv),
        zero: h(k.zero),
        one: h(k.one),
    };
    let followers = n - 1;
    let q = followers / 8;
    let r = followers % 8;
    // SAFETY (all blocks below): the CPU has the features (the caller's
    // guarantee). Eight-wide chunks cover slots 1 + 8j .. 9 + 8j ≤ 1 + 8q
    // ≤ n; four-wide ones start at 1 + 8q or 5 + 8q, below n, and end at
    // most 3 slots past slot n − 1, inside the n + 3 asserted above.
    // The front vehicle's old state (the front chunk's first leader).
    let (d_front, v_front) = unsafe { (_mm512_set1_pd(*pd), _mm512_set1_pd(*pv)) };
    // (Macros, not closures, so that everything compiles inline with this
    // function's target features.)
    // Leaders of a four-wide chunk from its own vector and the vector in
    // front of it (lane 3 becomes lane 0); of an eight-wide one (lane 7).
    macro_rules! lead4 {
        ($own:expr, $front:expr) => {
            _mm256_castsi256_pd(_mm256_alignr_epi64::<3>(
                _mm256_castpd_si256($own),
                _mm256_castpd_si256($front),
            ))
        };
    }
    macro_rules! lead8 {
        ($own:expr, $front:expr) => {
            _mm512_castsi512_pd(_mm512_alignr_epi64::<7>(
                _mm512_castpd_si512($own),
                _mm512_castpd_si512($front),
            ))
        };
    }
    // The eight-wide chunk in front of slot 1 + 8j (or the front vehicle).
    macro_rules! front8 {
        ($j:expr) => {
            if $j > 0 {
                (
                    _mm512_loadu_pd(pd.add(1 + 8 * ($j - 1))),
                    _mm512_loadu_pd(pv.add(1 + 8 * ($j - 1))),
                )
            } else {
                (d_front, v_front)
            }
        };
    }
    unsafe {
        // Four-wide chunks behind the eight-wide ones, back one first.
        let (mut fd, mut fv) = (d_front, v_front);
        let loaded8 = r > 0;
        if r > 0 {
            let i0 = 1 + 8 * q;
            let (d8, v8) = front8!(q);
            (fd, fv) = (d8, v8);
            // The chunk in front of i0, as a four-wide vector whose lane 3
            // is slot i0 − 1.
            let (hd, hv) = (
                _mm512_extractf64x4_pd::<1>(d8),
                _mm512_extractf64x4_pd::<1>(v8),
            );
            let (dd0, vv0) = (_mm256_loadu_pd(pd.add(i0)), _mm256_loadu_pd(pv.add(i0)));
            if r > 4 {
                let i1 = i0 + 4;
                let (dd, vv) = (_mm256_loadu_pd(pd.add(i1)), _mm256_loadu_pd(pv.add(i1)));
                chunk!(
                    y,
                    ACCEL,
                    TAU1,
                    dd,
                    vv,
                    lead4!(dd, dd0),
                    lead4!(vv, vv0),
                    pd,
                    pv,
                    pa,
                    pv0,
                    piv,
                    i1,
                    _mm256_loadu_pd,
                    _mm256_storeu_pd,
                    _mm256_sub_pd,
                    _mm256_add_pd,
                    _mm256_mul_pd,
                    _mm256_div_pd,
                    _mm256_max_pd,
                    _mm256_min_pd
                );
            }
            chunk!(
                y,
                ACCEL,
                TAU1,
                dd0,
                vv0,
                lead4!(dd0, hd),
                lead4!(vv0, hv),
                pd,
                pv,
                pa,
                pv0,
                piv,
                i0,
                _mm256_loadu_pd,
                _mm256_storeu_pd,
                _mm256_sub_pd,
                _mm256_add_pd,
                _mm256_mul_pd,
                _mm256_div_pd,
                _mm256_max_pd,
                _mm256_min_pd
            );
        }
        if q == 0 {
            return;
        }
        // Eight-wide chunks j = q − 1 .. 0, each carrying the vector in
        // front of it to the next.
        let (mut dd, mut vv) = if loaded8 { (fd, fv) } else { front8!(q) };
        for j in (0..q).rev() {
            let i = 1 + 8 * j;
            let (df, vf) = front8!(j);
            chunk!(
                k,
                ACCEL,
                TAU1,
                dd,
                vv,
                lead8!(dd, df),
                lead8!(vv, vf),
                pd,
                pv,
                pa,
                pv0,
                piv,
                i,
                _mm512_loadu_pd,
                _mm512_storeu_pd,
                _mm512_sub_pd,
                _mm512_add_pd,
                _mm512_mul_pd,
                _mm512_div_pd,
                _mm512_max_pd,
                _mm512_min_pd
            );
            (dd, vv) = (df, vf);
        }
    }
}
