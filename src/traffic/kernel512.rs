//! The follower part of the lane step (docs/MODEL.md §2 steps 1–3) with AVX-512:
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
//! (`EnvBlock::step_avx512`); docs/BENCHMARKS.md (2026-12-24, b30b576) has what it gains.

#[cfg(target_arch = "x86_64")]
use super::{
    chunk::{chunk, gt_mask4, gt_mask8, map_consts, mask_min4, mask_min8, Consts},
    idm::IdmConsts,
    kernel::{Check, LaneCols},
};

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

/// Vehicles 1..n of one lane, back to front (see the module header); each
/// chunk's arithmetic is `chunk::chunk`, the AVX2 pass's own.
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
pub(super) unsafe fn followers_avx512<const ACCEL: bool, const TAU1: bool>(
    c: &IdmConsts,
    length: f64,
    cols: LaneCols<'_>,
    n: usize,
    chk: Check<'_>,
) {
    use std::arch::x86_64::*;
    let p = cols.ptrs(n + 3);
    if n < 2 {
        return;
    }
    let k = map_consts!(Consts::new(c, length), _mm512_set1_pd);
    // The same constants as four-wide vectors (their low halves).
    let y = map_consts!(k, _mm512_castpd512_pd256);
    // The plan's test (`kernel::Check`), broadcast.
    let (x_dl8, x_v8) = (_mm512_set1_pd(chk.dl), _mm512_set1_pd(chk.v));
    let (x_dl4, x_v4) = (_mm512_castpd512_pd256(x_dl8), _mm512_castpd512_pd256(x_v8));
    let q = (n - 1) / 8;
    let r = (n - 1) % 8;
    // (Macros, not closures, so that everything compiles inline with the
    // caller's target features.)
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
    // SAFETY (all blocks below): the CPU has the features (the caller's
    // guarantee). Eight-wide chunks cover slots 1 + 8j .. 9 + 8j ≤ 1 + 8q
    // ≤ n; four-wide ones start at 1 + 8q or 5 + 8q, below n, and end at
    // most 3 slots past slot n − 1, inside the n + 3 checked by `ptrs`.
    unsafe {
        // The front vehicle's old state (the front chunk's first leader).
        let (d_front, v_front) = (_mm512_set1_pd(*p.d), _mm512_set1_pd(*p.v));
        // The eight-wide chunk in front of slot 1 + 8j (or the front vehicle).
        macro_rules! front8 {
            ($j:expr) => {
                if $j > 0 {
                    (
                        _mm512_loadu_pd(p.d.add(1 + 8 * ($j - 1))),
                        _mm512_loadu_pd(p.v.add(1 + 8 * ($j - 1))),
                    )
                } else {
                    (d_front, v_front)
                }
            };
        }
        // The old state in front of slot 1 + 8q: the four-wide chunks'
        // front and the first eight-wide chunk's own.
        let (d8, v8) = front8!(q);
        // Four-wide chunks behind the eight-wide ones, back one first.
        if r > 0 {
            let i0 = 1 + 8 * q;
            // Lane 3 of these is slot i0 − 1.
            let (hd, hv) = (
                _mm512_extractf64x4_pd::<1>(d8),
                _mm512_extractf64x4_pd::<1>(v8),
            );
            let (dd0, vv0) = (_mm256_loadu_pd(p.d.add(i0)), _mm256_loadu_pd(p.v.add(i0)));
            if r > 4 {
                let i1 = i0 + 4;
                let (dd, vv) = (_mm256_loadu_pd(p.d.add(i1)), _mm256_loadu_pd(p.v.add(i1)));
                chunk!(
                    4,
                    y,
                    ACCEL,
                    TAU1,
                    p,
                    i1,
                    dd,
                    vv,
                    lead4!(dd, dd0),
                    lead4!(vv, vv0),
                    c,
                    chk,
                    x_dl4,
                    x_v4
                );
            }
            chunk!(
                4,
                y,
                ACCEL,
                TAU1,
                p,
                i0,
                dd0,
                vv0,
                lead4!(dd0, hd),
                lead4!(vv0, hv),
                c,
                chk,
                x_dl4,
                x_v4
            );
        }
        // Eight-wide chunks j = q − 1 .. 0, each carrying the vector in
        // front of it to the next.
        let (mut dd, mut vv) = (d8, v8);
        for j in (0..q).rev() {
            let i = 1 + 8 * j;
            let (df, vf) = front8!(j);
            chunk!(
                8,
                k,
                ACCEL,
                TAU1,
                p,
                i,
                dd,
                vv,
                lead8!(dd, df),
                lead8!(vv, vf),
                c,
                chk,
                x_dl8,
                x_v8
            );
            (dd, vv) = (df, vf);
        }
    }
}
