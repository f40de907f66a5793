//! Tests of [`crate::dense`] and [`crate::elementwise`]: every product path
//! against a naive f64 reference and the FMA chain, and the passes over
//! activations against their plain forms.

use super::*;

fn naive(m: usize, n: usize, k: usize, a: &[f32], b: &[f32]) -> Vec<f64> {
    let mut c = vec![0f64; m * n];
    for i in 0..m {
        for j in 0..n {
            for p in 0..k {
                c[i * n + j] += a[i * k + p] as f64 * b[p * n + j] as f64;
            }
        }
    }
    c
}

/// A `[m, k]` operand read row-major from `a`, and the same operand read
/// through strides from its transpose `at` (shared with `dense512`).
pub(crate) fn both_layouts<'a>(
    a: &'a [f32],
    at: &'a [f32],
    m: usize,
    k: usize,
) -> [Strided<'a>; 2] {
    [
        Strided {
            data: a,
            rs: k,
            cs: 1,
        },
        Strided {
            data: at,
            rs: 1,
            cs: m,
        },
    ]
}

/// Deterministic test values in [−1, 1) (shared with `dense512`'s tests).
pub(crate) fn data(len: usize, seed: u32) -> Vec<f32> {
    (0..len)
        .map(|i| (((i as u32).wrapping_mul(2654435761) ^ seed) % 1000) as f32 / 500.0 - 1.0)
        .collect()
}

/// The fused ReLU backward + column sums equals the two calls bit for
/// bit (masks from positive, zero, negative and NaN h; signed zeros in
/// d), on the fused widths and on a fallback width.
#[test]
fn relu_backward_col_sums_equals_the_two_calls() {
    for (m, n) in [
        (64, 64),
        (37, 64),
        (1, 8),
        (0, 16),
        (9, 24),
        (5, 12),
        (3, 72),
    ] {
        let mut h = data(m * n, 31);
        for (i, x) in h.iter_mut().enumerate() {
            match i % 7 {
                0 => *x = 0.0,
                1 => *x = -0.0,
                2 => *x = f32::NAN,
                _ => {}
            }
        }
        let mut d = data(m * n, 32);
        for (i, x) in d.iter_mut().enumerate() {
            if i % 11 == 0 {
                *x = -0.0;
            }
        }
        let (mut d1, mut s1) = (d.clone(), vec![9f32; n]);
        relu_backward(&h, &mut d1);
        col_sums(&d1, m, n, &mut s1);
        let (mut d2, mut s2) = (d.clone(), vec![9f32; n]);
        relu_backward_col_sums(&h, &mut d2, m, n, &mut s2);
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&d1), bits(&d2), "d {m}x{n}");
        assert_eq!(bits(&s1), bits(&s2), "sums {m}x{n}");
    }
}

/// Through the dispatch (the AVX2 tiles here, or the dense path that
/// ignores the lists elsewhere): the same bits as the dense product.
#[test]
fn gemm_sparse_equals_the_fma_chain() {
    // SAFETY: `gemm_sparse` is safe; the helper takes unsafe kernels too.
    unsafe { crate::tile_tests::sparse_equals_the_fma_chain(gemm_sparse) };
}

/// Empty products are no-ops, with or without lists, as for `gemm`.
#[test]
fn gemm_sparse_of_nothing_is_a_no_op() {
    let (a, b) = (data(64, 1), data(64, 2));
    let sa = Strided {
        data: &a,
        rs: 8,
        cs: 1,
    };
    let mut c = vec![5f32; 64];
    for (m, n) in [(0, 8), (8, 0), (0, 0)] {
        gemm_sparse(
            m,
            n,
            8,
            sa,
            &b,
            8,
            &mut c,
            8,
            Init::Zero,
            false,
            Some(&[]),
            Some(&[1]),
        );
    }
    assert!(c.iter().all(|&x| x == 5.0));
}

/// `live_cols` lists the columns holding anything but ±0, NaN included.
#[test]
fn live_cols_lists_the_columns_that_are_not_all_zero() {
    let (rows, n) = (5, 70);
    let mut h = vec![0f32; rows * n];
    for j in 0..n {
        let r = j % rows;
        h[r * n + j] = match j % 6 {
            0 => 1.5,
            1 => -0.0,
            2 => f32::NAN,
            3 => 0.0,
            4 => 1e-45,
            _ => -2.0,
        };
    }
    let mut live = vec![u32::MAX; n];
    let t = live_cols(&h, rows, n, &mut live);
    let want: Vec<u32> = (0..n as u32).filter(|j| j % 6 != 1 && j % 6 != 3).collect();
    assert_eq!(&live[..t], &want[..]);
    assert_eq!(live_cols(&h, 0, n, &mut live), 0);
}

/// A product over a range of B's columns (a narrower product, which may
/// take another kernel) gives exactly those columns of the full product:
/// every path sums one element as one chain over k in index order. The
/// actor's update takes only the action columns of a critic's input
/// gradient this way.
#[test]
fn column_range_of_a_product_is_the_narrower_product() {
    for &(m, n, k, lo, hi) in &[
        (64, 14, 64, 12, 14),
        (37, 13, 64, 11, 13),
        (64, 14, 64, 8, 13),
        (9, 20, 5, 3, 4),
    ] {
        let a = data(m * k, 7);
        let b = data(k * n, 8);
        let sa = Strided {
            data: &a,
            rs: k,
            cs: 1,
        };
        let mut full = vec![0f32; m * n];
        gemm(m, n, k, sa, &b, n, &mut full, n, Init::Zero, false);
        let mut part = vec![f32::NAN; m * n];
        gemm(
            m,
            hi - lo,
            k,
            sa,
            &b[lo..],
            n,
            &mut part[lo..],
            n,
            Init::Zero,
            false,
        );
        for r in 0..m {
            for j in lo..hi {
                assert_eq!(
                    part[r * n + j].to_bits(),
                    full[r * n + j].to_bits(),
                    "{m}x{n}x{k} [{r}, {j}]"
                );
            }
        }
    }
}

/// `transpose` (16 × 16 register blocks on AVX-512, scalar otherwise)
/// moves every element to its transposed place, for block and non-block sizes.
#[test]
fn transpose_moves_every_element() {
    for (rows, cols) in [
        (64, 64),
        (48, 32),
        (8, 24),
        (24, 8),
        (64, 14),
        (1, 64),
        (5, 3),
    ] {
        let src = data(rows * cols, 9);
        let mut dst = vec![f32::NAN; rows * cols];
        transpose(&src, rows, cols, &mut dst);
        for r in 0..rows {
            for c in 0..cols {
                assert_eq!(dst[c * rows + r].to_bits(), src[r * cols + c].to_bits());
            }
        }
    }
}

#[test]
fn gemm_matches_naive_all_shapes() {
    for &(m, n, k) in &[
        (1, 1, 1),
        (5, 17, 3),
        (64, 64, 64),
        (7, 33, 14),
        (64, 4, 64),
        (3, 1, 64),
    ] {
        let a = data(m * k, 1);
        let b = data(k * n, 2);
        let want = naive(m, n, k, &a, &b);
        let mut c = vec![0f32; m * n];
        let mut at = vec![0f32; m * k];
        transpose(&a, m, k, &mut at);
        let [sa, sat] = both_layouts(&a, &at, m, k);
        gemm(m, n, k, sa, &b, n, &mut c, n, Init::Zero, false);
        for (x, y) in c.iter().zip(&want) {
            assert!((*x as f64 - y).abs() < 1e-4, "{m}x{n}x{k}: {x} vs {y}");
        }
        // Transposed A through strides, bias + ReLU epilogue.
        let bias = data(n, 3);
        gemm(m, n, k, sat, &b, n, &mut c, n, Init::Bias(&bias), true);
        for (idx, (x, y)) in c.iter().zip(&want).enumerate() {
            let e = (y + bias[idx % n] as f64).max(0.0);
            assert!((*x as f64 - e).abs() < 1e-4);
        }
    }
}

#[test]
fn relu_mask_and_col_sums() {
    let h = [1.0, 0.0, -2.0, 3.0];
    let mut d = [5.0, 5.0, 5.0, 5.0];
    relu_backward(&h, &mut d);
    assert_eq!(d, [5.0, 0.0, 0.0, 5.0]);
    let mut s = [0.0; 2];
    col_sums(&[1.0, 2.0, 3.0, 4.0], 2, 2, &mut s);
    assert_eq!(s, [4.0, 6.0]);
}
