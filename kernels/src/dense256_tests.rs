//! Tests of the AVX2+FMA tiles (`super`): bit-identical to the FMA chain
//! for every shape and epilogue, sparse lists, faer on the SAC update's
//! products, `dot_col`, and no access outside the operands.

use super::*;
use crate::dense::tests::data;
use crate::tile_tests;
use crate::vec256::dot_col;

#[test]
fn bit_identical_to_the_fma_chain_for_every_shape_and_epilogue() {
    if !available() {
        eprintln!("no AVX2+FMA on this CPU: the AVX2 kernel is not used here");
        return;
    }
    // Also widths of exactly one vector, of three, and below one.
    // And outer products (k = 1) of whole vectors and of a tail.
    let more = [
        (64, 8, 64),
        (64, 24, 9),
        (5, 3, 7),
        (9, 24, 1),
        (3, 8, 1),
        (4, 12, 1),
    ];
    // SAFETY: AVX2+FMA detected above.
    unsafe {
        tile_tests::equals_the_fma_chain(gemm, &tile_tests::SHAPES);
        tile_tests::equals_the_fma_chain(gemm, &more);
    }
}

/// Leaving out the rows and steps of A that hold only ±0 changes no bit.
#[test]
fn sparse_tiles_equal_the_fma_chain() {
    if !available() {
        return;
    }
    // SAFETY: AVX2+FMA detected above.
    unsafe { tile_tests::sparse_equals_the_fma_chain(gemm_sparse) };
}

/// As for `dense512`: on the products of the SAC update the tiles equal
/// faer's (which this build used on AVX2 CPUs before the tiles existed)
/// bit for bit, so runs made through faer are reproduced exactly.
#[cfg(feature = "faer")]
#[test]
fn equals_faer_on_the_sac_update_products() {
    if !available() {
        return;
    }
    // SAFETY: AVX2+FMA detected above.
    unsafe { tile_tests::equals_faer_on_the_sac_update_products(gemm) };
}

/// The one-column dot products equal the scalar body's eight partial
/// chains (its `NR == 1` path) bit for bit, for k around multiples of 8
/// and every epilogue.
#[test]
fn dot_col_equals_the_partial_chain_body() {
    if !available() {
        return;
    }
    for (m, k) in [(64, 64), (7, 64), (9, 13), (5, 8), (3, 7), (130, 64)] {
        let a = data(m * k, 11);
        let b = data(k, 12);
        let bias = data(1, 13);
        let sa = Strided {
            data: &a,
            rs: k,
            cs: 1,
        };
        for init in 0..3u8 {
            for relu in [false, true] {
                let it = match init {
                    0 => Init::Zero,
                    1 => Init::Accumulate,
                    _ => Init::Bias(&bias),
                };
                let (mut x, mut y) = (data(m, 14), data(m, 14));
                // SAFETY: AVX2+FMA detected above; the operands hold the shapes.
                unsafe {
                    dot_col(m, k, sa, &b, &mut x, 1, it, relu);
                    crate::dense::gemm_avx2(m, 1, k, sa, &b, 1, &mut y, 1, it, relu);
                }
                assert_eq!(x, y, "{m}x{k} init {init} relu {relu}");
            }
        }
    }
}

/// The tail panels that load whole vectors of B before its last row
/// read nothing past B and nothing of its padding reaches C.
#[cfg(target_os = "linux")]
#[test]
fn tail_panels_read_only_inside_b() {
    if !available() {
        return;
    }
    // SAFETY: AVX2+FMA detected above.
    unsafe { tile_tests::reads_stay_inside_b(gemm) };
}

#[test]
fn leaves_columns_beyond_n_and_rows_beyond_m_alone() {
    if !available() {
        return;
    }
    // Every tail width 1..=7 of one and of two vectors, and none (8, 16).
    let ns: Vec<usize> = (4..=24).collect();
    // SAFETY: AVX2+FMA detected above.
    unsafe { tile_tests::leaves_the_padding_alone(gemm, &ns) };
}
