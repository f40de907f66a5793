//! AVX-512 register-tiled GEMM for the dense layers of the fused SAC path
//! (docs/MODEL.md §7), the fast path of [`crate::dense::gemm`] on CPUs with AVX-512F.
//!
//! Output columns go in panels of up to 64 (four `zmm` vectors; the last
//! vector of a panel is masked, so any width works without a scalar tail),
//! rows in tiles of 6, 4, 2 and 1. A 6 × 64 tile keeps 24 accumulators in
//! registers and reads, per step along k, four vectors of B and six
//! broadcasts of A: the loop is bound by the two FMA ports, not by loads.
//!
//! Every output element is one FMA chain over k in index order from zero,
//! then the epilogue (`bias + acc`, `c + acc`, ReLU as `max(x, 0)`): the
//! same IEEE operations in the same order as the AVX2+FMA body of
//! [`crate::dense`], so both give bit-identical results (tested). Measured
//! on a 2-core Xeon with AVX-512 (SAC update at batch 256): faster per core
//! than faer's sequential matmul, and it scales over both cores where faer's
//! small products did not (see `docs/DESIGN.md`).

#![cfg(target_arch = "x86_64")]

use crate::dense::{Init, Strided};
use std::arch::x86_64::*;

/// True when the CPU has AVX-512F (detected once, then cached by std).
#[inline]
pub fn available() -> bool {
    std::is_x86_feature_detected!("avx512f")
}

/// `C[m, n] (=|+=) A[m, k] · B[k, n]` (+ bias, ReLU) as in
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
    let g = Geom::new(k, a, b, ldb, c, ldc, init, relu);
    let mut j = 0;
    while j < n {
        let w = (n - j).min(64);
        let nv = w.div_ceil(16);
        let tail = w - (nv - 1) * 16;
        let mask = ((1u32 << tail) - 1) as __mmask16;
        match nv {
            4 => panel::<4>(&g, m, j, mask),
            3 => panel::<3>(&g, m, j, mask),
            2 => panel::<2>(&g, m, j, mask),
            _ => panel::<1>(&g, m, j, mask),
        }
        j += w;
    }
}

/// Operands of one product (raw pointers; bounds checked by the caller of
/// `gemm`). Shared with [`crate::narrow512`].
pub(crate) struct Geom<'a> {
    pub(crate) k: usize,
    pub(crate) a: Strided<'a>,
    pub(crate) bp: *const f32,
    pub(crate) ldb: usize,
    pub(crate) cp: *mut f32,
    pub(crate) ldc: usize,
    pub(crate) init: Init<'a>,
    pub(crate) relu: bool,
}

impl<'a> Geom<'a> {
    /// The operands of `C (=|+=) A·B` as `gemm` takes them.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn new(
        k: usize,
        a: Strided<'a>,
        b: &'a [f32],
        ldb: usize,
        c: &'a mut [f32],
        ldc: usize,
        init: Init<'a>,
        relu: bool,
    ) -> Self {
        Self {
            k,
            a,
            bp: b.as_ptr(),
            ldb,
            cp: c.as_mut_ptr(),
            ldc,
            init,
            relu,
        }
    }
}

/// Rows `0..m` of the column panel at `j` (NV vectors, the last one masked).
#[inline(always)]
unsafe fn panel<const NV: usize>(g: &Geom, m: usize, j: usize, mask: __mmask16) {
    let mut i = 0;
    while i + 6 <= m {
        tile6::<NV>(g, i, j, mask);
        i += 6;
    }
    if i + 4 <= m {
        tile4::<NV>(g, i, j, mask);
        i += 4;
    }
    if i + 2 <= m {
        tile2::<NV>(g, i, j, mask);
        i += 2;
    }
    if i < m {
        tile1::<NV>(g, i, j, mask);
    }
}

/// Mask of vector `v` of an NV-vector panel: all lanes but in the last one.
#[inline(always)]
fn lane_mask<const NV: usize>(v: usize, mask: __mmask16) -> __mmask16 {
    if v + 1 == NV {
        mask
    } else {
        0xFFFF
    }
}

/// `acc[v] += a · b[v]` for one row of a tile.
#[inline(always)]
unsafe fn fma_row<const NV: usize>(acc: &mut [__m512; NV], a: f32, b: &[__m512; NV]) {
    let av = _mm512_set1_ps(a);
    for v in 0..NV {
        acc[v] = _mm512_fmadd_ps(av, b[v], acc[v]);
    }
}

/// Row `p` of B at column `j` as NV vectors.
#[inline(always)]
unsafe fn load_b<const NV: usize>(g: &Geom, p: usize, j: usize, mask: __mmask16) -> [__m512; NV] {
    let brow = g.bp.add(p * g.ldb + j);
    let mut bv = [_mm512_setzero_ps(); NV];
    for (v, x) in bv.iter_mut().enumerate() {
        *x = _mm512_maskz_loadu_ps(lane_mask::<NV>(v, mask), brow.add(16 * v));
    }
    bv
}

/// The epilogue of row `r` of C at column `j`: init, ReLU, masked store.
#[inline(always)]
unsafe fn store_row<const NV: usize>(
    g: &Geom,
    r: usize,
    j: usize,
    mask: __mmask16,
    acc: &[__m512; NV],
) {
    let crow = g.cp.add(r * g.ldc + j);
    for (v, &x) in acc.iter().enumerate() {
        let mk = lane_mask::<NV>(v, mask);
        let mut y = match g.init {
            Init::Zero => x,
            Init::Accumulate => _mm512_add_ps(_mm512_maskz_loadu_ps(mk, crow.add(16 * v)), x),
            Init::Bias(bias) => {
                _mm512_add_ps(_mm512_maskz_loadu_ps(mk, bias.as_ptr().add(j + 16 * v)), x)
            }
        };
        if g.relu {
            y = _mm512_max_ps(y, _mm512_setzero_ps());
        }
        _mm512_mask_storeu_ps(crow.add(16 * v), mk, y);
    }
}

/// A tile of rows `i + r` (one accumulator array per row, named, so that
/// they stay in registers) × 16·NV columns at `j`, accumulated over k.
macro_rules! tile {
    ($name:ident, $($r:literal => $acc:ident),+) => {
        #[inline(always)]
        unsafe fn $name<const NV: usize>(g: &Geom, i: usize, j: usize, mask: __mmask16) {
            $(let mut $acc = [_mm512_setzero_ps(); NV];)+
            let ap = g.a.data.as_ptr().add(i * g.a.rs);
            for p in 0..g.k {
                let bv = load_b::<NV>(g, p, j, mask);
                let a = ap.add(p * g.a.cs);
                $(fma_row(&mut $acc, *a.add($r * g.a.rs), &bv);)+
            }
            $(store_row(g, i + $r, j, mask, &$acc);)+
        }
    };
}
tile!(tile6, 0 => c0, 1 => c1, 2 => c2, 3 => c3, 4 => c4, 5 => c5);
tile!(tile4, 0 => c0, 1 => c1, 2 => c2, 3 => c3);
tile!(tile2, 0 => c0, 1 => c1);
tile!(tile1, 0 => c0);

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tile_tests;

    #[test]
    fn bit_identical_to_the_fma_chain_for_every_shape_and_epilogue() {
        if !available() {
            eprintln!("no AVX-512F on this CPU: the AVX-512 kernel is not used here");
            return;
        }
        // SAFETY: AVX-512F detected above.
        unsafe { tile_tests::equals_the_fma_chain(gemm, &tile_tests::SHAPES) };
    }

    /// The reproducibility claim of `docs/DESIGN.md`: on the products of the
    /// SAC update the tiles equal faer's bit for bit, so a run's checkpoints
    /// do not depend on which path the CPU takes.
    #[cfg(feature = "faer")]
    #[test]
    fn equals_faer_on_the_sac_update_products() {
        if !available() {
            eprintln!("no AVX-512F on this CPU: the AVX-512 kernel is not used here");
            return;
        }
        // SAFETY: AVX-512F detected above.
        unsafe { tile_tests::equals_faer_on_the_sac_update_products(gemm) };
    }

    #[test]
    fn leaves_columns_beyond_n_and_rows_beyond_m_alone() {
        if !available() {
            return;
        }
        // SAFETY: AVX-512F detected above.
        unsafe { tile_tests::leaves_the_padding_alone(gemm, &[21]) };
    }
}
