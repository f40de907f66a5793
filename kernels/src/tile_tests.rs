//! Shared checks for the register-tiled GEMM kernels ([`crate::dense512`],
//! [`crate::dense256`]), test builds only: each kernel must equal the scalar
//! FMA chain bit for bit on every shape and epilogue, equal faer on the SAC
//! update's products, and leave C's padding alone.

use crate::dense::tests::{both_layouts, data};
use crate::dense::{Init, Strided};

/// A tile kernel with the signature of [`crate::dense::gemm`].
pub(crate) type Gemm =
    unsafe fn(usize, usize, usize, Strided, &[f32], usize, &mut [f32], usize, Init, bool);

/// The scalar FMA chain every element must equal bit for bit.
#[allow(clippy::too_many_arguments)]
fn chain(
    m: usize,
    n: usize,
    k: usize,
    a: Strided,
    b: &[f32],
    c0: &[f32],
    init: u8,
    bias: &[f32],
    relu: bool,
) -> Vec<f32> {
    let mut c = c0.to_vec();
    for i in 0..m {
        for j in 0..n {
            let mut s = 0f32;
            for p in 0..k {
                s = a.data[i * a.rs + p * a.cs].mul_add(b[p * n + j], s);
            }
            let y = match init {
                0 => s,
                1 => c0[i * n + j] + s,
                _ => bias[j] + s,
            };
            c[i * n + j] = if relu { y.max(0.0) } else { y };
        }
    }
    c
}

/// Shapes `(m, n, k)` every tile kernel is checked on: the update's (64-row
/// pieces, 14 inputs, 64 hidden, 4 outputs), single rows and columns, odd
/// sizes around the tile and vector widths, and k = 0.
pub(crate) const SHAPES: [(usize, usize, usize); 10] = [
    (64, 64, 64),
    (64, 64, 14),
    (64, 14, 64),
    (1, 64, 64),
    (64, 64, 1),
    (4, 64, 64),
    (64, 4, 64),
    (7, 33, 5),
    (13, 100, 9),
    (3, 17, 0),
];

/// `gemm` equals the chain on every `(m, n, k)` of `shapes`, both layouts
/// of A, all three inits, with and without ReLU.
///
/// # Safety
/// The CPU must have the features `gemm` needs.
pub(crate) unsafe fn equals_the_fma_chain(gemm: Gemm, shapes: &[(usize, usize, usize)]) {
    for &(m, n, k) in shapes {
        let a = data(m * k.max(1), 1);
        let b = data(k.max(1) * n, 2);
        let bias = data(n, 3);
        let c0 = data(m * n, 4);
        let mut at = vec![0f32; m * k.max(1)];
        crate::dense::transpose(&a, m, k.max(1), &mut at);
        for sa in both_layouts(&a, &at, m, k.max(1)) {
            for init in 0..3u8 {
                for relu in [false, true] {
                    let want = chain(m, n, k, sa, &b, &c0, init, &bias, relu);
                    let mut c = c0.clone();
                    let it = match init {
                        0 => Init::Zero,
                        1 => Init::Accumulate,
                        _ => Init::Bias(&bias),
                    };
                    gemm(m, n, k, sa, &b, n, &mut c, n, it, relu);
                    for (e, (x, y)) in c.iter().zip(&want).enumerate() {
                        assert!(
                            x == y,
                            "{m}x{n}x{k} init {init} relu {relu}, element {e}: {x} vs {y}"
                        );
                    }
                }
            }
        }
    }
}

/// `gemm` equals faer bit for bit on the products of the SAC update with
/// ≥ 4 output columns: `mlp_forward` (rows × out over in, A row-major, bias
/// and ReLU), and `mlp_backward`'s dW = dYᵀ·X (A transposed through
/// strides) and dX = dY·W, both onto zero; 64-row pieces, 14/12/11/13
/// inputs, 64 hidden, 1, 2 or 4 outputs. (They differ where faer takes its
/// rank-1 update, k = 1 onto a non-zero C, which the update never forms.)
///
/// # Safety
/// The CPU must have the features `gemm` needs.
#[cfg(feature = "faer")]
pub(crate) unsafe fn equals_faer_on_the_sac_update_products(gemm: Gemm) {
    let mut cases = vec![];
    for (inp, out) in [(14, 1), (12, 1), (12, 4), (11, 2), (13, 1)] {
        for (n, k) in [(64, inp), (64, 64), (out, 64)] {
            cases.push((64, n, k, false, true));
        }
        for (m, n) in [(out, 64), (64, 64), (64, inp)] {
            cases.push((m, n, 64, true, false));
        }
        for (n, k) in [(64, out), (64, 64), (inp, 64)] {
            cases.push((64, n, k, false, false));
        }
    }
    for (m, n, k, transposed, bias) in cases {
        if n < 4 {
            continue; // narrow products take other kernels
        }
        let a = data(m * k, 7);
        let mut at = vec![0f32; m * k];
        crate::dense::transpose(&a, m, k, &mut at);
        let sa = both_layouts(&a, &at, m, k)[transposed as usize];
        let b = data(k * n, 8);
        let bv = data(n, 9);
        let init = if bias { Init::Bias(&bv) } else { Init::Zero };
        for relu in [false, bias] {
            let (mut x, mut y) = (data(m * n, 10), data(m * n, 10));
            gemm(m, n, k, sa, &b, n, &mut x, n, init, relu);
            crate::dense::gemm_faer(m, n, k, sa, &b, n, &mut y, n, init, relu);
            for (e, (p, q)) in x.iter().zip(&y).enumerate() {
                assert!(
                    p == q,
                    "{m}x{n}x{k} bias {bias} relu {relu}, element {e}: {p} vs {q}"
                );
            }
        }
    }
}

/// With C's row stride 40 > n, `gemm` writes exactly rows `0..m` and
/// columns `0..n` and keeps the padding's values, for each n of `ns` and
/// row counts below, at and across the kernels' row blocks (5, 8, 13, 21).
///
/// # Safety
/// The CPU must have the features `gemm` needs.
pub(crate) unsafe fn leaves_the_padding_alone(gemm: Gemm, ns: &[usize]) {
    for (m, &n) in [5, 8, 13, 21]
        .into_iter()
        .flat_map(|m| ns.iter().map(move |n| (m, n)))
    {
        let (k, ldc) = (8, 40);
        let a = data(m * k, 5);
        let b = data(k * n, 6);
        let mut c = vec![7.0f32; (m + 1) * ldc];
        let sa = Strided {
            data: &a,
            rs: k,
            cs: 1,
        };
        gemm(m, n, k, sa, &b, n, &mut c, ldc, Init::Zero, false);
        for r in 0..=m {
            for q in 0..ldc {
                if r == m || q >= n {
                    assert_eq!(c[r * ldc + q], 7.0, "m {m} n {n} row {r} col {q}");
                } else {
                    assert_ne!(c[r * ldc + q], 7.0, "m {m} n {n} row {r} col {q}");
                }
            }
        }
    }
}

/// B's last row ends right where an unreadable page begins, and B's padding
/// columns (`n..ldb`) hold NaN: tail panels that load whole vectors in the
/// rows before the last must neither read past `(k − 1)·ldb + n` floats (a
/// fault fails the test) nor let the padding reach C (which must equal the
/// chain on the `n` columns alone).
///
/// # Safety
/// The CPU must have the features `gemm` needs.
#[cfg(target_os = "linux")]
pub(crate) unsafe fn reads_stay_inside_b(gemm: Gemm) {
    let page = 4096usize;
    let base = libc::mmap(
        std::ptr::null_mut(),
        2 * page,
        libc::PROT_READ | libc::PROT_WRITE,
        libc::MAP_PRIVATE | libc::MAP_ANONYMOUS,
        -1,
        0,
    );
    assert_ne!(base, libc::MAP_FAILED);
    assert_eq!(libc::mprotect(base.add(page), page, libc::PROT_NONE), 0);
    // (m, n, k, ldb): the update's 14- and 12-column gradients and 4-column
    // head, tails of one and two vectors, ldb > n, k = 1 and 2, n below 8.
    let cases = [
        (13, 14, 64, 14),
        (7, 12, 9, 12),
        (6, 4, 33, 4),
        (5, 21, 8, 21),
        (9, 5, 3, 7),
        (6, 14, 1, 14),
        (4, 10, 2, 10),
        (4, 2, 5, 2),
        (3, 30, 4, 31),
    ];
    for (m, n, k, ldb) in cases {
        let len = (k - 1) * ldb + n;
        assert!(len * 4 <= page);
        // SAFETY: the first page is mapped read-write; B ends at its end.
        let b = std::slice::from_raw_parts_mut((base as *mut f32).add(page / 4 - len), len);
        let vals = data(k * n, 21);
        for (e, x) in b.iter_mut().enumerate() {
            let (p, q) = (e / ldb, e % ldb);
            *x = if q < n { vals[p * n + q] } else { f32::NAN };
        }
        let a = data(m * k, 22);
        let bias = data(n, 23);
        let c0 = data(m * n, 24);
        let mut at = vec![0f32; m * k];
        crate::dense::transpose(&a, m, k, &mut at);
        for sa in both_layouts(&a, &at, m, k) {
            for (init, it) in [(0u8, Init::Zero), (2, Init::Bias(&bias))] {
                let want = chain(m, n, k, sa, &vals, &c0, init, &bias, true);
                let mut c = c0.clone();
                gemm(m, n, k, sa, b, ldb, &mut c, n, it, true);
                assert_eq!(c, want, "{m}x{n}x{k}, ldb {ldb}, init {init}");
            }
        }
    }
    assert_eq!(libc::munmap(base, 2 * page), 0);
}

/// Which rows (or steps) of a test operand are dead.
type Dead<'a> = dyn Fn(usize) -> bool + 'a;

/// A kernel with the signature of [`crate::dense::gemm_sparse`].
pub(crate) type SparseGemm = unsafe fn(
    usize,
    usize,
    usize,
    Strided,
    &[f32],
    usize,
    &mut [f32],
    usize,
    Init,
    bool,
    Option<&[u32]>,
    Option<&[u32]>,
);

/// `gemm` told the rows and steps of A that hold nothing but ±0 equals the
/// FMA chain over all of them bit for bit: A with rows and columns of ±0
/// (the dead units of a layer), as row lists, step lists and both, on the
/// update's shapes and tails (n = 14, 12: the loose and masked panels),
/// every epilogue, both layouts of A; also no live row or step at all,
/// every row and step live, and a last live step before k − 1.
pub(crate) unsafe fn sparse_equals_the_fma_chain(gemm: SparseGemm) {
    let shapes = [
        (64, 64, 64),
        (64, 14, 64),
        (64, 12, 64),
        (37, 64, 64),
        (64, 64, 14),
        (13, 20, 9),
        (7, 5, 3),
    ];
    for &(m, n, k) in &shapes {
        // Dead rows and columns: none, some (signs mixed), all.
        let patterns: [(&Dead<'_>, &Dead<'_>); 5] = [
            (&|_| false, &|_| false),
            (&|r| r % 3 == 1 || r == m - 1, &|p| p % 4 == 2 || p == k - 1),
            (&|r| r < m / 2, &|p| p >= 1 && p <= k / 2),
            (&|r| r % 5 != 0, &|p| p % 5 != 3),
            (&|_| true, &|_| true),
        ];
        for (dead_row, dead_step) in patterns {
            let mut a = data(m * k, 21);
            for i in 0..m {
                for p in 0..k {
                    if dead_row(i) || dead_step(p) {
                        a[i * k + p] = if (i + p) % 2 == 0 { 0.0 } else { -0.0 };
                    }
                }
            }
            let ms: Vec<u32> = (0..m as u32).filter(|&i| !dead_row(i as usize)).collect();
            let ks: Vec<u32> = (0..k as u32).filter(|&p| !dead_step(p as usize)).collect();
            let b = data(k * n, 22);
            let bias = data(n, 23);
            let c0 = data(m * n, 24);
            let mut at = vec![0f32; m * k];
            crate::dense::transpose(&a, m, k, &mut at);
            for sa in both_layouts(&a, &at, m, k) {
                for init in 0..3u8 {
                    for relu in [false, true] {
                        let want = chain(m, n, k, sa, &b, &c0, init, &bias, relu);
                        for (lm, lk) in [(true, false), (false, true), (true, true)] {
                            let mut c = c0.clone();
                            let it = match init {
                                0 => Init::Zero,
                                1 => Init::Accumulate,
                                _ => Init::Bias(&bias),
                            };
                            let (ml, kl) = (lm.then_some(&ms[..]), lk.then_some(&ks[..]));
                            gemm(m, n, k, sa, &b, n, &mut c, n, it, relu, ml, kl);
                            for (e, (x, y)) in c.iter().zip(&want).enumerate() {
                                assert!(
                                    x.to_bits() == y.to_bits(),
                                    "{m}x{n}x{k} init {init} relu {relu} rows {lm} steps {lk} \
                                     ({} rows, {} steps live), element {e}: {x} vs {y}",
                                    ms.len(),
                                    ks.len()
                                );
                            }
                        }
                    }
                }
            }
        }
    }
}
