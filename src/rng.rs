//! Explicit randomness: one `Xoshiro256PlusPlus` stream per environment,
//! derived from the run seed by `jump()` (2^128 steps apart), so that streams
//! never overlap and never depend on thread scheduling (STYLE.md §9).

pub use rand_xoshiro::rand_core::{Rng, SeedableRng};
pub use rand_xoshiro::Xoshiro256PlusPlus;

/// `n` independent streams: stream i is the seed's generator jumped i+1 times.
pub fn env_streams(seed: u64, n: usize) -> Vec<Xoshiro256PlusPlus> {
    let mut base = Xoshiro256PlusPlus::seed_from_u64(seed);
    (0..n)
        .map(|_| {
            base.jump();
            base.clone()
        })
        .collect()
}

/// A single stream for a named purpose (e.g. replay sampling), distinct from
/// the environment streams of the same seed.
pub fn purpose_stream(seed: u64, purpose: u64) -> Xoshiro256PlusPlus {
    let mut g = Xoshiro256PlusPlus::seed_from_u64(seed ^ purpose.wrapping_mul(0x9E37_79B9_7F4A_7C15));
    g.long_jump();
    g
}

/// Uniform `f64` in [0, 1) from the top 53 bits.
#[inline]
pub fn uniform(rng: &mut Xoshiro256PlusPlus) -> f64 {
    (rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// Uniform `f64` in [lo, hi).
#[inline]
pub fn uniform_in(rng: &mut Xoshiro256PlusPlus, lo: f64, hi: f64) -> f64 {
    lo + (hi - lo) * uniform(rng)
}

/// Standard normal by the Box–Muller transform (two uniforms, one output).
#[inline]
pub fn normal(rng: &mut Xoshiro256PlusPlus) -> f64 {
    let u1 = 1.0 - uniform(rng); // (0, 1]
    let u2 = uniform(rng);
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn streams_differ_and_repeat() {
        let a = env_streams(7, 3);
        let b = env_streams(7, 3);
        let c = env_streams(8, 3);
        let first = |v: &[Xoshiro256PlusPlus]| v.iter().map(|g| g.clone().next_u64()).collect::<Vec<_>>();
        assert_eq!(first(&a), first(&b));
        assert_ne!(first(&a), first(&c));
        let f = first(&a);
        assert!(f[0] != f[1] && f[1] != f[2]);
    }

    #[test]
    fn normal_moments() {
        let mut g = Xoshiro256PlusPlus::seed_from_u64(1);
        let n = 200_000;
        let xs: Vec<f64> = (0..n).map(|_| normal(&mut g)).collect();
        let mean = xs.iter().sum::<f64>() / n as f64;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64;
        assert!(mean.abs() < 0.01, "{mean}");
        assert!((var - 1.0).abs() < 0.01, "{var}");
    }
}
