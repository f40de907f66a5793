//! Dense (fully connected) layer kernels for the fused SAC path (docs/MODEL.md §7):
//! a small register-tiled GEMM with a bias + ReLU epilogue (the ReLU
//! backward masks, column sums and transposes beside it are in
//! [`crate::elementwise`], re-exported here).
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

pub use crate::elementwise::{
    col_sums, relu_backward, relu_backward_col_sums, relu_backward_rows, transpose,
};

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
            unsafe { crate::vec256::dot_col(m, k, a, b, c, ldc, init, relu) };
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

#[cfg(test)]
#[path = "dense_tests.rs"]
pub(crate) mod tests;
