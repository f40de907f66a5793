//! AVX-512 kernel for the narrow products of the fused SAC path (docs/MODEL.md §7):
//! `C[m, n] = A[m, k] · B[k, n]` with n ≤ 4 output columns and row-major A,
//! i.e. the critics' one-unit output layer and the actor's `[mean | log σ]`
//! head. The column-panel tiles of [`crate::dense512`] waste 12–15 of 16
//! lanes there (measured 6 and 19 GFLOP/s, a tenth of an update).
//!
//! Here rows go in the lanes: 16 rows × 16 k of A are loaded and transposed
//! in registers (four shuffle stages), so vector `t` holds column `k₀ + t`
//! of 16 rows, and each output column's accumulator takes one FMA per k with
//! a broadcast element of B. Every output element is therefore summed in the
//! same order as by the AVX2 body of [`crate::dense`] (one FMA chain over k
//! from zero; for a single column read from a contiguous B, its eight
//! partial chains added pairwise), then the same epilogue (`bias + acc`,
//! `c + acc`, ReLU as `max(x, 0)`): bit-identical to the other paths of
//! [`crate::dense::gemm`] (tested).

#![cfg(target_arch = "x86_64")]

use crate::dense::{Init, Strided};
use crate::dense512::Geom;
use std::arch::x86_64::*;

/// Widest output this kernel takes.
pub const MAX_N: usize = 4;

/// `C (=|+=) A·B` (+ bias, ReLU) for `n ≤ MAX_N` and `a.cs == 1`, as in
/// [`crate::dense::gemm`].
///
/// # Safety
/// The CPU must have AVX-512F, and the operands must hold the elements the
/// shapes and strides address (`crate::dense::gemm` asserts both bounds).
#[target_feature(enable = "avx512f")]
#[allow(clippy::too_many_arguments)]
pub unsafe fn gemm(
    m: usize,
    n: usize,
    k: usize,
    a: Strided,
    b: &[f32],
    ldb: usize,
    c: &mut [f32],
    ldc: usize,
    init: Init,
    relu: bool,
) {
    debug_assert!(n <= MAX_N && a.cs == 1);
    let g = Geom::new(k, a, b, ldb, c, ldc, init, relu);
    match n {
        1 => rows::<1, 4>(&g, m),
        2 => rows::<2, 2>(&g, m),
        3 => rows::<3, 1>(&g, m),
        _ => rows::<4, 1>(&g, m),
    }
}

/// All rows: groups of R whole 16-row blocks, then single blocks (the last
/// one partial). With one output column an accumulator is one FMA chain per
/// 16 rows, latency-bound; R blocks side by side give R independent chains.
#[inline(always)]
unsafe fn rows<const N: usize, const R: usize>(g: &Geom, m: usize) {
    let mut i = 0;
    if N == 1 && g.ldb == 1 {
        while i < m {
            let live = (m - i).min(16);
            let acc = dot_block(g, i, live);
            store(g, i, live, &[acc]);
            i += live;
        }
        return;
    }
    if R > 1 {
        while i + 16 * R <= m {
            group::<N, R>(g, i, 16);
            i += 16 * R;
        }
    }
    while i < m {
        let live = (m - i).min(16);
        group::<N, 1>(g, i, live);
        i += live;
    }
}

/// R blocks of 16 rows from row `i` (`live` rows in each: 16, or fewer in a
/// single last block), accumulated over k, then the epilogue.
#[inline(always)]
unsafe fn group<const N: usize, const R: usize>(g: &Geom, i: usize, live: usize) {
    let ap = g.a.data.as_ptr();
    let mut acc = [[_mm512_setzero_ps(); N]; R];
    let mut p = 0;
    while p < g.k {
        let kt = (g.k - p).min(16);
        for (q, acc) in acc.iter_mut().enumerate() {
            let row = |l: usize| ap.add((i + 16 * q + l) * g.a.rs + p);
            let mut r = [_mm512_setzero_ps(); 16];
            if live == 16 && kt == 16 {
                // Whole blocks (almost all the work): constant trip counts
                // keep the vectors in registers.
                for (l, v) in r.iter_mut().enumerate() {
                    *v = _mm512_loadu_ps(row(l));
                }
                for (t, &x) in transpose16(r).iter().enumerate() {
                    fma_cols(acc, x, g.bp.add((p + t) * g.ldb));
                }
            } else {
                let kmask = ((1u32 << kt) - 1) as __mmask16;
                for (l, v) in r.iter_mut().enumerate().take(live) {
                    *v = _mm512_maskz_loadu_ps(kmask, row(l));
                }
                for (t, &x) in transpose16(r).iter().enumerate().take(kt) {
                    fma_cols(acc, x, g.bp.add((p + t) * g.ldb));
                }
            }
        }
        p += kt;
    }
    for (q, acc) in acc.iter().enumerate() {
        store(g, i + 16 * q, live, acc);
    }
}

/// One output column read from a contiguous B (`ldb == 1`: a critic's last
/// layer) for 16 rows from row `i`, summed as the AVX2 path of
/// [`crate::dense`] sums such dot products: eight partial chains over
/// `k ≡ q (mod 8)` up to the last multiple of 8, added pairwise
/// `((p0 + p1) + (p2 + p3)) + ((p4 + p5) + (p6 + p7))`, then the remaining
/// `k mod 8` terms chained on in order.
#[inline(always)]
unsafe fn dot_block(g: &Geom, i: usize, live: usize) -> __m512 {
    let (ap, bp) = (g.a.data.as_ptr(), g.bp);
    let k8 = g.k - g.k % 8;
    let mut part = [_mm512_setzero_ps(); 8];
    let mut s = None;
    let combine = |q: &[__m512; 8]| {
        let h = |x, y| _mm512_add_ps(x, y);
        h(
            h(h(q[0], q[1]), h(q[2], q[3])),
            h(h(q[4], q[5]), h(q[6], q[7])),
        )
    };
    let mut p = 0;
    while p < g.k {
        let kt = (g.k - p).min(16);
        let row = |l: usize| ap.add((i + l) * g.a.rs + p);
        let mut r = [_mm512_setzero_ps(); 16];
        if live == 16 && p + 16 <= k8 {
            for (l, v) in r.iter_mut().enumerate() {
                *v = _mm512_loadu_ps(row(l));
            }
            for (t, &x) in transpose16(r).iter().enumerate() {
                part[t % 8] = _mm512_fmadd_ps(x, _mm512_set1_ps(*bp.add(p + t)), part[t % 8]);
            }
        } else {
            let kmask = ((1u32 << kt) - 1) as __mmask16;
            for (l, v) in r.iter_mut().enumerate().take(live) {
                *v = _mm512_maskz_loadu_ps(kmask, row(l));
            }
            for (t, &x) in transpose16(r).iter().enumerate().take(kt) {
                let b = _mm512_set1_ps(*bp.add(p + t));
                if p + t < k8 {
                    part[t % 8] = _mm512_fmadd_ps(x, b, part[t % 8]);
                } else {
                    let acc = *s.get_or_insert_with(|| combine(&part));
                    s = Some(_mm512_fmadd_ps(x, b, acc));
                }
            }
        }
        p += kt;
    }
    s.unwrap_or_else(|| combine(&part))
}

/// The epilogue of 16 rows from row `i` (`live` of them written).
#[inline(always)]
unsafe fn store<const N: usize>(g: &Geom, i: usize, live: usize, acc: &[__m512; N]) {
    let lmask = ((1u32 << live) - 1) as __mmask16;
    let idx = _mm512_mullo_epi32(
        _mm512_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15),
        _mm512_set1_epi32(g.ldc as i32),
    );
    for (j, &x) in acc.iter().enumerate() {
        let base = g.cp.add(i * g.ldc + j);
        let mut y = match g.init {
            Init::Zero => x,
            Init::Accumulate => {
                let old = _mm512_mask_i32gather_ps::<4>(_mm512_setzero_ps(), lmask, idx, base);
                _mm512_add_ps(old, x)
            }
            Init::Bias(bias) => _mm512_add_ps(_mm512_set1_ps(bias[j]), x),
        };
        if g.relu {
            y = _mm512_max_ps(y, _mm512_setzero_ps());
        }
        if g.ldc == 1 {
            _mm512_mask_storeu_ps(base, lmask, y);
        } else {
            _mm512_mask_i32scatter_ps::<4>(base, lmask, idx, y);
        }
    }
}

/// `acc[j] += x · brow[j]` for every output column j.
#[inline(always)]
unsafe fn fma_cols<const N: usize>(acc: &mut [__m512; N], x: __m512, brow: *const f32) {
    for (j, s) in acc.iter_mut().enumerate() {
        *s = _mm512_fmadd_ps(x, _mm512_set1_ps(*brow.add(j)), *s);
    }
}

/// `dst[cols, rows] = srcᵀ` for `src [rows, cols]`, both multiples of 16,
/// in 16 × 16 register blocks (an exact copy, as the scalar transpose).
///
/// # Safety
/// The CPU must have AVX-512F; `src` and `dst` must hold `rows · cols` floats.
#[target_feature(enable = "avx512f")]
pub unsafe fn transpose_blocks(src: &[f32], rows: usize, cols: usize, dst: &mut [f32]) {
    debug_assert!(rows.is_multiple_of(16) && cols.is_multiple_of(16));
    debug_assert!(src.len() >= rows * cols && dst.len() >= rows * cols);
    let (sp, dp) = (src.as_ptr(), dst.as_mut_ptr());
    for r0 in (0..rows).step_by(16) {
        for c0 in (0..cols).step_by(16) {
            let r: [__m512; 16] =
                std::array::from_fn(|l| _mm512_loadu_ps(sp.add((r0 + l) * cols + c0)));
            for (t, &x) in transpose16(r).iter().enumerate() {
                _mm512_storeu_ps(dp.add((c0 + t) * rows + r0), x);
            }
        }
    }
}

/// The 16 × 16 transpose of rows `r` (vector `t` of the result is lane `t`
/// of every row).
#[inline(always)]
unsafe fn transpose16(r: [__m512; 16]) -> [__m512; 16] {
    let mut t = [_mm512_setzero_ps(); 16];
    for i in 0..8 {
        t[2 * i] = _mm512_unpacklo_ps(r[2 * i], r[2 * i + 1]);
        t[2 * i + 1] = _mm512_unpackhi_ps(r[2 * i], r[2 * i + 1]);
    }
    let mut u = [_mm512_setzero_ps(); 16];
    for q in 0..4 {
        let (x0, x1, x2, x3) = (t[4 * q], t[4 * q + 1], t[4 * q + 2], t[4 * q + 3]);
        let pd = _mm512_castps_pd;
        u[4 * q] = _mm512_castpd_ps(_mm512_unpacklo_pd(pd(x0), pd(x2)));
        u[4 * q + 1] = _mm512_castpd_ps(_mm512_unpackhi_pd(pd(x0), pd(x2)));
        u[4 * q + 2] = _mm512_castpd_ps(_mm512_unpacklo_pd(pd(x1), pd(x3)));
        u[4 * q + 3] = _mm512_castpd_ps(_mm512_unpackhi_pd(pd(x1), pd(x3)));
    }
    // Then 128-bit lanes are interleaved across groups of four rows, twice.
    let mut v = [_mm512_setzero_ps(); 16];
    for h in 0..2 {
        for s in 0..4 {
            let (x, y) = (u[8 * h + s], u[8 * h + 4 + s]);
            v[8 * h + s] = _mm512_shuffle_f32x4::<0x88>(x, y);
            v[8 * h + 4 + s] = _mm512_shuffle_f32x4::<0xdd>(x, y);
        }
    }
    let mut out = [_mm512_setzero_ps(); 16];
    for s in 0..8 {
        let (x, y) = (v[s], v[8 + s]);
        out[s] = _mm512_shuffle_f32x4::<0x88>(x, y);
        out[s + 8] = _mm512_shuffle_f32x4::<0xdd>(x, y);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dense::tests::data;

    #[test]
    fn transpose16_is_a_transpose() {
        if !std::is_x86_feature_detected!("avx512f") {
            return;
        }
        let x: Vec<f32> = (0..256).map(|i| i as f32).collect();
        let mut got = [0f32; 256];
        // SAFETY: AVX-512F detected; every load and store is of 16 floats in bounds.
        unsafe {
            let r: [__m512; 16] = std::array::from_fn(|i| _mm512_loadu_ps(x.as_ptr().add(16 * i)));
            for (t, v) in transpose16(r).iter().enumerate() {
                _mm512_storeu_ps(got.as_mut_ptr().add(16 * t), *v);
            }
        }
        for t in 0..16 {
            for l in 0..16 {
                assert_eq!(got[16 * t + l], x[16 * l + t], "column {t}, row {l}");
            }
        }
    }

    /// Bit for bit the AVX2+FMA body of `dense` (the reference every path
    /// matches), for narrow shapes with row tails, k tails (including k mod 8
    /// for the dot-product order), row strides wider than k, B row strides
    /// of 1 and wider, and every epilogue.
    #[test]
    fn bit_identical_to_the_avx2_body() {
        if !std::is_x86_feature_detected!("avx512f") {
            return;
        }
        for &(m, n, k, rs, ldb) in &[
            (64, 1, 64, 64, 1),
            (64, 1, 64, 64, 3),
            (64, 4, 64, 64, 4),
            (37, 1, 64, 64, 1),
            (5, 3, 20, 23, 5),
            (17, 2, 1, 1, 2),
            (33, 4, 31, 40, 4),
            (130, 1, 70, 70, 1),
            (130, 1, 70, 70, 2),
            (21, 1, 13, 13, 1),
            (70, 2, 16, 16, 2),
            (3, 1, 0, 1, 1),
        ] {
            let a = data(m * rs.max(1), 1);
            let b = data(k.max(1) * ldb, 2);
            let bias = data(n, 3);
            let c0 = data(m * n, 4);
            let sa = Strided {
                data: &a,
                rs,
                cs: 1,
            };
            for init in 0..3u8 {
                for relu in [false, true] {
                    let it = [Init::Zero, Init::Accumulate, Init::Bias(&bias)][init as usize];
                    let (mut want, mut c) = (c0.clone(), c0.clone());
                    // SAFETY: AVX-512F (hence AVX2 and FMA) detected; the
                    // operands hold the shapes.
                    unsafe {
                        crate::dense::gemm_avx2(m, n, k, sa, &b, ldb, &mut want, n, it, relu);
                        gemm(m, n, k, sa, &b, ldb, &mut c, n, it, relu);
                    }
                    for (e, (x, y)) in c.iter().zip(&want).enumerate() {
                        assert_eq!(
                            x.to_bits(),
                            y.to_bits(),
                            "{m}x{n}x{k} ldb {ldb} init {init} relu {relu} [{e}]"
                        );
                    }
                }
            }
        }
    }
}
