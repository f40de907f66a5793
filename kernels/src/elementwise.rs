//! The passes over layer activations beside the products of [`crate::dense`]
//! (docs/MODEL.md §7's backward pass): the branch-free ReLU backward mask (also over
//! selected rows, and fused with the column sums that give bias gradients),
//! the column sums themselves and the weight transposes. Each is one plain
//! body compiled for AVX-512, AVX2 and the baseline and chosen at run time,
//! elementwise or summed in row order, so every CPU gives the same bits.

/// Run `$body(args)` compiled for AVX-512 where the CPU has it, else for
/// AVX2 + FMA, else for the baseline: the same plain body three times, so
/// the same operations and bits on every CPU. `$body` must be
/// `#[inline(always)]` to take the wrapper's target features.
macro_rules! multiversioned {
    ($body:ident($($a:ident: $t:ty),* $(,)?)) => {{
        #[cfg(target_arch = "x86_64")]
        {
            #[target_feature(enable = "avx512f")]
            unsafe fn avx512($($a: $t),*) {
                $body($($a),*)
            }
            #[target_feature(enable = "avx2,fma")]
            unsafe fn avx2($($a: $t),*) {
                $body($($a),*)
            }
            if crate::dense512::available() {
                // SAFETY: AVX-512F detected.
                return unsafe { avx512($($a),*) };
            }
            if crate::dense256::available() {
                // SAFETY: AVX2 and FMA detected.
                return unsafe { avx2($($a),*) };
            }
        }
        $body($($a),*)
    }};
}

/// `d[i] *= (h[i] > 0)`: the ReLU backward mask, branch-free.
pub fn relu_backward(h: &[f32], d: &mut [f32]) {
    assert_eq!(h.len(), d.len());
    multiversioned!(relu_backward_body(h: &[f32], d: &mut [f32]))
}

/// [`relu_backward`] of the rows of an `m × n` row-major `d` by rows
/// `rows_of_h` of `h` (row `t` of `d` by row `rows_of_h[t]` of `h`): the
/// ReLU mask of a backward pass over a selection of a forward pass's rows,
/// with the same operations as on the selected rows gathered first.
pub fn relu_backward_rows(h: &[f32], rows_of_h: &[usize], n: usize, d: &mut [f32]) {
    assert!(d.len() >= rows_of_h.len() * n);
    assert!(
        rows_of_h.iter().all(|&r| (r + 1) * n <= h.len()),
        "a row outside h"
    );
    multiversioned!(relu_backward_rows_body(
        h: &[f32],
        rows_of_h: &[usize],
        n: usize,
        d: &mut [f32],
    ))
}

#[inline(always)]
fn relu_backward_rows_body(h: &[f32], rows_of_h: &[usize], n: usize, d: &mut [f32]) {
    for (dr, &r) in d.chunks_exact_mut(n).zip(rows_of_h) {
        relu_backward_body(&h[r * n..(r + 1) * n], dr);
    }
}

#[inline(always)]
fn relu_backward_body(h: &[f32], d: &mut [f32]) {
    for (dv, hv) in d.iter_mut().zip(h) {
        *dv *= ((*hv > 0.0) as u32) as f32;
    }
}

/// [`relu_backward`] of an `m × n` row-major `d` by `h`, then its
/// [`col_sums`] into `sums` (the bias gradient of the layer below), in one
/// pass over `d` where the widths allow (AVX2 without AVX-512, n a multiple
/// of 8 up to 64: the column sums stay in registers). The same operations
/// in the same order as the two calls, so the same bits (tested).
pub fn relu_backward_col_sums(h: &[f32], d: &mut [f32], m: usize, n: usize, sums: &mut [f32]) {
    assert!(h.len() >= m * n && d.len() >= m * n && sums.len() >= n);
    #[cfg(target_arch = "x86_64")]
    if n.is_multiple_of(8)
        && (8..=64).contains(&n)
        && !crate::dense512::available()
        && crate::dense256::available()
    {
        // SAFETY: AVX2 and FMA detected; lengths asserted above.
        unsafe {
            match n / 8 {
                1 => relu_col_sums_avx2::<1>(h, d, m, sums),
                2 => relu_col_sums_avx2::<2>(h, d, m, sums),
                3 => relu_col_sums_avx2::<3>(h, d, m, sums),
                4 => relu_col_sums_avx2::<4>(h, d, m, sums),
                5 => relu_col_sums_avx2::<5>(h, d, m, sums),
                6 => relu_col_sums_avx2::<6>(h, d, m, sums),
                7 => relu_col_sums_avx2::<7>(h, d, m, sums),
                _ => relu_col_sums_avx2::<8>(h, d, m, sums),
            }
        }
        return;
    }
    relu_backward(&h[..m * n], &mut d[..m * n]);
    col_sums(d, m, n, sums);
}

/// [`relu_backward_col_sums`] for `n = 8·NV`: row by row, `d ← d · (h > 0)`
/// (the mask as 1.0 or 0.0, as `relu_backward_body`) and `sums += d` from
/// +0 in row order (as `col_sums_body`).
///
/// # Safety
/// AVX2 and FMA; `h`, `d` hold `m · 8·NV` floats and `sums` 8·NV.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn relu_col_sums_avx2<const NV: usize>(
    h: &[f32],
    d: &mut [f32],
    m: usize,
    sums: &mut [f32],
) {
    use std::arch::x86_64::*;
    let (zero, one) = (_mm256_setzero_ps(), _mm256_set1_ps(1.0));
    let (hp, dp) = (h.as_ptr(), d.as_mut_ptr());
    let mut acc = [zero; NV];
    for r in 0..m {
        for (v, s) in acc.iter_mut().enumerate() {
            let o = (r * NV + v) * 8;
            let mask = _mm256_and_ps(
                _mm256_cmp_ps::<_CMP_GT_OQ>(_mm256_loadu_ps(hp.add(o)), zero),
                one,
            );
            let y = _mm256_mul_ps(_mm256_loadu_ps(dp.add(o)), mask);
            _mm256_storeu_ps(dp.add(o), y);
            *s = _mm256_add_ps(*s, y);
        }
    }
    for (v, s) in acc.iter().enumerate() {
        _mm256_storeu_ps(sums.as_mut_ptr().add(8 * v), *s);
    }
}

/// `out[j] = Σ_r y[r * n + j]` for an `m × n` row-major block (bias gradient).
pub fn col_sums(y: &[f32], m: usize, n: usize, out: &mut [f32]) {
    assert!(y.len() >= m * n && out.len() >= n);
    multiversioned!(col_sums_body(y: &[f32], m: usize, n: usize, out: &mut [f32]))
}

/// Vectorised across columns by the wide builds; each column is still
/// summed over rows in order, so every build gives the same sums.
#[inline(always)]
fn col_sums_body(y: &[f32], m: usize, n: usize, out: &mut [f32]) {
    out[..n].fill(0.0);
    for r in 0..m {
        for (o, v) in out[..n].iter_mut().zip(&y[r * n..r * n + n]) {
            *o += *v;
        }
    }
}

/// `dst[in, out] = srcᵀ` for `src [out, in]` (refresh of transposed weights).
pub fn transpose(src: &[f32], rows: usize, cols: usize, dst: &mut [f32]) {
    assert!(src.len() >= rows * cols && dst.len() >= rows * cols);
    #[cfg(target_arch = "x86_64")]
    if rows.is_multiple_of(16) && cols.is_multiple_of(16) && crate::dense512::available() {
        // SAFETY: AVX-512F detected; sizes asserted above.
        return unsafe { crate::narrow512::transpose_blocks(src, rows, cols, dst) };
    }
    #[cfg(target_arch = "x86_64")]
    if rows.is_multiple_of(8) && cols.is_multiple_of(8) && crate::dense256::available() {
        // SAFETY: AVX2 detected; sizes asserted above.
        return unsafe { crate::vec256::transpose_blocks(src, rows, cols, dst) };
    }
    for r in 0..rows {
        for c in 0..cols {
            dst[c * rows + r] = src[r * cols + c];
        }
    }
}
