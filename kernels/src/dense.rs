//! Dense (fully connected) layer kernels for the fused SAC path (SPEC §7):
//! a small register-tiled GEMM with a bias + ReLU epilogue, the branch-free
//! ReLU backward mask and the column sums that give bias gradients.
//!
//! Every product in the update is one call of [`gemm`]:
//! forward `Y = X·Wᵀ + b` reads the transposed weights `Wt [in, out]`,
//! input gradient `dX = dY·W` reads `W [out, in]`, weight gradient
//! `dW = dYᵀ·X` reads `dY` transposed through strides. A plain scalar body
//! is the reference; the AVX2+FMA variant is the same body compiled with the
//! features enabled and is chosen at run time (`is_x86_feature_detected!`).
//! On CPUs with AVX-512F, products with n ≥ 4 take the AVX-512 tiles of
//! [`crate::dense512`]; on CPUs with AVX2+FMA only, the AVX2 tiles of
//! [`crate::dense256`] (n ≥ 4) and its one-column dot product (n = 1); all
//! are bit-identical to the AVX2+FMA body. Elsewhere (no AVX2, or not
//! x86-64), with the default feature `faer`, they go through faer's
//! sequential matmul; the remaining narrow outputs keep the body.
//! [`gemm_sparse`] is `gemm` told which rows and steps of A are all ±0 (the
//! dead ReLU units of a piece, found by [`live_cols`]), which the AVX2
//! tiles then leave out, with the same result.

/// How the output block starts before the products are added.
#[derive(Clone, Copy)]
pub enum Init<'a> {
    /// `C = A·B`.
    Zero,
    /// `C += A·B`.
    Accumulate,
    /// `C[r, j] = bias[j] + (A·B)[r, j]`.
    Bias(&'a [f32]),
}

/// Operand description: `a[r * rs + c * cs]` is element (r, c) of A.
#[derive(Clone, Copy)]
pub struct Strided<'a> {
    pub data: &'a [f32],
    pub rs: usize,
    pub cs: usize,
}

/// `C[m, n] (=|+=) A[m, k] · B[k, n]`, optionally followed by ReLU.
///
/// `b` is row-major with row stride `ldb` (≥ n), `c` row-major with row
/// stride `ldc` (≥ n). Shapes are checked by `assert!` once per call.
#[allow(clippy::too_many_arguments)]
pub fn gemm(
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
    if m == 0 || n == 0 {
        return;
    }
    assert_operands(m, n, k, a, b, ldb, c, ldc, init);
    #[cfg(target_arch = "x86_64")]
    {
        if n <= crate::narrow512::MAX_N && a.cs == 1 && crate::dense512::available() {
            // SAFETY: AVX-512F detected; bounds asserted above.
            unsafe { crate::narrow512::gemm(m, n, k, a, b, ldb, c, ldc, init, relu) };
            return;
        }
        if n >= 4 && crate::dense512::available() {
            // SAFETY: AVX-512F detected; bounds asserted above.
            unsafe { crate::dense512::gemm(m, n, k, a, b, ldb, c, ldc, init, relu) };
            return;
        }
    }
    #[cfg(target_arch = "x86_64")]
    {
        if crate::narrow256::N_RANGE.contains(&n) && a.cs == 1 && crate::dense256::available() {
            // SAFETY: AVX2 and FMA detected; bounds asserted above.
            unsafe { crate::narrow256::gemm(m, n, k, a, b, ldb, c, ldc, init, relu) };
            return;
        }
        if n == 1 && a.cs == 1 && ldb == 1 && crate::dense256::available() {
            // SAFETY: AVX2 and FMA detected; bounds asserted above.
            unsafe { crate::dense256::dot_col(m, k, a, b, c, ldc, init, relu) };
            return;
        }
        if n >= 4 && crate::dense256::available() {
            // SAFETY: AVX2 and FMA detected; bounds asserted above.
            unsafe { crate::dense256::gemm(m, n, k, a, b, ldb, c, ldc, init, relu) };
            return;
        }
    }
    #[cfg(feature = "faer")]
    {
        if n >= 4 && k > 0 {
            // SAFETY: bounds asserted above.
            unsafe { gemm_faer(m, n, k, a, b, ldb, c, ldc, init, relu) };
            return;
        }
    }
    #[cfg(target_arch = "x86_64")]
    {
        if crate::dense256::available() {
            // SAFETY: the features were detected; bounds were asserted above.
            unsafe { gemm_avx2(m, n, k, a, b, ldb, c, ldc, init, relu) };
            return;
        }
    }
    // SAFETY: bounds were asserted above.
    unsafe { gemm_body::<false>(m, n, k, a, b, ldb, c, ldc, init, relu) }
}

/// The bounds every kernel relies on: A, B, C and the bias hold the
/// elements an `m × n` product over `k` addresses (`m, n ≥ 1`).
#[allow(clippy::too_many_arguments)]
fn assert_operands(
    m: usize,
    n: usize,
    k: usize,
    a: Strided,
    b: &[f32],
    ldb: usize,
    c: &[f32],
    ldc: usize,
    init: Init,
) {
    assert!(ldb >= n && ldc >= n);
    assert!(k == 0 || b.len() >= (k - 1) * ldb + n);
    assert!(c.len() >= (m - 1) * ldc + n);
    assert!(k == 0 || a.data.len() > (m - 1) * a.rs + (k - 1) * a.cs);
    if let Init::Bias(bias) = init {
        assert!(bias.len() >= n);
    }
}

/// [`gemm`] told which rows of A and which steps along k can add nothing:
/// `ms` (ascending, < m) lists the rows of A that may hold a value other
/// than ±0, `ks` (ascending, < k) the columns of A (steps along k) that
/// may. A row left out is the epilogue of a zero sum; a step left out adds
/// `±0 · b` to each chain, which leaves a finite sum unchanged (the chains
/// start at +0, and `x + ±0 = x` for every x but −0, which a chain of
/// finite products reaches only through an underflow below 2⁻¹⁵⁰). So for
/// finite B the result is [`gemm`]'s bit for bit (tested), whichever kernel
/// takes it: the AVX2 tiles skip the work (products with n ≥ 5 on CPUs with
/// AVX2 and FMA but without AVX-512F), every other path computes it all.
/// For the dense layers of the update, where a unit dead on every row of a
/// piece makes a column of the activations and of the masked gradient
/// zero (`crate::mlp`).
#[allow(clippy::too_many_arguments)]
pub fn gemm_sparse(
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
    ms: Option<&[u32]>,
    ks: Option<&[u32]>,
) {
    if m == 0 || n == 0 {
        return;
    }
    let ascending_below = |xs: &[u32], bound: usize| {
        xs.windows(2).all(|w| w[0] < w[1]) && xs.last().is_none_or(|&x| (x as usize) < bound)
    };
    assert!(ms.is_none_or(|ms| ascending_below(ms, m)), "row list");
    assert!(ks.is_none_or(|ks| ascending_below(ks, k)), "step list");
    #[cfg(target_arch = "x86_64")]
    {
        let skip = ms.is_some() || ks.is_some();
        if skip && n >= 5 && k >= 2 && skips_dead() {
            // The bounds `gemm` asserts (the lists stay inside them).
            assert_operands(m, n, k, a, b, ldb, c, ldc, init);
            // SAFETY: AVX2 and FMA detected; bounds and lists checked above.
            unsafe { crate::dense256::gemm_sparse(m, n, k, a, b, ldb, c, ldc, init, relu, ms, ks) };
            return;
        }
    }
    gemm(m, n, k, a, b, ldb, c, ldc, init, relu)
}

/// Whether [`gemm_sparse`] leaves work out on this CPU (AVX2 and FMA
/// without AVX-512F); elsewhere its lists are not worth finding.
pub fn skips_dead() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        !crate::dense512::available() && crate::dense256::available()
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// Indices of the columns of `h [rows, n]` (row-major) that hold a value
/// other than ±0 (NaN counts), ascending, into `live`; returns their
/// number. For the row and step lists of [`gemm_sparse`].
pub fn live_cols(h: &[f32], rows: usize, n: usize, live: &mut [u32]) -> usize {
    assert!(h.len() >= rows * n && live.len() >= n);
    #[cfg(target_arch = "x86_64")]
    if n.is_multiple_of(8) && (8..=64).contains(&n) && crate::dense256::available() {
        // SAFETY: AVX2 detected; lengths asserted above.
        let bits = unsafe {
            match n / 8 {
                1 => live_mask_avx2::<1>(h, rows),
                2 => live_mask_avx2::<2>(h, rows),
                3 => live_mask_avx2::<3>(h, rows),
                4 => live_mask_avx2::<4>(h, rows),
                5 => live_mask_avx2::<5>(h, rows),
                6 => live_mask_avx2::<6>(h, rows),
                7 => live_mask_avx2::<7>(h, rows),
                _ => live_mask_avx2::<8>(h, rows),
            }
        };
        let (mut t, mut b) = (0, bits);
        while b != 0 {
            live[t] = b.trailing_zeros();
            t += 1;
            b &= b - 1;
        }
        return t;
    }
    let mut t = 0;
    for j in 0..n {
        let any = (0..rows).fold(0, |x, r| x | (h[r * n + j].to_bits() & 0x7fff_ffff));
        live[t] = j as u32;
        t += (any != 0) as usize;
    }
    t
}

/// Bit `j` set when column `j` of `h [rows, 8·NV]` holds anything but ±0:
/// the rows' bits OR-ed in NV registers, the sign cleared at the end.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn live_mask_avx2<const NV: usize>(h: &[f32], rows: usize) -> u64 {
    use std::arch::x86_64::*;
    let p = h.as_ptr() as *const __m256i;
    let mut acc = [_mm256_setzero_si256(); NV];
    for r in 0..rows {
        for (v, x) in acc.iter_mut().enumerate() {
            *x = _mm256_or_si256(*x, _mm256_loadu_si256(p.add(r * NV + v)));
        }
    }
    let abs = _mm256_set1_epi32(0x7fff_ffff);
    let zero = _mm256_setzero_si256();
    let mut bits = 0u64;
    for (v, x) in acc.iter().enumerate() {
        let z = _mm256_cmpeq_epi32(_mm256_and_si256(*x, abs), zero);
        let dead = _mm256_movemask_ps(_mm256_castsi256_ps(z)) as u32;
        bits |= ((!dead & 0xff) as u64) << (8 * v);
    }
    bits
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[allow(clippy::too_many_arguments)]
pub(crate) unsafe fn gemm_avx2(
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
    gemm_body::<true>(m, n, k, a, b, ldb, c, ldc, init, relu)
}

/// The same product through faer (feature `faer`), sequential, for comparison.
///
/// # Safety
/// The operands must hold the elements the shapes and strides address.
#[cfg(feature = "faer")]
#[allow(clippy::too_many_arguments)]
pub(crate) unsafe fn gemm_faer(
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
    use faer::{linalg::matmul::matmul, Accum, MatMut, MatRef, Par};
    let lhs = MatRef::<f32>::from_raw_parts(a.data.as_ptr(), m, k, a.rs as isize, a.cs as isize);
    let rhs = MatRef::<f32>::from_raw_parts(b.as_ptr(), k, n, ldb as isize, 1);
    let dst = MatMut::<f32>::from_raw_parts_mut(c.as_mut_ptr(), m, n, ldc as isize, 1);
    let accum = match init {
        Init::Zero => Accum::Replace,
        Init::Accumulate => Accum::Add,
        Init::Bias(bias) => {
            for r in 0..m {
                c[r * ldc..r * ldc + n].copy_from_slice(&bias[..n]);
            }
            Accum::Add
        }
    };
    let dst = MatMut::<f32>::from_raw_parts_mut(dst.as_ptr_mut(), m, n, ldc as isize, 1);
    matmul(dst, accum, lhs, rhs, 1.0f32, Par::Seq);
    if relu {
        for r in 0..m {
            for v in &mut c[r * ldc..r * ldc + n] {
                *v = v.max(0.0);
            }
        }
    }
}

/// Multiply-add, fused when `F` (the FMA build) and plain otherwise.
#[inline(always)]
fn madd<const F: bool>(a: f32, b: f32, c: f32) -> f32 {
    if F {
        a.mul_add(b, c)
    } else {
        a * b + c
    }
}

#[inline(always)]
#[allow(clippy::too_many_arguments)]
unsafe fn gemm_body<const F: bool>(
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
    let mut i = 0;
    while i + 4 <= m {
        tile_rows::<F, 4>(i, n, k, a, b, ldb, c, ldc, init, relu);
        i += 4;
    }
    while i < m {
        tile_rows::<F, 1>(i, n, k, a, b, ldb, c, ldc, init, relu);
        i += 1;
    }
}

/// Rows `i..i+MR` of C, in column blocks of 16, 8 and 4 plus a scalar tail.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
unsafe fn tile_rows<const F: bool, const MR: usize>(
    i: usize,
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
    let mut j = 0;
    while j + 16 <= n {
        block::<F, MR, 16>(i, j, k, a, b, ldb, c, ldc, init, relu);
        j += 16;
    }
    if j + 8 <= n {
        block::<F, MR, 8>(i, j, k, a, b, ldb, c, ldc, init, relu);
        j += 8;
    }
    if j + 4 <= n {
        block::<F, MR, 4>(i, j, k, a, b, ldb, c, ldc, init, relu);
        j += 4;
    }
    while j < n {
        block::<F, MR, 1>(i, j, k, a, b, ldb, c, ldc, init, relu);
        j += 1;
    }
}

/// One `MR × NR` block of C at (i, j): accumulators in registers over k.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
unsafe fn block<const F: bool, const MR: usize, const NR: usize>(
    i: usize,
    j: usize,
    k: usize,
    a: Strided,
    b: &[f32],
    ldb: usize,
    c: &mut [f32],
    ldc: usize,
    init: Init,
    relu: bool,
) {
    let ap = a.data.as_ptr();
    let bp = b.as_ptr();
    let cp = c.as_mut_ptr();
    let mut acc = [[0f32; NR]; MR];
    if NR == 1 && a.cs == 1 && ldb == 1 {
        // A column of outputs (e.g. a critic's last layer): dot products
        // along k with 8 partial sums per row, summed in a fixed order.
        for (r, accr) in acc.iter_mut().enumerate() {
            let row = ap.add((i + r) * a.rs);
            let mut part = [0f32; 8];
            let mut p = 0;
            while p + 8 <= k {
                for (q, pq) in part.iter_mut().enumerate() {
                    *pq = madd::<F>(*row.add(p + q), *bp.add(p + q + j), *pq);
                }
                p += 8;
            }
            let mut s = ((part[0] + part[1]) + (part[2] + part[3]))
                + ((part[4] + part[5]) + (part[6] + part[7]));
            while p < k {
                s = madd::<F>(*row.add(p), *bp.add(p + j), s);
                p += 1;
            }
            accr[0] = s;
        }
    } else {
        for p in 0..k {
            let brow = &*(bp.add(p * ldb + j) as *const [f32; NR]);
            for (r, accr) in acc.iter_mut().enumerate() {
                let av = *ap.add((i + r) * a.rs + p * a.cs);
                for q in 0..NR {
                    accr[q] = madd::<F>(av, brow[q], accr[q]);
                }
            }
        }
    }
    for (r, accr) in acc.iter().enumerate() {
        let crow = &mut *(cp.add((i + r) * ldc + j) as *mut [f32; NR]);
        epilogue::<NR>(crow, accr, init, j, relu);
    }
}

#[inline(always)]
fn epilogue<const NR: usize>(
    crow: &mut [f32; NR],
    acc: &[f32; NR],
    init: Init,
    j: usize,
    relu: bool,
) {
    match init {
        Init::Zero => *crow = *acc,
        Init::Accumulate => {
            for q in 0..NR {
                crow[q] += acc[q];
            }
        }
        Init::Bias(bias) => {
            for q in 0..NR {
                crow[q] = bias[j + q] + acc[q];
            }
        }
    }
    if relu {
        for v in crow.iter_mut() {
            *v = v.max(0.0);
        }
    }
}

/// `d[i] *= (h[i] > 0)`: the ReLU backward mask, branch-free.
pub fn relu_backward(h: &[f32], d: &mut [f32]) {
    assert_eq!(h.len(), d.len());
    #[cfg(target_arch = "x86_64")]
    if crate::dense512::available() {
        // SAFETY: AVX-512F detected.
        return unsafe { relu_backward_avx512(h, d) };
    }
    #[cfg(target_arch = "x86_64")]
    if crate::dense256::available() {
        // SAFETY: AVX2 and FMA detected.
        return unsafe { relu_backward_avx2(h, d) };
    }
    relu_backward_body(h, d)
}

/// [`relu_backward`] compiled for AVX-512 (elementwise: same result).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn relu_backward_avx512(h: &[f32], d: &mut [f32]) {
    relu_backward_body(h, d)
}

/// [`relu_backward`] compiled for AVX2 (elementwise: same result).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn relu_backward_avx2(h: &[f32], d: &mut [f32]) {
    relu_backward_body(h, d)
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
    #[cfg(target_arch = "x86_64")]
    if crate::dense512::available() {
        // SAFETY: AVX-512F detected.
        return unsafe { relu_backward_rows_avx512(h, rows_of_h, n, d) };
    }
    #[cfg(target_arch = "x86_64")]
    if crate::dense256::available() {
        // SAFETY: AVX2 and FMA detected.
        return unsafe { relu_backward_rows_avx2(h, rows_of_h, n, d) };
    }
    relu_backward_rows_body(h, rows_of_h, n, d)
}

/// [`relu_backward_rows`] compiled for AVX-512 (elementwise: same result).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn relu_backward_rows_avx512(h: &[f32], rows_of_h: &[usize], n: usize, d: &mut [f32]) {
    relu_backward_rows_body(h, rows_of_h, n, d)
}

/// [`relu_backward_rows`] compiled for AVX2 (elementwise: same result).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn relu_backward_rows_avx2(h: &[f32], rows_of_h: &[usize], n: usize, d: &mut [f32]) {
    relu_backward_rows_body(h, rows_of_h, n, d)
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
    #[cfg(target_arch = "x86_64")]
    if crate::dense512::available() {
        // SAFETY: AVX-512F detected.
        return unsafe { col_sums_avx512(y, m, n, out) };
    }
    #[cfg(target_arch = "x86_64")]
    if crate::dense256::available() {
        // SAFETY: AVX2 and FMA detected.
        return unsafe { col_sums_avx2(y, m, n, out) };
    }
    col_sums_body(y, m, n, out)
}

/// [`col_sums`] compiled for AVX-512 (vectorised across columns, each
/// column still summed over rows in order: same result).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn col_sums_avx512(y: &[f32], m: usize, n: usize, out: &mut [f32]) {
    col_sums_body(y, m, n, out)
}

/// [`col_sums`] compiled for AVX2 (same order of additions: same result).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn col_sums_avx2(y: &[f32], m: usize, n: usize, out: &mut [f32]) {
    col_sums_body(y, m, n, out)
}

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
        return unsafe { crate::dense256::transpose_blocks(src, rows, cols, dst) };
    }
    for r in 0..rows {
        for c in 0..cols {
            dst[c * rows + r] = src[r * cols + c];
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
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
}
