//! Quick timing of the GEMM shapes of the SAC update (not a test): the
//! dense 64 × 64 × 64 products, and the same with dead units left out
//! (`gemm_sparse`: 54 of 64 steps along k, as a forward pass over a layer
//! with 10 dead inputs; 50 of 64 rows, as a weight gradient of a layer with
//! 14 dead outputs), with GFLOP/s counted over the work actually done.
use batchsim_kernels::dense::{gemm_sparse, Init, Strided};
use std::time::Instant;

/// A case: name, A's strides, the row list and the step list.
type Case<'a> = (&'a str, usize, usize, Option<&'a [u32]>, Option<&'a [u32]>);

fn main() {
    let (m, n, k) = (64usize, 64usize, 64usize);
    let a = vec![0.5f32; m * k];
    let b = vec![0.25f32; k * n];
    let bias = vec![0.1f32; n];
    let mut c = vec![0f32; m * n];
    let steps: Vec<u32> = (0..k as u32).filter(|p| p % 6 != 5).take(54).collect();
    let rows: Vec<u32> = (0..m as u32).filter(|r| r % 9 != 4).take(50).collect();
    let cases: [Case; 4] = [
        ("fwd", k, 1, None, None),
        ("fwd, 54 of 64 steps", k, 1, None, Some(&steps)),
        ("dW (A^T)", 1, m, None, None),
        ("dW (A^T), 50 of 64 rows", 1, m, Some(&rows), None),
    ];
    for (name, rs, cs, ms, ks) in cases {
        let it = 20000;
        let t = Instant::now();
        for _ in 0..it {
            gemm_sparse(
                m,
                n,
                k,
                Strided { data: &a, rs, cs },
                &b,
                n,
                &mut c,
                n,
                Init::Bias(&bias),
                true,
                ms,
                ks,
            );
            std::hint::black_box(&mut c);
        }
        let s = t.elapsed().as_secs_f64() / it as f64;
        let work = ms.map_or(m, |l| l.len()) * n * ks.map_or(k, |l| l.len());
        println!(
            "{name}: {:.2} µs, {:.1} GFLOP/s",
            s * 1e6,
            2.0 * work as f64 / s / 1e9
        );
    }
}
