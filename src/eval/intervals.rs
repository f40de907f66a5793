//! The 95 % confidence intervals of every report (docs/MODEL.md §8): the
//! Wilson score interval of a rate, the normal interval of a mean from
//! Welford sums, and the critical value of a mean over a few seeds
//! (Student's t below 30 samples).
//!
//! * Wilson: (p̂ + z²/2n ± z·sqrt(p̂(1−p̂)/n + z²/4n²)) / (1 + z²/n), z = 1.96;
//! * mean: mean ± 1.96·s/√n with the sample standard deviation s, the sums
//!   accumulated in a fixed order so that a report is deterministic.

/// z of a two-sided 95 % interval: the one normal critical value of every
/// report (Wilson and normal intervals of one evaluation, and intervals
/// across 30 or more seeds).
pub const Z95: f64 = 1.96;

/// Two-sided 95 % quantiles t₀.₉₇₅,df of Student's t for df = 1..=29.
const T975: [f64; 29] = [
    12.706205, 4.302653, 3.182446, 2.776445, 2.570582, 2.446912, 2.364624, 2.306004, 2.262157,
    2.228139, 2.200985, 2.178813, 2.160369, 2.144787, 2.131450, 2.119905, 2.109816, 2.100922,
    2.093024, 2.085963, 2.079614, 2.073873, 2.068658, 2.063899, 2.059539, 2.055529, 2.051831,
    2.048407, 2.045230,
];

/// The 95 % two-sided critical value of a mean of `n` samples: Student's t
/// with n − 1 degrees of freedom for n < 30, [`Z95`] from 30 on; NaN below 2.
pub fn critical_95(n: usize) -> f64 {
    match n {
        0 | 1 => f64::NAN,
        2..=29 => T975[n - 2],
        _ => Z95,
    }
}

/// Welford running mean and variance of one per-episode quantity.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct MeanAcc {
    pub n: u64,
    pub mean: f64,
    m2: f64,
}

impl MeanAcc {
    /// Add one sample.
    pub fn add(&mut self, x: f64) {
        self.n += 1;
        let d = x - self.mean;
        self.mean += d / self.n as f64;
        self.m2 += d * (x - self.mean);
    }

    /// Sample standard deviation (0 for fewer than two samples).
    pub fn std(&self) -> f64 {
        if self.n < 2 {
            0.0
        } else {
            (self.m2 / (self.n - 1) as f64).sqrt()
        }
    }

    /// Normal 95 % interval of the mean.
    pub fn ci95(&self) -> [f64; 2] {
        let h = Z95 * self.std() / (self.n.max(1) as f64).sqrt();
        [self.mean - h, self.mean + h]
    }
}

/// Wilson score 95 % interval of `k` successes in `n` trials (clamped to
/// [0, 1] and widened by rounding error so that it always holds k/n).
pub fn wilson95(k: u64, n: u64) -> [f64; 2] {
    if n == 0 {
        return [0.0, 1.0];
    }
    let (n, p) = (n as f64, k as f64 / n as f64);
    let z2 = Z95 * Z95;
    let denom = 1.0 + z2 / n;
    let centre = (p + z2 / (2.0 * n)) / denom;
    let half = Z95 / denom * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt();
    [
        (centre - half).clamp(0.0, 1.0).min(p),
        (centre + half).clamp(0.0, 1.0).max(p),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wilson_known_values() {
        // 0 of 10: [0, 0.2775]; 5 of 10: [0.2366, 0.7634] (Wilson 1927 formula).
        let [lo, hi] = wilson95(0, 10);
        assert_eq!(lo, 0.0);
        assert!((hi - 0.2775).abs() < 1e-4, "{hi}");
        let [lo, hi] = wilson95(5, 10);
        assert!((lo - 0.2366).abs() < 1e-4 && (hi - 0.7634).abs() < 1e-4);
        let [lo, hi] = wilson95(10, 10);
        assert!(hi == 1.0 && lo < 1.0);
    }

    #[test]
    fn welford_matches_two_pass() {
        let xs = [1.0, 2.5, -3.0, 4.0, 0.5];
        let mut m = MeanAcc::default();
        xs.iter().for_each(|&x| m.add(x));
        let mean = xs.iter().sum::<f64>() / 5.0;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / 4.0;
        assert!((m.mean - mean).abs() < 1e-12 && (m.std() - var.sqrt()).abs() < 1e-12);
        let [lo, hi] = m.ci95();
        assert!((hi - lo - 2.0 * 1.96 * var.sqrt() / 5f64.sqrt()).abs() < 1e-12);
    }
}
