//! The AVX2+FMA products of the fused SAC path (docs/MODEL.md §7) that are
//! not register tiles: a critic's last layer as one-column dot products
//! (`dot_col`, the `n == 1` case of [`crate::dense::gemm`]) and the 8 × 8
//! register transpose (`transpose8`, `transpose_blocks`) that
//! [`crate::narrow256`] and [`crate::elementwise::transpose`] build on. The
//! tiles themselves are [`crate::dense256`]; the summation order stated at
//! each function is the scalar body's, so all paths give the same bits
//! (tested in `dense256_tests`).

#![cfg(target_arch = "x86_64")]

use crate::dense::{Init, Strided};
use std::arch::x86_64::*;

/// `C[m, 1] (=|+=) A[m, k] · b[k]` (+ bias, ReLU) for a row-major A and a
/// contiguous b (`n == 1`, `a.cs == 1`, `ldb == 1`: a critic's last layer),
/// summed as the scalar body of [`crate::dense`] sums such dot products:
/// eight partial chains over `k ≡ q (mod 8)` (the eight lanes of one
/// accumulator) up to the last multiple of 8, added pairwise
/// `((p0 + p1) + (p2 + p3)) + ((p4 + p5) + (p6 + p7))` (two horizontal adds
/// over four rows at once), then the remaining `k mod 8` terms chained on
/// in order. Four rows go side by side (four independent chains).
///
/// # Safety
/// As [`crate::dense256::gemm`], with `n == 1`, `a.cs == 1` and `ldb == 1`.
#[target_feature(enable = "avx2,fma")]
#[allow(clippy::too_many_arguments)]
pub unsafe fn dot_col(
    m: usize,
    k: usize,
    a: Strided,
    b: &[f32],
    c: &mut [f32],
    ldc: usize,
    init: Init,
    relu: bool,
) {
    debug_assert!(a.cs == 1);
    let (ap, bp, cp) = (a.data.as_ptr(), b.as_ptr(), c.as_mut_ptr());
    let k8 = k - k % 8;
    let finish = |r: usize, mut s: f32| {
        let row = ap.add(r * a.rs);
        for p in k8..k {
            s = (*row.add(p)).mul_add(*bp.add(p), s);
        }
        let out = cp.add(r * ldc);
        let y = match init {
            Init::Zero => s,
            Init::Accumulate => *out + s,
            Init::Bias(bias) => bias[0] + s,
        };
        *out = if relu { y.max(0.0) } else { y };
    };
    let mut i = 0;
    while i + 4 <= m {
        let rows: [*const f32; 4] = std::array::from_fn(|q| ap.add((i + q) * a.rs));
        let mut acc = [_mm256_setzero_ps(); 4];
        let mut p = 0;
        while p < k8 {
            let bv = _mm256_loadu_ps(bp.add(p));
            for q in 0..4 {
                acc[q] = _mm256_fmadd_ps(_mm256_loadu_ps(rows[q].add(p)), bv, acc[q]);
            }
            p += 8;
        }
        // Lane pairs (q0+q1, q2+q3 | q4+q5, q6+q7) of rows 0, 1 and 2, 3, then
        // the pairs of pairs, then the two 128-bit halves: the rows' sums.
        let h01 = _mm256_hadd_ps(acc[0], acc[1]);
        let h23 = _mm256_hadd_ps(acc[2], acc[3]);
        let h = _mm256_hadd_ps(h01, h23);
        let sums = _mm_add_ps(_mm256_castps256_ps128(h), _mm256_extractf128_ps::<1>(h));
        let mut out = [0f32; 4];
        _mm_storeu_ps(out.as_mut_ptr(), sums);
        for (q, &sq) in out.iter().enumerate() {
            finish(i + q, sq);
        }
        i += 4;
    }
    while i < m {
        let row = ap.add(i * a.rs);
        let mut acc = _mm256_setzero_ps();
        let mut p = 0;
        while p < k8 {
            acc = _mm256_fmadd_ps(_mm256_loadu_ps(row.add(p)), _mm256_loadu_ps(bp.add(p)), acc);
            p += 8;
        }
        let h = _mm256_hadd_ps(acc, acc);
        let h = _mm256_hadd_ps(h, h);
        let s = _mm_add_ss(_mm256_castps256_ps128(h), _mm256_extractf128_ps::<1>(h));
        finish(i, _mm_cvtss_f32(s));
        i += 1;
    }
}

/// `dst[cols, rows] = srcᵀ` for `src [rows, cols]`, both multiples of 8,
/// in 8 × 8 register blocks (an exact copy, as the scalar transpose).
///
/// # Safety
/// The CPU must have AVX2; `src` and `dst` must hold `rows · cols` floats.
#[target_feature(enable = "avx2,fma")]
pub unsafe fn transpose_blocks(src: &[f32], rows: usize, cols: usize, dst: &mut [f32]) {
    debug_assert!(rows.is_multiple_of(8) && cols.is_multiple_of(8));
    debug_assert!(src.len() >= rows * cols && dst.len() >= rows * cols);
    let (sp, dp) = (src.as_ptr(), dst.as_mut_ptr());
    for r0 in (0..rows).step_by(8) {
        for c0 in (0..cols).step_by(8) {
            let r: [__m256; 8] =
                std::array::from_fn(|l| _mm256_loadu_ps(sp.add((r0 + l) * cols + c0)));
            for (t, &x) in transpose8(r).iter().enumerate() {
                _mm256_storeu_ps(dp.add((c0 + t) * rows + r0), x);
            }
        }
    }
}

/// The 8 × 8 transpose of rows `r` (vector `t` of the result is lane `t` of
/// every row).
#[inline(always)]
pub(crate) unsafe fn transpose8(r: [__m256; 8]) -> [__m256; 8] {
    // Pairs of rows interleaved, then pairs of pairs, then the 128-bit
    // halves.
    let t: [__m256; 8] = std::array::from_fn(|i| {
        let (x, y) = (r[i / 2 * 2], r[i / 2 * 2 + 1]);
        if i % 2 == 0 {
            _mm256_unpacklo_ps(x, y)
        } else {
            _mm256_unpackhi_ps(x, y)
        }
    });
    let u: [__m256; 8] = std::array::from_fn(|i| {
        let g = i / 4 * 4;
        let (x, y) = (t[g + (i % 4) / 2], t[g + 2 + (i % 4) / 2]);
        if i % 2 == 0 {
            _mm256_shuffle_ps::<0x44>(x, y)
        } else {
            _mm256_shuffle_ps::<0xEE>(x, y)
        }
    });
    // u[0..4] hold columns (0, 4), (1, 5), (2, 6), (3, 7) of rows 0–3 in
    // their halves, u[4..8] the same of rows 4–7.
    let mut out = [_mm256_setzero_ps(); 8];
    for q in 0..4 {
        out[q] = _mm256_permute2f128_ps::<0x20>(u[q], u[4 + q]);
        out[4 + q] = _mm256_permute2f128_ps::<0x31>(u[q], u[4 + q]);
    }
    out
}
