//! Adam (as [`crate::adam`], PyTorch's rule; docs/MODEL.md §7) for AVX-512 without
//! denormal stalls, bit-identical to the plain f32 body.
//!
//! Late in training many parameters get exactly zero gradient (inputs of
//! dead ReLU units), and their Adam moments decay into the f32 denormal
//! range, where they stay (`0.9 · m` rounds back to `m` for the last few
//! ulps): at the end of a 1M-step co-opt run 30 % of the moments were
//! denormal. Every vector operation with a denormal operand or result then
//! takes a microcode assist, and Adam grew from 6 % of an update in the
//! benchmark to 17 % in training.
//!
//! Vectors of 8 elements that hold any tiny value therefore go through an
//! emulation in f64, where those values are normal: each f32 operation of
//! the plain body is done in f64 and rounded to f32 precision at once, in
//! f64 (`rnd32`), the tiny results by integer rounding instead of a denormal
//! conversion. One f32 operation (+, −, ×, ÷, √ of f32 values) computed in
//! f64 and then rounded to f32 gives the correctly rounded f32 result
//! (53 ≥ 2·24 + 2: double rounding is innocuous), so the emulation returns
//! the plain body's bits; a test checks it on millions of random and edge
//! values. Other vectors take the plain body.
//!
//! Most tiny moments late in training belong to long-dead units and sit at
//! a fixed point: zero gradient, m = ±k·2⁻¹⁴⁹ with k ≤ 4 (0.9·k rounds back
//! to k) and a step that rounds to zero. For those lanes the plain body
//! changes only v (to β₂ ⊗ v), so a vector whose tiny values are all in such
//! "dead" lanes runs the plain body on its other lanes (dead lanes zeroed,
//! no denormal in sight) and one f64 multiply for the dead lanes' v
//! ([`dead_lanes`]); only the rest (≈ 9 % of the vectors at the end of a 1M
//! run, against 67 % holding a tiny value) take the whole emulation.

#![cfg(target_arch = "x86_64")]

use crate::adam::AdamParams;
use std::arch::x86_64::*;

/// Smallest normal f32, 2⁻¹²⁶ (as f64).
const MIN_NORMAL: f64 = f64::from_bits((1023 - 126) << 52);
/// Vectors with any |value| in (0, TINY = 2⁻⁵⁰) take the emulation (a value that
/// small, or its square, would make the plain body touch denormals).
const TINY: f32 = f32::from_bits((127 - 50) << 23);
/// Vectors with any |value| above HUGE = 2⁶⁰ (or inf, NaN) keep the plain
/// body, and with it its own inf and NaN results.
const HUGE: f32 = f32::from_bits((127 + 60) << 23);

/// `x` rounded to f32 precision (correctly, to nearest even), as f64.
///
/// Adding and taking away `M = 1.5 · 2^(e + 29)`, where `2^e` is `x`'s binade
/// (at least 2⁻¹²⁶), rounds `x` to a multiple of M's f64 ulp, `2^(e − 23)`:
/// the f32 ulp at `x`, 2⁻¹⁴⁹ below the normal range (|x| < 2^(e+1) keeps
/// `x + M` in M's binade, so both operations are exact but the one rounding,
/// to nearest even). Integer operations on the exponent, no conversion.
#[inline(always)]
unsafe fn rnd32(x: __m512d) -> __m512d {
    let xi = _mm512_castpd_si512(x);
    let sign = _mm512_and_si512(xi, _mm512_set1_epi64(i64::MIN));
    let e = _mm512_and_si512(xi, _mm512_set1_epi64(0x7ff0_0000_0000_0000));
    let e = _mm512_max_epi64(e, _mm512_set1_epi64((1023 - 126) << 52));
    let big = _mm512_castsi512_pd(_mm512_add_epi64(
        e,
        _mm512_set1_epi64((29 << 52) | (1 << 51)),
    ));
    let r = _mm512_sub_pd(_mm512_add_pd(x, big), big);
    // A magnitude rounding to zero keeps x's sign.
    _mm512_castsi512_pd(_mm512_or_si512(_mm512_castpd_si512(r), sign))
}

/// [`rnd32`] of values known to round into the normal f32 range (or 0).
#[inline(always)]
unsafe fn rnd32_normal(x: __m512d) -> __m512d {
    _mm512_cvtps_pd(_mm512_cvtpd_ps(x))
}

/// 2⁻¹²⁶ with the sign of each lane of `x` (f64).
#[inline(always)]
unsafe fn signed_min_normal(x: __m512d) -> __m512d {
    let sign = _mm512_and_si512(_mm512_castpd_si512(x), _mm512_set1_epi64(i64::MIN));
    _mm512_castsi512_pd(_mm512_or_si512(sign, _mm512_set1_epi64((1023 - 126) << 52)))
}

/// Eight f32 values widened exactly to f64, denormals without a denormal
/// operand: a denormal `k · 2⁻¹⁴⁹` plus 2⁻¹²⁶ in the integer bits is the
/// normal `2⁻¹²⁶ + k · 2⁻¹⁴⁹`, converted exactly, and 2⁻¹²⁶ is taken away
/// again in f64 (exact).
#[inline(always)]
unsafe fn widen(x: __m256) -> __m512d {
    let bits = _mm256_castps_si256(x);
    let exp = _mm256_and_si256(bits, _mm256_set1_epi32(0x7f80_0000));
    let den = _mm256_cmpeq_epi32_mask(exp, _mm256_setzero_si256());
    let lifted = _mm256_mask_add_epi32(bits, den, bits, _mm256_set1_epi32(0x0080_0000));
    let y = _mm512_cvtps_pd(_mm256_castsi256_ps(lifted));
    let c = signed_min_normal(y);
    let r = _mm512_mask_sub_pd(y, den, y, c);
    // ±0 − ±2⁻¹²⁶ + ±2⁻¹²⁶ is +0: put −0's sign back.
    let sign = _mm512_and_si512(_mm512_castpd_si512(y), _mm512_set1_epi64(i64::MIN));
    _mm512_castsi512_pd(_mm512_or_si512(_mm512_castpd_si512(r), sign))
}

/// Eight f64 values that are exactly f32 values, narrowed, tiny ones without
/// a denormal result: `x ± 2⁻¹²⁶` is a normal f32, converted exactly, and
/// 2⁻¹²⁶ is taken away again in its integer bits.
#[inline(always)]
unsafe fn narrow(x: __m512d) -> __m256 {
    let ax = _mm512_abs_pd(x);
    let tiny = _mm512_cmp_pd_mask::<_CMP_LT_OQ>(ax, _mm512_set1_pd(MIN_NORMAL));
    let y = _mm512_mask_add_pd(x, tiny, x, signed_min_normal(x));
    let bits = _mm256_castps_si256(_mm512_cvtpd_ps(y));
    let tiny8 = tiny as __mmask8;
    _mm256_castsi256_ps(_mm256_mask_sub_epi32(
        bits,
        tiny8,
        bits,
        _mm256_set1_epi32(0x0080_0000),
    ))
}

/// The lanes whose values are tiny but non-zero.
#[inline(always)]
unsafe fn tiny_lanes(x: __m256) -> __mmask8 {
    let ax = _mm256_andnot_ps(_mm256_set1_ps(-0.0), x);
    let nonzero = _mm256_cmp_ps_mask::<_CMP_NEQ_UQ>(ax, _mm256_setzero_ps());
    let tiny = _mm256_cmp_ps_mask::<_CMP_LT_OQ>(ax, _mm256_set1_ps(TINY));
    nonzero & tiny
}

/// The largest K ≤ 64 such that every denormal first moment k·2⁻¹⁴⁹ with
/// 1 ≤ k ≤ K is a fixed point of `β₁ ⊗ m` (f32 rounds β₁·k back to k) and
/// `step ⊗ m` rounds to zero: for those moments a zero gradient leaves the
/// parameter and m unchanged (see [`dead_lanes`]).
fn dead_moment_bound(b1: f32, step: f32) -> u32 {
    let mut k = 0u32;
    while k < 64 {
        let x = (k + 1) as f64;
        // Both products are exact in f64 (24 + 7 bits); f32 rounds them to
        // whole multiples of 2⁻¹⁴⁹, i.e. to integers here, ties to even.
        let fixed = (b1 as f64 * x).round_ties_even() == x;
        let vanishes = step as f64 * x <= 0.5;
        if !(fixed && vanishes) {
            break;
        }
        k += 1;
    }
    k
}

/// The "dead" lanes of Adam's inputs, for which the plain body changes only
/// v, to β₂ ⊗ v: a zero gradient (±0); m = +0 or ±k·2⁻¹⁴⁹ with k ≤ `km`
/// ([`dead_moment_bound`]); v = +0 or positive and finite; p neither −0 nor
/// NaN. Then m ⊗ β₁ ⊕ (1 − β₁) ⊗ g = m (a fixed point plus a signed zero),
/// (1 − β₂) ⊗ g ⊗ g = +0, step ⊗ m = ±0, so the step is ±0 / (positive
/// denominator) and p ⊖ ±0 = p (p = −0 would become +0, a NaN payload
/// could change). These are the moments of long-dead ReLU units, where
/// they settle; late in training most tiny moments are of this kind.
#[inline(always)]
unsafe fn dead_lanes(p: __m256, g: __m256, m: __m256, v: __m256, km: __m256i) -> __mmask8 {
    let bits = |x: __m256| _mm256_castps_si256(x);
    let abs = |x: __m256| _mm256_and_si256(bits(x), _mm256_set1_epi32(i32::MAX));
    let neg_zero = _mm256_set1_epi32(i32::MIN);
    let g_zero = _mm256_cmpeq_epi32_mask(abs(g), _mm256_setzero_si256());
    let m_dead = _mm256_cmple_epu32_mask(abs(m), km) & _mm256_cmpneq_epi32_mask(bits(m), neg_zero);
    let v_ok = _mm256_cmple_epu32_mask(bits(v), _mm256_set1_epi32(0x7f7f_ffff));
    let p_ok = _mm256_cmpneq_epi32_mask(bits(p), neg_zero)
        & _mm256_cmple_epu32_mask(abs(p), _mm256_set1_epi32(0x7f80_0000));
    g_zero & m_dead & v_ok & p_ok
}

/// The emulation may take these eight lanes (finite, not huge).
#[inline(always)]
unsafe fn finite_moderate(x: __m256) -> bool {
    let ax = _mm256_andnot_ps(_mm256_set1_ps(-0.0), x);
    _mm256_cmp_ps_mask::<_CMP_NLE_UQ>(ax, _mm256_set1_ps(HUGE)) == 0
}

/// One Adam step over slices of equal length (`step`, `isb` as in
/// [`crate::adam::adam_step`]), bit-identical to its plain body.
///
/// # Safety
/// The CPU must have AVX-512F and AVX-512VL; the slices must have equal lengths.
#[target_feature(enable = "avx512f,avx512vl")]
pub unsafe fn adam(
    h: &AdamParams,
    step: f32,
    isb: f32,
    p: &mut [f32],
    g: &[f32],
    m: &mut [f32],
    v: &mut [f32],
) {
    let n = p.len();
    let mut i = 0;
    let (b1, b2) = (h.beta1, h.beta2);
    let (c1, c2) = (1.0 - b1, 1.0 - b2);
    let k = |x: f32| _mm512_set1_pd(x as f64);
    let (vb1, vb2, vc1, vc2) = (k(b1), k(b2), k(c1), k(c2));
    let (vstep, visb, veps) = (k(step), k(isb), k(h.eps));
    let km = _mm256_set1_epi32(dead_moment_bound(b1, step) as i32);
    while i + 8 <= n {
        let (pp, gp, mp, vp) = (
            p.as_mut_ptr().add(i),
            g.as_ptr().add(i),
            m.as_mut_ptr().add(i),
            v.as_mut_ptr().add(i),
        );
        let (p8, g8, m8, v8) = (
            _mm256_loadu_ps(pp),
            _mm256_loadu_ps(gp),
            _mm256_loadu_ps(mp),
            _mm256_loadu_ps(vp),
        );
        let (p_tiny, g_tiny) = (tiny_lanes(p8), tiny_lanes(g8));
        let tiny = p_tiny | g_tiny | tiny_lanes(m8) | tiny_lanes(v8);
        let (p_tiny, g_tiny) = (p_tiny != 0, g_tiny != 0);
        let dead = if tiny != 0 {
            dead_lanes(p8, g8, m8, v8, km)
        } else {
            0
        };
        if tiny != 0 && tiny & !dead == 0 {
            // Every tiny value is in a dead lane: the other lanes take the
            // plain body with the dead lanes zeroed, which keeps denormals
            // out; the dead lanes keep p and m and take v ← β₂ ⊗ v, done
            // exactly in f64.
            let live = !dead;
            let z = _mm256_setzero_ps();
            let mut lanes = [[0f32; 8]; 4];
            for (out, x) in lanes.iter_mut().zip([p8, g8, m8, v8]) {
                _mm256_storeu_ps(out.as_mut_ptr(), _mm256_mask_mov_ps(z, live, x));
            }
            let [mut pl, gl, mut ml, mut vl] = lanes;
            crate::adam::adam_body(h, step, isb, &mut pl, &gl, &mut ml, &mut vl);
            let vd = narrow(rnd32(_mm512_mul_pd(vb2, widen(v8))));
            let load = |x: &[f32; 8]| _mm256_loadu_ps(x.as_ptr());
            _mm256_storeu_ps(pp, _mm256_mask_blend_ps(live, p8, load(&pl)));
            _mm256_storeu_ps(mp, _mm256_mask_blend_ps(live, m8, load(&ml)));
            _mm256_storeu_ps(vp, _mm256_mask_blend_ps(live, vd, load(&vl)));
            i += 8;
            continue;
        }
        let emulate = tiny != 0
            && finite_moderate(p8)
            && finite_moderate(g8)
            && finite_moderate(m8)
            && finite_moderate(v8);
        if !emulate {
            crate::adam::adam_body(
                h,
                step,
                isb,
                &mut p[i..i + 8],
                &g[i..i + 8],
                &mut m[i..i + 8],
                &mut v[i..i + 8],
            );
            i += 8;
            continue;
        }
        // Parameters are hardly ever tiny, gradients seldom (the tiny values
        // are the moments of zero gradients): values without a denormal
        // widen by a plain conversion.
        let wide = |x: __m256, tiny: bool| if tiny { widen(x) } else { _mm512_cvtps_pd(x) };
        let (pd, gd, md, vd) = (wide(p8, p_tiny), wide(g8, g_tiny), widen(m8), widen(v8));
        let r = |x| rnd32(x);
        let rn = |x| rnd32_normal(x);
        let (mn, vn) = if !g_tiny && _mm256_cmp_ps_mask::<_CMP_NEQ_UQ>(g8, _mm256_setzero_ps()) == 0
        {
            // Every gradient is ±0 (dead units): c1·g, c2·g and (c2·g)·g are
            // exact signed zeros, and adding one to an f32 value is exact.
            let z1 = _mm512_mul_pd(vc1, gd);
            let gg = _mm512_mul_pd(_mm512_mul_pd(vc2, gd), gd);
            (
                _mm512_add_pd(r(_mm512_mul_pd(vb1, md)), z1),
                _mm512_add_pd(r(_mm512_mul_pd(vb2, vd)), gg),
            )
        } else {
            // |g| ≥ 2⁻⁵⁰ or 0 when no gradient is tiny: c1·g ≥ 2⁻⁵⁴,
            // c2·g ≥ 2⁻⁶⁰ and (c2·g)·g ≥ 2⁻¹¹⁰ round in the normal range.
            let rg = |x| if g_tiny { r(x) } else { rn(x) };
            let mn = r(_mm512_add_pd(
                r(_mm512_mul_pd(vb1, md)),
                rg(_mm512_mul_pd(vc1, gd)),
            ));
            let gg = rg(_mm512_mul_pd(rg(_mm512_mul_pd(vc2, gd)), gd));
            (mn, r(_mm512_add_pd(r(_mm512_mul_pd(vb2, vd)), gg)))
        };
        // √v ≥ 2⁻⁷⁴ (or 0), √v·isb and + eps: normal, so plain round trips.
        let den = rn(_mm512_add_pd(
            rn(_mm512_mul_pd(rn(_mm512_sqrt_pd(vn)), visb)),
            veps,
        ));
        let q = r(_mm512_div_pd(r(_mm512_mul_pd(vstep, mn)), den));
        let pn = r(_mm512_sub_pd(pd, q));
        _mm256_storeu_ps(mp, narrow(mn));
        _mm256_storeu_ps(vp, narrow(vn));
        _mm256_storeu_ps(pp, narrow(pn));
        i += 8;
    }
    if i < n {
        crate::adam::adam_body(h, step, isb, &mut p[i..], &g[i..], &mut m[i..], &mut v[i..]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::adam::adam_body;

    /// Random f32 bit patterns from every class the moments and parameters
    /// meet: zeros, denormals, tiny and ordinary normals, any finite value,
    /// and now and then inf or NaN.
    fn value(s: &mut u64, wild: bool) -> f32 {
        *s ^= *s << 13;
        *s ^= *s >> 7;
        *s ^= *s << 17;
        let r = *s;
        let sign = ((r >> 63) as u32) << 31;
        let mant = (r >> 8) as u32 & 0x7f_ffff;
        let bits = match r % if wild { 16 } else { 13 } {
            0 => sign,
            1..=4 => sign | mant,
            5..=6 => sign | (((r >> 40) % 30 + 1) as u32) << 23 | mant,
            7..=12 => sign | (((r >> 40) % 40 + 97) as u32) << 23 | mant,
            13..=14 => sign | (((r >> 40) % 254 + 1) as u32) << 23 | mant,
            _ => sign | 0x7f80_0000 | (mant & (((r >> 32) & 1) as u32 * 0x7f_ffff)),
        };
        f32::from_bits(bits)
    }

    /// The emulation gives the plain body's bits: on values that keep every
    /// vector in the emulation (`wild` false: no inf, NaN or huge values),
    /// and on wild mixtures where the two paths alternate.
    #[test]
    fn bit_identical_to_the_plain_body() {
        if !(is_x86_feature_detected!("avx512f") && is_x86_feature_detected!("avx512vl")) {
            return;
        }
        for wild in [false, true] {
            check(wild);
        }
    }

    fn check(wild: bool) {
        let h = AdamParams::with_lr(3e-4);
        let mut s = 0x9e37_79b9_7f4a_7c15u64;
        for t in [1u64, 2, 10, 1000, 1_000_000] {
            let bc1 = 1.0 - (h.beta1 as f64).powi(t as i32);
            let bc2 = 1.0 - (h.beta2 as f64).powi(t as i32);
            let (step, isb) = ((h.lr as f64 / bc1) as f32, (1.0 / bc2.sqrt()) as f32);
            for _ in 0..200 {
                let n = 1 + (value(&mut s, false).to_bits() % 997) as usize;
                let mut gen = |n: usize| (0..n).map(|_| value(&mut s, wild)).collect::<Vec<f32>>();
                let (mut p0, mut g, mut m0, mut v0) = (gen(n), gen(n), gen(n), gen(n));
                // The shapes of training: vectors of zero gradients (dead
                // units) and vectors whose gradients are ordinary but whose
                // moments may be tiny (the emulation's shortcuts for each).
                for (c, chunk) in g.chunks_mut(8).enumerate() {
                    for x in chunk.iter_mut() {
                        let sign = x.to_bits() & 0x8000_0000;
                        match c % 3 {
                            0 => *x = f32::from_bits(sign),
                            1 if x.abs() < TINY => {
                                *x = f32::from_bits(sign | 0x3c00_0000 | (x.to_bits() & 0x7f_ffff))
                            }
                            _ => {}
                        }
                    }
                }
                // Dead units (every third zero-gradient chunk): moments at
                // or near their fixed points (m = ±k·2⁻¹⁴⁹ with k ≤ 6
                // straddles the bound of 4; v up to 600·2⁻¹⁴⁹ straddles
                // 500), parameters ±0 now and then; other lanes as drawn.
                for c in (0..n.div_ceil(8)).filter(|c| c % 9 == 0) {
                    for i in c * 8..(c * 8 + 8).min(n) {
                        let r = value(&mut s, false).to_bits();
                        let sign = r & 0x8000_0000;
                        match r % 8 {
                            0..=4 => m0[i] = f32::from_bits(sign | ((r >> 8) % 7)),
                            5 => m0[i] = 0.0,
                            _ => {}
                        }
                        if !(r >> 4).is_multiple_of(4) {
                            v0[i] = f32::from_bits((r >> 12) % 601);
                        }
                        if (r >> 6).is_multiple_of(8) {
                            p0[i] = f32::from_bits(sign);
                        }
                    }
                }
                // v is a mean of squares: keep it non-negative as in use.
                let v0: Vec<f32> = v0.iter().map(|x| x.abs()).collect();
                let (mut p1, mut m1, mut v1) = (p0.clone(), m0.clone(), v0.clone());
                let (mut p2, mut m2, mut v2) = (p0.clone(), m0.clone(), v0.clone());
                adam_body(&h, step, isb, &mut p1, &g, &mut m1, &mut v1);
                // SAFETY: features detected; equal lengths.
                unsafe { adam(&h, step, isb, &mut p2, &g, &mut m2, &mut v2) };
                for i in 0..n {
                    let same =
                        |a: f32, b: f32| a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan());
                    assert!(
                        same(p1[i], p2[i]) && same(m1[i], m2[i]) && same(v1[i], v2[i]),
                        "t {t} [{i}] p {:e} g {:e} m {:e} v {:e}: plain ({:e}, {:e}, {:e}) vs ({:e}, {:e}, {:e})",
                        p0[i], g[i], m0[i], v0[i], p1[i], m1[i], v1[i], p2[i], m2[i], v2[i]
                    );
                }
            }
        }
    }
}
