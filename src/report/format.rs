//! The one number formatter of batchsim's tables: about four significant
//! digits for any quantity, rates in percent with two decimals, and
//! `value [lo, hi]` cells for a figure with its 95 % interval.

use crate::eval::metrics::Kind;

/// `x` with about four significant digits (`0.01123`, `123.5`, `-0.5000`);
/// empty for a non-finite number.
pub fn sig4(x: f64) -> String {
    if !x.is_finite() {
        return String::new();
    }
    if x == 0.0 {
        return "0".into();
    }
    let decimals = (3 - x.abs().log10().floor() as i32).clamp(0, 8) as usize;
    format!("{x:.decimals$}")
}

/// A metric's value: rates as `12.34 %`, everything else by [`sig4`].
pub fn value(kind: Kind, x: f64) -> String {
    match kind {
        Kind::Rate => format!("{:.2} %", 100.0 * x),
        Kind::Count if x.fract() == 0.0 => format!("{x:.0}"),
        _ => sig4(x),
    }
}

/// `value [lo, hi]`, or the value alone without an interval.
pub fn with_interval(kind: Kind, x: f64, ci: Option<[f64; 2]>) -> String {
    match ci {
        Some([lo, hi]) => format!(
            "{} [{}, {}]",
            value(kind, x),
            value(kind, lo),
            value(kind, hi)
        ),
        None => value(kind, x),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_keep_four_significant_digits() {
        assert_eq!(sig4(0.011234), "0.01123");
        assert_eq!(sig4(123.456), "123.5");
        assert_eq!(sig4(-0.5), "-0.5000");
        assert_eq!(sig4(12345.6), "12346");
        assert_eq!(sig4(f64::NAN), "");
    }

    #[test]
    fn rates_in_percent_and_intervals() {
        assert_eq!(value(Kind::Rate, 0.12345), "12.35 %");
        assert_eq!(value(Kind::Count, 12800.0), "12800");
        assert_eq!(
            with_interval(Kind::Mean, 0.0112, Some([0.0101, 0.0123])),
            "0.01120 [0.01010, 0.01230]"
        );
        assert_eq!(with_interval(Kind::Rate, 0.5, None), "50.00 %");
    }
}
