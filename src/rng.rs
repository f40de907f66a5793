//! Explicit randomness: one `Xoshiro256PlusPlus` stream per environment,
//! derived from the run seed by `jump()` (2^128 steps apart), so that streams
//! never overlap and never depend on thread scheduling (docs/DESIGN.md, random streams).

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

/// The purpose tags of [`purpose_stream`] and the other seed derivations:
/// every stream of a run that is not an environment's is named here, so that
/// no two uses share a stream by accident.
pub mod tag {
    /// The trainer's uniform-random actions before `sac.learning_starts`.
    pub const WARMUP_ACTIONS: u64 = 0xa11d;
    /// The learner's own draws (policy noise in updates and acting).
    pub const LEARNER: u64 = 0xac7;
    /// Minibatch indices of the replay buffer.
    pub const REPLAY: u64 = 0x5e91a7;
    /// Initial weights of the networks.
    pub const NET_INIT: u64 = 0x1417_1a11;
    /// XORed into the seed of the built-in `random` policy.
    pub const RANDOM_POLICY: u64 = 0x5EED;
    /// Added to a run seed for its validation traffic (2³²: test seeds are
    /// small integers, so the two never meet).
    pub const VALIDATION_SEED_OFFSET: u64 = 1 << 32;
}

/// Seed of the validation traffic of a run with seed `run_seed`.
pub fn validation_seed(run_seed: u64) -> u64 {
    run_seed.wrapping_add(tag::VALIDATION_SEED_OFFSET)
}

/// A single stream for a named purpose (e.g. replay sampling), distinct from
/// the environment streams of the same seed.
pub fn purpose_stream(seed: u64, purpose: u64) -> Xoshiro256PlusPlus {
    let mut g =
        Xoshiro256PlusPlus::seed_from_u64(seed ^ purpose.wrapping_mul(0x9E37_79B9_7F4A_7C15));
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
    let (u1, u2) = box_muller_uniforms(rng);
    box_muller(u1, u2)
}

/// The two uniforms [`normal`] consumes: u1 in (0, 1], u2 in [0, 1).
#[inline]
pub fn box_muller_uniforms(rng: &mut Xoshiro256PlusPlus) -> (f64, f64) {
    let u1 = 1.0 - uniform(rng);
    let u2 = uniform(rng);
    (u1, u2)
}

/// Box–Muller with the C library's `log` and `cos`: the reference values.
#[inline]
pub fn box_muller(u1: f64, u2: f64) -> f64 {
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// Box–Muller with polynomial `log` and `cos` ([`ln_unit`], [`cos_tau`]),
/// within [`BOX_MULLER_APPROX_ERR`]·(|z| + 1) of [`box_muller`]. Callers that
/// need the reference's exact bits use it only for decisions that this error
/// cannot change (`ArrivalParams::draw_speed_factor`).
#[inline]
pub fn box_muller_approx(u1: f64, u2: f64) -> f64 {
    (-2.0 * ln_unit(u1)).sqrt() * cos_tau(u2)
}

/// A bound on |[`box_muller_approx`] − [`box_muller`]| / (|z| + 1), with a
/// wide margin over what the tests measure (≈ 1e-15).
pub const BOX_MULLER_APPROX_ERR: f64 = 1e-12;

/// ln u for u in (0, 1]: u = m·2^e with m in [√½, √2), ln m = 2 atanh(s),
/// s = (m − 1)/(m + 1), |s| ≤ 0.172, by its series to s¹⁷ (truncation
/// below 2e-15 relative). Plain multiplies and adds, no FMA, so it gives
/// the same bits in every build.
#[inline]
pub fn ln_unit(u: f64) -> f64 {
    let bits = u.to_bits();
    let mut e = ((bits >> 52) & 0x7ff) as i64 - 1023;
    let mut m = f64::from_bits((bits & 0x000f_ffff_ffff_ffff) | 0x3ff0_0000_0000_0000);
    if m > std::f64::consts::SQRT_2 {
        m *= 0.5;
        e += 1;
    }
    let s = (m - 1.0) / (m + 1.0);
    let p = horner(
        s * s,
        &[
            1.0,
            1.0 / 3.0,
            1.0 / 5.0,
            1.0 / 7.0,
            1.0 / 9.0,
            1.0 / 11.0,
            1.0 / 13.0,
            1.0 / 15.0,
            1.0 / 17.0,
        ],
    );
    e as f64 * std::f64::consts::LN_2 + 2.0 * s * p
}

/// cos(2π·u) for u in [0, 1): 4u = q + r with q the nearest integer and
/// |r| ≤ ½ (exact), x = r·π/2, then ±cos x or ±sin x by the quadrant, each
/// by its Taylor polynomial on |x| ≤ π/4 (cos to x¹⁴, sin to x¹⁵;
/// truncation below 1.1e-15).
#[inline]
pub fn cos_tau(u: f64) -> f64 {
    let w = 4.0 * u;
    let q = (w + 0.5) as i64; // w ≥ 0: round to nearest
    let x = (w - q as f64) * std::f64::consts::FRAC_PI_2;
    let t = x * x;
    // 1 − x²/2! + x⁴/4! − … − x¹⁴/14!, and x − x³/3! + … − x¹⁵/15!.
    let cos = horner(
        t,
        &[
            1.0,
            -0.5,
            1.0 / 24.0,
            -1.0 / 720.0,
            1.0 / 40_320.0,
            -1.0 / 3_628_800.0,
            1.0 / 479_001_600.0,
            -1.0 / 87_178_291_200.0,
        ],
    );
    let s = horner(
        t,
        &[
            -1.0 / 6.0,
            1.0 / 120.0,
            -1.0 / 5_040.0,
            1.0 / 362_880.0,
            -1.0 / 39_916_800.0,
            1.0 / 6_227_020_800.0,
            -1.0 / 1_307_674_368_000.0,
        ],
    );
    let sin = x + x * t * s;
    match q & 3 {
        0 => cos,
        1 => -sin,
        2 => -cos,
        _ => sin,
    }
}

/// `c[0] + t·(c[1] + t·(c[2] + …))`, innermost first (Horner's rule with
/// plain multiplies and adds, unrolled for a constant `c`).
#[inline(always)]
fn horner(t: f64, c: &[f64]) -> f64 {
    let (&last, rest) = c.split_last().expect("a coefficient");
    rest.iter().rev().fold(last, |acc, &a| a + t * acc)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn streams_differ_and_repeat() {
        let a = env_streams(7, 3);
        let b = env_streams(7, 3);
        let c = env_streams(8, 3);
        let first =
            |v: &[Xoshiro256PlusPlus]| v.iter().map(|g| g.clone().next_u64()).collect::<Vec<_>>();
        assert_eq!(first(&a), first(&b));
        assert_ne!(first(&a), first(&c));
        let f = first(&a);
        assert!(f[0] != f[1] && f[1] != f[2]);
    }

    /// The polynomial `log` and `cos` against the C library's, over random
    /// and edge arguments; the bound the fast speed-factor draw relies on.
    #[test]
    fn polynomial_ln_and_cos_match_libm() {
        let mut g = Xoshiro256PlusPlus::seed_from_u64(11);
        let mut us: Vec<f64> = (0..400_000).map(|_| uniform(&mut g)).collect();
        // Tiny arguments (ln's whole exponent range of 1 − uniform), the
        // quadrant edges (r = ±½) and the √2 split.
        us.extend((1..=53).map(|k| (0.5f64).powi(k)));
        us.extend([
            0.0,
            0.125,
            0.25,
            0.375,
            0.5,
            0.625,
            0.75,
            0.875,
            1.0 - f64::EPSILON / 2.0,
        ]);
        let (mut e_ln, mut e_cos, mut e_z) = (0.0f64, 0.0f64, 0.0f64);
        for &u in &us {
            let u1 = 1.0 - u;
            let u1 = if u1 > 0.0 { u1 } else { f64::MIN_POSITIVE };
            let l = u1.ln();
            e_ln = e_ln.max((ln_unit(u1) - l).abs() / l.abs().max(1e-300));
            if u < 1.0 {
                e_cos = e_cos.max((cos_tau(u) - (std::f64::consts::TAU * u).cos()).abs());
                let z = box_muller(u1, u);
                e_z = e_z.max((box_muller_approx(u1, u) - z).abs() / (z.abs() + 1.0));
            }
        }
        // ln's split at m = √2, in every binade.
        for k in 0..60 {
            let r = std::f64::consts::FRAC_1_SQRT_2 * (0.5f64).powi(k);
            for u1 in [r.next_down(), r, r.next_up()] {
                let l = u1.ln();
                e_ln = e_ln.max((ln_unit(u1) - l).abs() / l.abs());
            }
        }
        assert!(ln_unit(1.0) == 0.0 && cos_tau(0.0) == 1.0);
        assert!(e_ln < 1e-14, "ln relative error {e_ln:e}");
        assert!(e_cos < 1e-14, "cos absolute error {e_cos:e}");
        assert!(
            e_z < BOX_MULLER_APPROX_ERR / 100.0,
            "Box–Muller error {e_z:e}"
        );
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
