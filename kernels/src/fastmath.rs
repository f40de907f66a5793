//! Branch-free f32 exp, ln, tanh and the sine/cosine pair of Box–Muller, for
//! the policy head and the noise of the fused SAC path.
//!
//! libm's `expf`/`tanhf`/`logf` and f64 `sin_cos` are scalar calls; in one
//! update they ran a few thousand times and took a fifth of the fused path.
//! These are the Cephes single-precision polynomials (S. L. Moshier, *Cephes
//! Math Library*: `expf.c`, `logf.c`, `tanhf.c`, `sinf.c`), written without
//! branches so that the slice loops vectorise (8 lanes under AVX2). Accuracy is
//! a few ulp over the ranges used here (tests below compare with libm).
//! Every operation is a plain IEEE f32 operation, so the result is the same on
//! any x86-64 CPU and for any vector width.

// The coefficients are kept as Cephes prints them.
#![allow(clippy::excessive_precision)]

/// log2(e).
const LOG2E: f32 = std::f32::consts::LOG2_E;
/// ln 2 split into a part exact in f32 and the remainder (Cephes).
const LN2_HI: f32 = 0.693_359_4;
const LN2_LO: f32 = -2.121_944_4e-4;

/// e^x for x in [−87, 88] (inputs are clamped to that range).
#[inline(always)]
pub fn exp(x: f32) -> f32 {
    let x = x.clamp(-87.0, 88.0);
    let n = (x * LOG2E + 0.5).floor();
    let r = x - n * LN2_HI - n * LN2_LO;
    let z = r * r;
    let p = ((((1.987_569_1e-4 * r + 1.398_199_9e-3) * r + 8.333_452e-3) * r + 4.166_579_6e-2) * r
        + 1.666_666_5e-1)
        * r
        + 5.000_000_1e-1;
    let y = p * z + r + 1.0;
    // 2^n through the exponent bits (n in [−126, 127] after the clamp).
    y * f32::from_bits(((n as i32 + 127) as u32) << 23)
}

/// ln x for positive, normal x.
#[inline(always)]
pub fn ln(x: f32) -> f32 {
    let bits = x.to_bits();
    // x = m·2^e with m in [0.5, 1).
    let mut e = ((bits >> 23) & 0xff) as i32 - 126;
    let m = f32::from_bits((bits & 0x007f_ffff) | 0x3f00_0000);
    // Shift m into [√½, √2) so the polynomial argument is small.
    let small = m < std::f32::consts::FRAC_1_SQRT_2;
    e -= small as i32;
    let t = if small { m + m - 1.0 } else { m - 1.0 };
    let z = t * t;
    let mut p = 7.037_683_6e-2;
    for c in [
        -1.151_461e-1,
        1.167_699_9e-1,
        -1.242_014_1e-1,
        1.424_932_3e-1,
        -1.666_805_8e-1,
        2.000_071_4e-1,
        -2.499_999_4e-1,
        3.333_333_1e-1,
    ] {
        p = p * t + c;
    }
    let ef = e as f32;
    let y = p * t * z + ef * LN2_LO - 0.5 * z;
    t + y + ef * LN2_HI
}

/// tanh x.
#[inline(always)]
pub fn tanh(x: f32) -> f32 {
    let z = x.abs();
    // Small |x|: odd polynomial; otherwise 1 − 2/(e^{2|x|} + 1) with the sign of x.
    let s = x * x;
    let small =
        ((((-5.704_988_7e-3 * s + 2.063_908_9e-2) * s - 5.373_971_6e-2) * s + 1.333_144_2e-1) * s
            - 3.333_328_2e-1)
            * s
            * x
            + x;
    let big = (1.0 - 2.0 / (exp(2.0 * z) + 1.0)).copysign(x);
    if z > 0.625 {
        big
    } else {
        small
    }
}

/// (sin θ, cos θ) of θ = 2π·(u − ½) for u in [0, 1): a uniform angle on
/// [−π, π) for Box–Muller.
#[inline(always)]
pub fn sincos_turn(u: f32) -> (f32, f32) {
    // θ = (π/2)·w with w in [−2, 2): quadrant j = round(w), r in [−π/4, π/4].
    let w = 4.0 * u - 2.0;
    let j = (w + 0.5).floor();
    let r = (w - j) * std::f32::consts::FRAC_PI_2;
    let z = r * r;
    let s = ((-1.951_529_6e-4 * z + 8.332_161e-3) * z - 1.666_665_5e-1) * z * r + r;
    let c = ((2.443_315_7e-5 * z - 1.388_731_6e-3) * z + 4.166_664_6e-2) * z * z - 0.5 * z + 1.0;
    // Rotate by j quarter turns: j mod 4 = 0: (s, c); 1: (c, −s); 2: (−s, −c); 3: (−c, s).
    let q = (j as i32) & 3;
    let (s1, c1) = if q & 1 == 1 { (c, -s) } else { (s, c) };
    if q & 2 == 2 {
        (-s1, -c1)
    } else {
        (s1, c1)
    }
}

/// A slice loop compiled three times: for AVX-512 (16 lanes), AVX2 (8) and
/// the baseline, chosen at run time. The loop body is inlined into each
/// (`#[inline(always)]` functions, not a closure, which the compiler may
/// keep out of line and then compile for the baseline alone). Every
/// operation is a plain IEEE f32 operation, so all three give the same bits.
macro_rules! slice_loop {
    ($(#[$doc:meta])* pub fn $name:ident($($arg:ident: $ty:ty),*) $body:block) => {
        $(#[$doc])*
        pub fn $name($($arg: $ty),*) {
            #[inline(always)]
            fn body($($arg: $ty),*) $body
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx512f,avx512vl,avx2")]
                unsafe fn wide($($arg: $ty),*) {
                    body($($arg),*)
                }
                #[target_feature(enable = "avx2")]
                unsafe fn avx2($($arg: $ty),*) {
                    body($($arg),*)
                }
                if std::is_x86_feature_detected!("avx512f")
                    && std::is_x86_feature_detected!("avx512vl")
                {
                    // SAFETY: the CPU has these features.
                    return unsafe { wide($($arg),*) };
                }
                if std::is_x86_feature_detected!("avx2") {
                    // SAFETY: the CPU has AVX2.
                    return unsafe { avx2($($arg),*) };
                }
            }
            body($($arg),*)
        }
    };
}

pub(crate) use slice_loop;

slice_loop! {
    /// x ← e^x over a slice.
    pub fn exp_in_place(x: &mut [f32]) {
        x.iter_mut().for_each(|v| *v = exp(*v))
    }
}

slice_loop! {
    /// x ← tanh x over a slice.
    pub fn tanh_in_place(x: &mut [f32]) {
        x.iter_mut().for_each(|v| *v = tanh(*v))
    }
}

slice_loop! {
    /// x ← ln x over a slice.
    pub fn ln_in_place(x: &mut [f32]) {
        x.iter_mut().for_each(|v| *v = ln(*v))
    }
}

slice_loop! {
    /// Box–Muller over pairs: `u1` in (0, 1] and `u2` in [0, 1) become the two
    /// standard normals √(−2 ln u1)·(cos θ, sin θ), written back into (u1, u2).
    pub fn box_muller_in_place(u1: &mut [f32], u2: &mut [f32]) {
        for (x, y) in u1.iter_mut().zip(u2.iter_mut()) {
            let r = (-2.0 * ln(*x)).sqrt();
            let (s, c) = sincos_turn(*y);
            *x = r * c;
            *y = r * s;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ulps(a: f32, b: f32) -> f32 {
        ((a as f64 - b as f64).abs() / (f32::EPSILON as f64 * (b as f64).abs().max(1e-30))) as f32
    }

    fn grid(lo: f32, hi: f32, n: usize) -> impl Iterator<Item = f32> {
        (0..=n).map(move |i| lo + (hi - lo) * i as f32 / n as f32)
    }

    #[test]
    fn exp_matches_libm() {
        for x in grid(-80.0, 80.0, 100_000) {
            let (a, b) = (exp(x), (x as f64).exp() as f32);
            assert!(ulps(a, b) <= 3.0, "exp({x}) = {a} vs {b}");
        }
        assert_eq!(exp(0.0), 1.0);
    }

    #[test]
    fn ln_matches_libm() {
        for x in grid(1e-6, 4.0, 100_000).chain(grid(1e-30, 1e-20, 1000)) {
            let (a, b) = (ln(x), (x as f64).ln() as f32);
            assert!(
                (a - b).abs() <= 3.0 * f32::EPSILON * b.abs().max(1.0),
                "ln({x}) = {a} vs {b}"
            );
        }
        assert_eq!(ln(1.0), 0.0);
    }

    #[test]
    fn tanh_matches_libm() {
        for x in grid(-12.0, 12.0, 100_000) {
            let (a, b) = (tanh(x), (x as f64).tanh() as f32);
            assert!(
                (a - b).abs() <= 3.0 * f32::EPSILON * b.abs().max(1e-3),
                "tanh({x}) = {a} vs {b}"
            );
        }
        assert_eq!(tanh(100.0), 1.0);
        assert_eq!(tanh(-100.0), -1.0);
    }

    #[test]
    fn sincos_matches_libm() {
        for u in grid(0.0, 0.999_999, 100_000) {
            let th = std::f64::consts::TAU * (u as f64 - 0.5);
            let (s, c) = sincos_turn(u);
            assert!(
                (s as f64 - th.sin()).abs() < 4e-7,
                "sin at u {u}: {s} vs {}",
                th.sin()
            );
            assert!(
                (c as f64 - th.cos()).abs() < 4e-7,
                "cos at u {u}: {c} vs {}",
                th.cos()
            );
        }
    }

    #[test]
    fn slice_versions_equal_scalar_ones() {
        let xs: Vec<f32> = grid(-9.0, 9.0, 1003).collect();
        let mut e = xs.clone();
        exp_in_place(&mut e);
        let mut t = xs.clone();
        tanh_in_place(&mut t);
        let mut l: Vec<f32> = xs.iter().map(|x| x.abs() + 1e-3).collect();
        let l0 = l.clone();
        ln_in_place(&mut l);
        for i in 0..xs.len() {
            assert_eq!(e[i].to_bits(), exp(xs[i]).to_bits());
            assert_eq!(t[i].to_bits(), tanh(xs[i]).to_bits());
            assert_eq!(l[i].to_bits(), ln(l0[i]).to_bits());
        }
        // Box–Muller too (its loop is the longest: it was the one compiled
        // apart from the AVX2 build while it was a closure).
        let u: Vec<f32> = (0..xs.len())
            .map(|i| ((i as f64 * 0.754_877_666) % 1.0) as f32)
            .collect();
        let (mut a, mut b): (Vec<f32>, Vec<f32>) = (u.iter().map(|v| 1.0 - v).collect(), u.clone());
        box_muller_in_place(&mut a, &mut b);
        for i in 0..u.len() {
            let r = (-2.0 * ln(1.0 - u[i])).sqrt();
            let (s, c) = sincos_turn(u[i]);
            assert_eq!(
                (a[i].to_bits(), b[i].to_bits()),
                ((r * c).to_bits(), (r * s).to_bits())
            );
        }
    }

    #[test]
    fn box_muller_gives_standard_normals() {
        // A low-discrepancy grid of (u1, u2): the moments must be those of N(0, 1).
        let n = 200_000;
        let mut u1: Vec<f32> = (0..n).map(|i| (i as f32 + 0.5) / n as f32).collect();
        let mut u2: Vec<f32> = (0..n)
            .map(|i| ((i as f64 * 0.618_033_988_75) % 1.0) as f32)
            .collect();
        box_muller_in_place(&mut u1, &mut u2);
        let all: Vec<f64> = u1.iter().chain(&u2).map(|&x| x as f64).collect();
        let m = all.iter().sum::<f64>() / all.len() as f64;
        let v = all.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / all.len() as f64;
        let k = all.iter().map(|x| (x - m).powi(4)).sum::<f64>() / all.len() as f64 / (v * v);
        assert!(
            m.abs() < 0.01 && (v - 1.0).abs() < 0.01 && (k - 3.0).abs() < 0.05,
            "{m} {v} {k}"
        );
    }
}
