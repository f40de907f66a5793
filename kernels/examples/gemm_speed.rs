//! Quick timing of the GEMM shapes of the SAC update (not a test).
use batchsim_kernels::dense::{gemm, Init, Strided};
use std::time::Instant;

fn main() {
    let (m, n, k) = (64usize, 64usize, 64usize);
    let a = vec![0.5f32; m * k];
    let b = vec![0.25f32; k * n];
    let bias = vec![0.1f32; n];
    let mut c = vec![0f32; m * n];
    for (name, rs, cs) in [("fwd", k, 1), ("dW (A^T)", 1, m)] {
        let it = 20000;
        let t = Instant::now();
        for _ in 0..it {
            gemm(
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
            );
            std::hint::black_box(&mut c);
        }
        let s = t.elapsed().as_secs_f64() / it as f64;
        println!(
            "{name}: {:.2} µs, {:.1} GFLOP/s",
            s * 1e6,
            2.0 * (m * n * k) as f64 / s / 1e9
        );
    }
}
