//! AVX2+FMA register-tiled GEMM for the dense layers of the fused SAC path
//! (docs/MODEL.md §7), the fast path of [`crate::dense::gemm`] on CPUs with AVX2 and
//! FMA but without AVX-512F (e.g. AMD Zen 1–3, most laptops).
//!
//! The same scheme as [`crate::dense512`] at half the width: output columns
//! go in panels of up to 16 (two `ymm` vectors; in the last panel the last
//! vector is masked when the width is not a multiple of 8), rows in tiles of
//! 6 (the last rows in tiles of 1 to 5). A 6 × 16 tile keeps 12 accumulators in registers and
//! reads, per step along k, two vectors of B and six broadcasts of A (15 of
//! the 16 `ymm` registers): the loop is bound by the two FMA pipes. Nothing
//! is packed, which matters at these sizes (64-row pieces, k ≤ 128): faer's
//! packing and dispatch were a fifth of its time in the update.
//!
//! Every output element is one FMA chain over k in index order from zero,
//! then the epilogue (`bias + acc`, `c + acc`, ReLU as `max(x, 0)`): the
//! same IEEE operations in the same order as [`crate::dense512`] and the
//! AVX2+FMA body of [`crate::dense`], so all give bit-identical results
//! (tested) and a run's checkpoints do not depend on the CPU's vector width.
//! The one-column products and the 8 × 8 transposes are [`crate::vec256`].

#![cfg(target_arch = "x86_64")]

use crate::dense::{Init, Strided};
use crate::dense512::Geom;
use std::arch::x86_64::*;

/// True when the CPU has AVX2 and FMA (detected once, then cached by std).
#[inline]
pub fn available() -> bool {
    std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")
}

/// `C[m, n] (=|+=) A[m, k] · B[k, n]` (+ bias, ReLU) as in
/// [`crate::dense::gemm`].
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
    let g = Geom::new(k, a, b, ldb, c, ldc, init, relu);
    if k == 1 && n.is_multiple_of(8) {
        // An outer product (a critic's last layer backward): each element is
        // the chain's one step fma(a, b, 0), row by row, without the tiles'
        // set-up per 6 × 16 block.
        for i in 0..m {
            let av = _mm256_broadcast_ss(&*g.a.data.as_ptr().add(i * g.a.rs));
            for v in 0..n / 8 {
                let bv = _mm256_loadu_ps(g.bp.add(8 * v));
                store_vec(&g, i, 8 * v, _mm256_fmadd_ps(av, bv, _mm256_setzero_ps()));
            }
        }
        return;
    }
    panels::<false, false>(&g, &Lists::NONE, m, n);
}

/// Rows and steps along k of a product that are known to add nothing,
/// left out: rows of A that are all ±0 (C's row is then the epilogue of a
/// zero sum) and steps `p` whose column of A is all ±0 (each adds an exact
/// ±0 to the chain). See [`crate::dense::gemm_sparse`].
pub(crate) struct Lists<'a> {
    /// The rows of A and C to compute, ascending (with `ML`).
    pub(crate) ms: &'a [u32],
    /// The steps along k to take, ascending (with `KL`).
    pub(crate) ks: &'a [u32],
}

impl Lists<'static> {
    const NONE: Self = Self { ms: &[], ks: &[] };
}

/// [`gemm`] over the rows `ms` (others: the epilogue of a zero sum) and the
/// steps `ks` only, when given, as [`crate::dense::gemm_sparse`] defines
/// it; the rows and steps it takes are summed as in [`gemm`].
///
/// # Safety
/// As [`gemm`]; `ms` must be ascending below `m` and `ks` ascending below
/// `k` (`crate::dense::gemm_sparse` checks both), and `n ≥ 4`.
#[target_feature(enable = "avx2,fma")]
#[allow(clippy::too_many_arguments)]
pub unsafe fn gemm_sparse(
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
    let g = Geom::new(k, a, b, ldb, c, ldc, init, relu);
    let l = Lists {
        ms: ms.unwrap_or(&[]),
        ks: ks.unwrap_or(&[]),
    };
    match (ms.is_some(), ks.is_some()) {
        (true, true) => panels::<true, true>(&g, &l, l.ms.len(), n),
        (true, false) => panels::<true, false>(&g, &l, l.ms.len(), n),
        (false, true) => panels::<false, true>(&g, &l, m, n),
        (false, false) => panels::<false, false>(&g, &l, m, n),
    }
    let Some(ms) = ms else { return };
    // The rows left out, by runs between the listed rows: the tiles'
    // epilogue of a zero sum (no step along k), as the full product gives.
    let mut r = 0;
    for live in ms.iter().map(|&x| x as usize).chain([m]) {
        if live > r {
            let run = Geom {
                cp: g.cp.add(r * g.ldc),
                ..g
            };
            panels::<false, true>(&run, &Lists::NONE, live - r, n);
        }
        r = live + 1;
    }
}

/// The column panels of C (`m` rows: of A, or of the list with `ML`).
#[inline(always)]
unsafe fn panels<const ML: bool, const KL: bool>(g: &Geom, l: &Lists, m: usize, n: usize) {
    let (k, ldb) = (if KL { l.ks.len() } else { g.k }, g.ldb);
    let mut j = 0;
    while j + 16 <= n {
        panel::<2, false, false, ML, KL>(g, l, m, j, all_lanes());
        j += 16;
    }
    // The last 1..=15 columns: two vectors, the second masked; one whole
    // vector; or one masked vector. A masked vector of a row of B before
    // the last reads on into the next row when that stays inside `b`
    // (`8·NV − w ≤ ldb`, as `b` holds `(k − 1)·ldb + n` floats): such rows
    // load whole vectors, and only the last row and the stores of C are
    // masked. The extra lanes accumulate values that are never stored, and
    // a lane's sum never mixes with another's, so C is the same.
    let loose = |nv: usize, w: usize| k > 0 && 8 * nv - w <= ldb;
    match n - j {
        0 => {}
        w @ 9.. if loose(2, w) => panel::<2, true, true, ML, KL>(g, l, m, j, tail_mask(w - 8)),
        w @ 9.. => panel::<2, true, false, ML, KL>(g, l, m, j, tail_mask(w - 8)),
        8 => panel::<1, false, false, ML, KL>(g, l, m, j, all_lanes()),
        w if loose(1, w) => panel::<1, true, true, ML, KL>(g, l, m, j, tail_mask(w)),
        w => panel::<1, true, false, ML, KL>(g, l, m, j, tail_mask(w)),
    }
}

/// Every lane set.
#[inline(always)]
unsafe fn all_lanes() -> __m256i {
    _mm256_set1_epi32(-1)
}

/// Lanes `0..tail` set (1 ≤ tail ≤ 8).
#[inline(always)]
pub(crate) unsafe fn tail_mask(tail: usize) -> __m256i {
    let idx = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
    _mm256_cmpgt_epi32(_mm256_set1_epi32(tail as i32), idx)
}

/// Rows `0..m` of the column panel at `j` (NV vectors; the last one masked
/// when `MASKED`; with `LOOSE` only in B's last row and in C; rows of the
/// list with `ML`, steps of the list with `KL`).
#[inline(always)]
unsafe fn panel<
    const NV: usize,
    const MASKED: bool,
    const LOOSE: bool,
    const ML: bool,
    const KL: bool,
>(
    g: &Geom,
    l: &Lists,
    m: usize,
    j: usize,
    mask: __m256i,
) {
    // Tiles of 6 rows, and the last 1–5 (7 or 8 when a tile of 6 came
    // before) in tiles of 3 to 5 where possible: a tile of 1 or 2 rows
    // issues fewer FMAs than loads. (Each element is one chain whatever
    // the tile, so the split changes no result.)
    let rest = match m % 6 {
        r @ 1..=2 if m > 6 => r + 6,
        r => r,
    };
    let mut i = 0;
    while i + rest < m {
        tile6::<NV, MASKED, LOOSE, ML, KL>(g, l, i, j, mask);
        i += 6;
    }
    match rest {
        8 => {
            tile4::<NV, MASKED, LOOSE, ML, KL>(g, l, i, j, mask);
            tile4::<NV, MASKED, LOOSE, ML, KL>(g, l, i + 4, j, mask);
        }
        7 => {
            tile4::<NV, MASKED, LOOSE, ML, KL>(g, l, i, j, mask);
            tile3::<NV, MASKED, LOOSE, ML, KL>(g, l, i + 4, j, mask);
        }
        5 => tile5::<NV, MASKED, LOOSE, ML, KL>(g, l, i, j, mask),
        4 => tile4::<NV, MASKED, LOOSE, ML, KL>(g, l, i, j, mask),
        3 => tile3::<NV, MASKED, LOOSE, ML, KL>(g, l, i, j, mask),
        2 => tile2::<NV, MASKED, LOOSE, ML, KL>(g, l, i, j, mask),
        1 => tile1::<NV, MASKED, LOOSE, ML, KL>(g, l, i, j, mask),
        _ => {}
    }
}

/// Whether vector `v` of an NV-vector panel goes through the mask.
#[inline(always)]
fn masked<const NV: usize, const MASKED: bool>(v: usize) -> bool {
    MASKED && v + 1 == NV
}

/// `acc[v] += a · b[v]` for one row of a tile.
#[inline(always)]
unsafe fn fma_row<const NV: usize>(acc: &mut [__m256; NV], a: *const f32, b: &[__m256; NV]) {
    let av = _mm256_broadcast_ss(&*a);
    for v in 0..NV {
        acc[v] = _mm256_fmadd_ps(av, b[v], acc[v]);
    }
}

/// Load 8 floats at `p`, only the mask's lanes when `m` (the others zero).
#[inline(always)]
unsafe fn load<const M: bool>(p: *const f32, mask: __m256i) -> __m256 {
    if M {
        _mm256_maskload_ps(p, mask)
    } else {
        _mm256_loadu_ps(p)
    }
}

/// Row `p` of B at column `j` as NV vectors.
#[inline(always)]
unsafe fn load_b<const NV: usize, const MASKED: bool>(
    g: &Geom,
    p: usize,
    j: usize,
    mask: __m256i,
) -> [__m256; NV] {
    let brow = g.bp.add(p * g.ldb + j);
    let mut bv = [_mm256_setzero_ps(); NV];
    for (v, x) in bv.iter_mut().enumerate() {
        *x = if masked::<NV, MASKED>(v) {
            load::<true>(brow.add(8 * v), mask)
        } else {
            load::<false>(brow.add(8 * v), mask)
        };
    }
    bv
}

/// Store the lanes of `y` that `mask` sets (a prefix, `tail_mask`) at `p`:
/// by 4-, 2- and 1-float stores, as `vmaskmovps` stores are slow on AMD
/// cores and stall loads of the same lines.
#[inline(always)]
unsafe fn store_lanes(p: *mut f32, mask: __m256i, y: __m256) {
    let mut w = _mm256_movemask_ps(_mm256_castsi256_ps(mask)).count_ones() as usize;
    let (mut x, mut p) = (_mm256_castps256_ps128(y), p);
    if w >= 4 {
        _mm_storeu_ps(p, x);
        x = _mm256_extractf128_ps::<1>(y);
        p = p.add(4);
        w -= 4;
    }
    if w >= 2 {
        _mm_storel_epi64(p as *mut __m128i, _mm_castps_si128(x));
        x = _mm_movehl_ps(x, x);
        p = p.add(2);
        w -= 2;
    }
    if w == 1 {
        _mm_store_ss(p, x);
    }
}

/// The epilogue of one whole vector of row `r` of C at column `j`.
#[inline(always)]
unsafe fn store_vec(g: &Geom, r: usize, j: usize, x: __m256) {
    let p = g.cp.add(r * g.ldc + j);
    let mut y = match g.init {
        Init::Zero => x,
        Init::Accumulate => _mm256_add_ps(_mm256_loadu_ps(p), x),
        Init::Bias(bias) => _mm256_add_ps(_mm256_loadu_ps(bias.as_ptr().add(j)), x),
    };
    if g.relu {
        y = _mm256_max_ps(y, _mm256_setzero_ps());
    }
    _mm256_storeu_ps(p, y);
}

/// The epilogue of row `r` of C at column `j`: init, ReLU, store; whole
/// vectors through [`store_vec`], the masked one by `mask`.
#[inline(always)]
unsafe fn store_row<const NV: usize, const MASKED: bool>(
    g: &Geom,
    r: usize,
    j: usize,
    mask: __m256i,
    acc: &[__m256; NV],
) {
    let crow = g.cp.add(r * g.ldc + j);
    for (v, &x) in acc.iter().enumerate() {
        if !masked::<NV, MASKED>(v) {
            store_vec(g, r, j + 8 * v, x);
            continue;
        }
        let mut y = match g.init {
            Init::Zero => x,
            Init::Accumulate => _mm256_add_ps(load::<true>(crow.add(8 * v), mask), x),
            Init::Bias(bias) => _mm256_add_ps(load::<true>(bias.as_ptr().add(j + 8 * v), mask), x),
        };
        if g.relu {
            y = _mm256_max_ps(y, _mm256_setzero_ps());
        }
        store_lanes(crow.add(8 * v), mask, y);
    }
}

/// A tile of rows `i + r` (one accumulator array per row, named, so that
/// they stay in registers; with `ML` rows `ms[i + r]`) × 8·NV columns at
/// `j`, accumulated over k (with `KL` over the steps `ks`).
macro_rules! tile {
    ($name:ident, $($r:literal => $acc:ident),+) => {
        #[inline(always)]
        unsafe fn $name<
            const NV: usize,
            const MASKED: bool,
            const LOOSE: bool,
            const ML: bool,
            const KL: bool,
        >(
            g: &Geom,
            l: &Lists,
            i: usize,
            j: usize,
            mask: __m256i,
        ) {
            $(let mut $acc = [_mm256_setzero_ps(); NV];)+
            let row = |r: usize| if ML { *l.ms.get_unchecked(i + r) as usize } else { i + r };
            let step = |t: usize| if KL { *l.ks.get_unchecked(t) as usize } else { t };
            let ap = g.a.data.as_ptr().add(i * g.a.rs);
            // The tile's rows of A (with ML: of the list).
            let rows = [$(g.a.data.as_ptr().add(row($r) * g.a.rs)),+];
            let nk = if KL { l.ks.len() } else { g.k };
            // With LOOSE, every row but the last loads whole vectors.
            let whole = if LOOSE { nk - 1 } else { nk };
            for t in 0..whole {
                let p = step(t);
                let bv = if LOOSE {
                    load_b::<NV, false>(g, p, j, mask)
                } else {
                    load_b::<NV, MASKED>(g, p, j, mask)
                };
                if ML {
                    $(fma_row(&mut $acc, rows[$r].add(p * g.a.cs), &bv);)+
                } else {
                    let a = ap.add(p * g.a.cs);
                    $(fma_row(&mut $acc, a.add($r * g.a.rs), &bv);)+
                }
            }
            if LOOSE {
                let p = step(nk - 1);
                let bv = load_b::<NV, MASKED>(g, p, j, mask);
                if ML {
                    $(fma_row(&mut $acc, rows[$r].add(p * g.a.cs), &bv);)+
                } else {
                    let a = ap.add(p * g.a.cs);
                    $(fma_row(&mut $acc, a.add($r * g.a.rs), &bv);)+
                }
            }
            $(store_row::<NV, MASKED>(g, row($r), j, mask, &$acc);)+
        }
    };
}
tile!(tile6, 0 => c0, 1 => c1, 2 => c2, 3 => c3, 4 => c4, 5 => c5);
tile!(tile5, 0 => c0, 1 => c1, 2 => c2, 3 => c3, 4 => c4);
tile!(tile4, 0 => c0, 1 => c1, 2 => c2, 3 => c3);
tile!(tile3, 0 => c0, 1 => c1, 2 => c2);
tile!(tile2, 0 => c0, 1 => c1);
tile!(tile1, 0 => c0);

#[cfg(test)]
#[path = "dense256_tests.rs"]
mod tests;
