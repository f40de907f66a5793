//! AVX2+FMA kernel for the narrow products of the fused SAC path (docs/MODEL.md §7)
//! on CPUs without AVX-512: `C[m, n] = A[m, k] · B[k, n]` with 2 ≤ n ≤ 4
//! output columns and row-major A, i.e. the actor's `[mean | log σ]` head
//! (n = 4) and the action columns of the critics' input gradient in the
//! actor's loss (n = 2). The column tiles of [`crate::dense256`] use 4 of 8
//! lanes there and keep only 6 FMA chains going (latency-bound, ≈ 1 µs for
//! 64 × 4 × 64), and the AVX2 body of [`crate::dense`] takes n < 4 as
//! scalar chains (≈ 1.5 µs for 37 × 2 × 64).
//!
//! As in [`crate::narrow512`], rows go in the lanes: 8 rows × 8 k of A are
//! loaded and transposed in registers, so vector `t` holds column `k₀ + t`
//! of 8 rows, and each output column's accumulator takes one FMA per k with
//! a broadcast element of B; two 8-row blocks go side by side so that
//! 2·n chains overlap. Every output element is one FMA chain over k in index
//! order from zero, then the same epilogue (`bias + acc`, `c + acc`, ReLU as
//! `max(x, 0)`) as every other path of [`crate::dense::gemm`]: bit-identical
//! to them (tested). (One column, n = 1, keeps [`crate::vec256::dot_col`],
//! whose sums are eight partial chains.)

#![cfg(target_arch = "x86_64")]

use crate::dense::{Init, Strided};
use crate::dense256::tail_mask;
use crate::dense512::Geom;
use crate::vec256::transpose8;
use std::arch::x86_64::*;

/// Output widths this kernel takes.
pub const N_RANGE: std::ops::RangeInclusive<usize> = 2..=4;

/// `C (=|+=) A·B` (+ bias, ReLU) for `n` in [`N_RANGE`] and `a.cs == 1`, as
/// in [`crate::dense::gemm`].
///
/// # Safety
/// The CPU must have AVX2 and FMA, and the operands must hold the elements
/// the shapes and strides address (`crate::dense::gemm` asserts both bounds).
#[target_feature(enable = "avx2,fma")]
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
    debug_assert!(N_RANGE.contains(&n) && a.cs == 1);
    let g = Geom::new(k, a, b, ldb, c, ldc, init, relu);
    match n {
        2 => rows::<2>(&g, m),
        3 => rows::<3>(&g, m),
        _ => rows::<4>(&g, m),
    }
}

/// All rows: pairs of 8-row blocks, the last pair or single block partial.
#[inline(always)]
unsafe fn rows<const N: usize>(g: &Geom, m: usize) {
    let mut i = 0;
    while i + 16 <= m {
        blocks::<N, 2>(g, i, [8, 8]);
        i += 16;
    }
    match m - i {
        0 => {}
        r @ 9.. => blocks::<N, 2>(g, i, [8, r - 8]),
        r => blocks::<N, 1>(g, i, [r]),
    }
}

/// R blocks of 8 rows from row `i` (`live[q]` rows of block q), accumulated
/// over k, then the epilogue.
#[inline(always)]
unsafe fn blocks<const N: usize, const R: usize>(g: &Geom, i: usize, live: [usize; R]) {
    let ap = g.a.data.as_ptr();
    let mut acc = [[_mm256_setzero_ps(); N]; R];
    let mut t = [[_mm256_setzero_ps(); 8]; R];
    let mut p = 0;
    while p < g.k {
        let kt = (g.k - p).min(8);
        for q in 0..R {
            let row = |l: usize| ap.add((i + 8 * q + l) * g.a.rs + p);
            let mut r = [_mm256_setzero_ps(); 8];
            if live[q] == 8 && kt == 8 {
                for (l, v) in r.iter_mut().enumerate() {
                    *v = _mm256_loadu_ps(row(l));
                }
            } else {
                let km = tail_mask(kt);
                for (l, v) in r.iter_mut().enumerate().take(live[q]) {
                    *v = _mm256_maskload_ps(row(l), km);
                }
            }
            t[q] = transpose8(r);
        }
        if kt == 8 {
            for s in 0..8 {
                fma_cols(&mut acc, &t, s, g.bp.add((p + s) * g.ldb));
            }
        } else {
            for s in 0..kt {
                fma_cols(&mut acc, &t, s, g.bp.add((p + s) * g.ldb));
            }
        }
        p += kt;
    }
    for q in 0..R {
        store(g, i + 8 * q, live[q], &acc[q]);
    }
}

/// `acc[q][j] += t[q][s] · brow[j]` for every block q and output column j
/// (j outermost: one broadcast of B serves every block).
#[inline(always)]
#[allow(clippy::needless_range_loop)]
unsafe fn fma_cols<const N: usize, const R: usize>(
    acc: &mut [[__m256; N]; R],
    t: &[[__m256; 8]; R],
    s: usize,
    brow: *const f32,
) {
    for j in 0..N {
        let b = _mm256_set1_ps(*brow.add(j));
        for q in 0..R {
            acc[q][j] = _mm256_fmadd_ps(t[q][s], b, acc[q][j]);
        }
    }
}

/// The epilogue of 8 rows from row `i` (`live` of them written).
#[inline(always)]
unsafe fn store<const N: usize>(g: &Geom, i: usize, live: usize, acc: &[__m256; N]) {
    let mut out = [[0f32; 8]; N];
    for (j, (&x, o)) in acc.iter().zip(out.iter_mut()).enumerate() {
        let mut y = match g.init {
            Init::Zero => x,
            Init::Accumulate => {
                let mut old = [0f32; 8];
                for (l, v) in old.iter_mut().enumerate().take(live) {
                    *v = *g.cp.add((i + l) * g.ldc + j);
                }
                _mm256_add_ps(_mm256_loadu_ps(old.as_ptr()), x)
            }
            Init::Bias(bias) => _mm256_add_ps(_mm256_set1_ps(bias[j]), x),
        };
        if g.relu {
            y = _mm256_max_ps(y, _mm256_setzero_ps());
        }
        _mm256_storeu_ps(o.as_mut_ptr(), y);
    }
    for l in 0..live {
        let crow = g.cp.add((i + l) * g.ldc);
        for (j, o) in out.iter().enumerate() {
            *crow.add(j) = o[l];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dense::tests::data;

    /// Bit for bit the AVX2+FMA body of `dense` (which every path matches),
    /// for n = 2, 3, 4 with row tails (one block, a pair, a partial second
    /// block), k tails and k = 0, row strides wider than k, B row strides
    /// wider than n (the actor's loss reads 2 of 14 columns), every epilogue.
    #[test]
    fn bit_identical_to_the_avx2_body() {
        if !crate::dense256::available() {
            return;
        }
        for &(m, n, k, rs, ldb) in &[
            (64, 4, 64, 64, 4),
            (37, 2, 64, 64, 14),
            (47, 2, 64, 64, 2),
            (5, 3, 20, 23, 5),
            (17, 2, 1, 1, 2),
            (33, 4, 31, 40, 4),
            (70, 2, 16, 16, 2),
            (8, 3, 9, 9, 3),
            (16, 4, 7, 7, 6),
            (24, 2, 8, 8, 2),
            (1, 4, 64, 64, 4),
            (3, 2, 0, 1, 2),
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
                    // SAFETY: AVX2 and FMA detected; the operands hold the shapes.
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

    /// Rows beyond m and columns beyond n of C are left alone (ldc > n),
    /// for each width this kernel takes (the tile kernels' shared check).
    #[test]
    fn leaves_the_rest_of_c_alone() {
        if !crate::dense256::available() {
            return;
        }
        // SAFETY: AVX2 and FMA detected; A is row-major and n in N_RANGE.
        unsafe { crate::tile_tests::leaves_the_padding_alone(gemm, &[2, 3, 4]) };
    }
}
