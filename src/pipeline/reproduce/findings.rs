//! The paper's results section (its Section VI-C and Table II), claim by
//! claim, against a study's measurements, with a verdict by the rule in
//! [`RULE`]: a band of values the paper's own figures allow, compared with
//! our 95 % interval (equivalence and difference at once, as two one-sided
//! tests would), or, for a claim about order, the sign of a paired
//! difference's interval.

use super::results::{relative_pct, Estimate};
use super::selection::{Chosen, Selection};
use crate::eval::intervals::wilson95;
use crate::eval::metrics::Table;
use crate::Approach;
use serde::{Deserialize, Serialize};

/// The verdict rule, as written into the report.
pub const RULE: [&str; 5] = [
    "Our interval: for a rate, the union of the Student-t 95 % interval of the per-seed rates \
     and the Wilson 95 % interval of all test episodes pooled; for a mean (cost, jerk), the \
     Student-t 95 % interval across training seeds; for a comparison of two approaches, the \
     Student-t interval of the per-seed differences (paired: the same seed index sees the \
     same test traffic). Across-seed intervals need at least two seeds.",
    "The paper's band: for a rate, the paper's own Wilson 95 % interval of its count in its \
     test episodes (12 831 co-opt, 12 668 seq-power, 12 835 seq-accel), widened by 20 % of \
     the paper's figure on each side (a single published policy does not show the spread \
     between training seeds); for a rate of zero, [0, 1.2 × that interval's upper end]; for \
     a printed cost or jerk, every value that rounds to it; for a ratio of two printed \
     figures, every ratio of values that round to them.",
    "Reproduced: our interval lies inside the band. Not reproduced: our interval lies \
     entirely outside it. Not resolved at this number of seeds: our interval straddles an \
     edge of the band (more seeds would decide), or no interval exists.",
    "A claim about order (A burns more fuel than B; a cost is negative) is reproduced when \
     the interval lies on the claimed side of zero, not reproduced when it lies on the other \
     side, not resolved when it contains zero.",
    "Absolute costs depend on the PHEV parameter set, which the paper does not publish \
     (docs/MODEL.md §10–11); the relative claims are the ones that should carry over.",
];

/// A claim's verdict.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Verdict {
    Reproduced,
    NotReproduced,
    NotResolved,
}

impl Verdict {
    pub fn text(self) -> &'static str {
        match self {
            Verdict::Reproduced => "reproduced",
            Verdict::NotReproduced => "not reproduced",
            Verdict::NotResolved => "not resolved at this number of seeds",
        }
    }
}

/// Band rule: `ours` against the paper's `band`.
pub fn band_verdict(ours: Option<[f64; 2]>, band: [f64; 2]) -> Verdict {
    match ours {
        None => Verdict::NotResolved,
        Some([lo, hi]) if lo >= band[0] && hi <= band[1] => Verdict::Reproduced,
        Some([lo, hi]) if hi < band[0] || lo > band[1] => Verdict::NotReproduced,
        Some(_) => Verdict::NotResolved,
    }
}

/// Order rule: the claim "the quantity is above zero".
pub fn positive_verdict(ours: Option<[f64; 2]>) -> Verdict {
    match ours {
        Some([lo, _]) if lo > 0.0 => Verdict::Reproduced,
        Some([_, hi]) if hi < 0.0 => Verdict::NotReproduced,
        _ => Verdict::NotResolved,
    }
}

/// The band of a rate `p` the paper measured in `n` episodes.
pub fn rate_band(p: f64, n: u64) -> [f64; 2] {
    let [lo, hi] = wilson95((p * n as f64).round() as u64, n);
    if p == 0.0 {
        [0.0, 1.2 * hi]
    } else {
        [(lo - 0.2 * p).max(0.0), (hi + 0.2 * p).min(1.0)]
    }
}

/// Every value that rounds to `v` printed with `decimals` decimals.
pub fn rounding_band(v: f64, decimals: i32) -> [f64; 2] {
    let h = 0.5 * 10f64.powi(-decimals);
    [v - h, v + h]
}

/// Every `(a / b − 1)·100` [%] of values that round to `a` and `b`.
pub fn ratio_band(a: f64, b: f64, decimals: i32) -> [f64; 2] {
    let ([a0, a1], [b0, b1]) = (rounding_band(a, decimals), rounding_band(b, decimals));
    [100.0 * (a0 / b1 - 1.0), 100.0 * (a1 / b0 - 1.0)]
}

/// Test episodes of the paper's Table II.
fn paper_episodes(a: Approach) -> u64 {
    match a {
        Approach::CoOpt => 12_831,
        Approach::SeqPower => 12_668,
        Approach::SeqAccel => 12_835,
    }
}

/// One claim checked.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Finding {
    pub claim: String,
    /// The paper's figure, as it prints it.
    pub paper: String,
    /// Our point estimate, our 95 % interval, and the band (none for order claims).
    pub value: f64,
    pub interval: Option<[f64; 2]>,
    pub band: Option<[f64; 2]>,
    /// How to show the numbers: "%" (rates ×100), "pct" (already in %), "USD", "m/s³".
    pub unit: String,
    pub verdict: Verdict,
}

/// The findings of one selection rule.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct FindingSet {
    pub selection: Selection,
    pub findings: Vec<Finding>,
}

/// A rate of the chosen policies: pooled point, union interval.
fn rate(chosen: &[Chosen<'_>], f: fn(&Table) -> (u64, u64)) -> (f64, Option<[f64; 2]>) {
    let (k, n) = chosen.iter().fold((0, 0), |(k, n), c| {
        let (a, b) = f(c.table);
        (k + a, n + b)
    });
    let pooled = wilson95(k, n);
    let per_seed: Vec<f64> = chosen
        .iter()
        .map(|c| {
            let (a, b) = f(c.table);
            a as f64 / b.max(1) as f64
        })
        .collect();
    let hull = match Estimate::of(&per_seed).ci95 {
        Some([lo, hi]) => [lo.min(pooled[0]).max(0.0), hi.max(pooled[1]).min(1.0)],
        None => pooled,
    };
    (k as f64 / n.max(1) as f64, (n > 0).then_some(hull))
}

/// The same, but for the chosen policies' tables without limits.
fn no_limits<'a>(chosen: &[Chosen<'a>]) -> Option<Vec<Chosen<'a>>> {
    chosen
        .iter()
        .map(|c| {
            c.no_limits.map(|t| Chosen {
                key: c.key,
                seed: c.seed,
                table: t,
                no_limits: None,
            })
        })
        .collect()
}

struct Ctx<'a, 'b> {
    chosen: &'b [(Approach, Vec<Chosen<'a>>)],
    out: Vec<Finding>,
}

impl Ctx<'_, '_> {
    fn of(&self, a: Approach) -> Option<&[Chosen<'_>]> {
        self.chosen
            .iter()
            .find(|(x, c)| *x == a && !c.is_empty())
            .map(|(_, c)| &c[..])
    }

    fn push(
        &mut self,
        claim: String,
        paper: String,
        v: (f64, Option<[f64; 2]>),
        band: Option<[f64; 2]>,
        unit: &str,
    ) {
        let verdict = match band {
            Some(b) => band_verdict(v.1, b),
            None => positive_verdict(v.1),
        };
        self.out.push(Finding {
            claim,
            paper,
            value: v.0,
            interval: v.1,
            band,
            unit: unit.into(),
            verdict,
        });
    }

    /// A rate claim "≈ p" (or zero) about `a`.
    fn rate(&mut self, a: Approach, claim: &str, p: f64, f: fn(&Table) -> (u64, u64)) {
        if let Some(c) = self.of(a) {
            let v = rate(c, f);
            let band = rate_band(p, paper_episodes(a));
            self.push(
                claim.into(),
                format!("{:.2} %", 100.0 * p),
                v,
                Some(band),
                "%",
            );
        }
    }

    /// A relative claim "(a / b − 1) ≈ paper" with the band of printed figures.
    fn relative(
        &mut self,
        a: Approach,
        b: Approach,
        claim: &str,
        printed: (f64, f64, i32),
        value: fn(&Table) -> f64,
    ) {
        if let (Some(ca), Some(cb)) = (self.of(a), self.of(b)) {
            let e = relative_pct(ca, cb, value);
            let (pa, pb, d) = printed;
            let paper = format!("{:+.0} %", 100.0 * (pa / pb - 1.0));
            self.push(
                claim.into(),
                paper,
                (e.mean, e.ci95),
                Some(ratio_band(pa, pb, d)),
                "pct",
            );
        }
    }

    /// An order claim "a's `value` exceeds b's" (paired by seed).
    fn above(
        &mut self,
        a: Approach,
        b: Approach,
        claim: &str,
        paper: &str,
        value: fn(&Table) -> f64,
    ) {
        if let (Some(ca), Some(cb)) = (self.of(a), self.of(b)) {
            let d: Vec<f64> = ca
                .iter()
                .filter_map(|x| {
                    cb.iter()
                        .find(|y| y.key == x.key)
                        .map(|y| value(x.table) - value(y.table))
                })
                .collect();
            let e = Estimate::of(&d);
            self.push(claim.into(), paper.into(), (e.mean, e.ci95), None, "USD");
        }
    }

    /// A mean claim about `a` against a band.
    fn mean(
        &mut self,
        a: Approach,
        claim: &str,
        paper: &str,
        band: [f64; 2],
        value: fn(&Table) -> f64,
        unit: &str,
    ) {
        if let Some(c) = self.of(a) {
            let xs: Vec<f64> = c.iter().map(|x| value(x.table)).collect();
            let e = Estimate::of(&xs);
            self.push(
                claim.into(),
                paper.into(),
                (e.mean, e.ci95),
                Some(band),
                unit,
            );
        }
    }
}

/// Every claim of the paper's results section, checked on `chosen`.
pub fn check(sel: Selection, chosen: &[(Approach, Vec<Chosen<'_>>)]) -> FindingSet {
    use Approach::{CoOpt, SeqAccel, SeqPower};
    let mut cx = Ctx {
        chosen,
        out: Vec::new(),
    };
    let sat = |t: &Table| (t.counts.saturated, t.episodes);
    let col = |t: &Table| (t.counts.collision, t.episodes);
    cx.rate(CoOpt, "co-opt never saturates the power limits", 0.0, sat);
    cx.rate(
        SeqPower,
        "seq-power never saturates the power limits",
        0.0,
        sat,
    );
    cx.rate(
        SeqAccel,
        "seq-accel saturates in ≈ 25 % of episodes",
        0.25,
        sat,
    );
    cx.rate(CoOpt, "co-opt never collides", 0.0, col);
    cx.rate(SeqPower, "seq-power never collides", 0.0, col);
    cx.rate(
        SeqAccel,
        "seq-accel collides in ≈ 0.08 % of episodes",
        10.0 / 12_835.0,
        col,
    );
    if let Some(nl) = cx.of(SeqAccel).and_then(no_limits) {
        let v = rate(&nl, col);
        let band = rate_band(0.0, paper_episodes(SeqAccel));
        cx.push(
            "seq-accel without power limits does not collide".into(),
            "0.00 %".into(),
            v,
            Some(band),
            "%",
        );
    }
    let cost = |t: &Table| t.cost_combined_usd;
    let fuel = |t: &Table| t.cost_fuel_usd;
    let jerk = |t: &Table| t.avg_jerk;
    cx.relative(
        CoOpt,
        SeqPower,
        "co-opt's combined cost is below seq-power's",
        (0.011, 0.012, 3),
        cost,
    );
    cx.relative(
        SeqAccel,
        SeqPower,
        "seq-accel's combined cost is below seq-power's",
        (0.011, 0.012, 3),
        cost,
    );
    cx.relative(
        CoOpt,
        SeqAccel,
        "co-opt's combined cost about equals seq-accel's",
        (0.011, 0.011, 3),
        cost,
    );
    cx.above(
        CoOpt,
        SeqPower,
        "co-opt burns more fuel than seq-power",
        "0.013 vs 0.010 USD",
        fuel,
    );
    cx.above(
        CoOpt,
        SeqAccel,
        "co-opt burns more fuel than seq-accel",
        "0.013 vs 0.009 USD",
        fuel,
    );
    if let Some(c) = cx.of(CoOpt) {
        // "Negative electricity cost" as an order claim on −cost.
        let xs: Vec<f64> = c.iter().map(|x| -x.table.cost_electricity_usd).collect();
        let e = Estimate::of(&xs);
        let claim = "co-opt recharges the battery (negative electricity cost; shown as −cost)";
        cx.push(
            claim.into(),
            "−0.002 USD".into(),
            (e.mean, e.ci95),
            None,
            "USD",
        );
    }
    cx.relative(
        CoOpt,
        SeqPower,
        "co-opt is jerkier than seq-power",
        (1.0, 0.9, 1),
        jerk,
    );
    cx.relative(
        SeqAccel,
        SeqPower,
        "seq-accel is smoother than seq-power",
        (0.8, 0.9, 1),
        jerk,
    );
    for (a, paper) in [(CoOpt, 1.0), (SeqPower, 0.9), (SeqAccel, 0.8)] {
        let claim = format!("{a}'s average jerk is at most 1 m/s³");
        cx.mean(a, &claim, &format!("{paper:.1}"), [0.0, 1.05], jerk, "m/s³");
    }
    let behind = |t: &Table| (t.counts.merge_behind, t.episodes);
    let stop = |t: &Table| (t.counts.stop, t.episodes);
    let ahead = |t: &Table| (t.counts.merge_ahead_p1, t.episodes);
    for (a, p) in [(CoOpt, 0.075), (SeqPower, 0.087), (SeqAccel, 0.069)] {
        cx.rate(
            a,
            &format!("{a} merges behind in ≈ {:.1} % of episodes", 100.0 * p),
            p,
            behind,
        );
    }
    for a in [CoOpt, SeqPower, SeqAccel] {
        cx.rate(a, &format!("{a} never stops"), 0.0, stop);
    }
    for a in [CoOpt, SeqPower, SeqAccel] {
        if let Some(c) = cx.of(a) {
            let v = rate(c, ahead);
            let claim = format!("{a} merges ahead of p1 in < 0.01 % of episodes");
            cx.push(claim, "< 0.01 %".into(), v, Some([0.0, 1e-4]), "%");
        }
    }
    FindingSet {
        selection: sel,
        findings: cx.out,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn band_rule_has_three_outcomes() {
        let band = [0.2, 0.3];
        assert_eq!(band_verdict(Some([0.22, 0.28]), band), Verdict::Reproduced);
        assert_eq!(band_verdict(Some([0.2, 0.3]), band), Verdict::Reproduced);
        assert_eq!(
            band_verdict(Some([0.31, 0.4]), band),
            Verdict::NotReproduced
        );
        assert_eq!(
            band_verdict(Some([0.05, 0.19]), band),
            Verdict::NotReproduced
        );
        assert_eq!(band_verdict(Some([0.15, 0.25]), band), Verdict::NotResolved);
        assert_eq!(band_verdict(Some([0.1, 0.5]), band), Verdict::NotResolved);
        assert_eq!(band_verdict(None, band), Verdict::NotResolved);
    }

    #[test]
    fn order_rule_reads_the_sign_of_the_interval() {
        assert_eq!(positive_verdict(Some([0.1, 0.3])), Verdict::Reproduced);
        assert_eq!(positive_verdict(Some([-0.3, -0.1])), Verdict::NotReproduced);
        assert_eq!(positive_verdict(Some([-0.1, 0.1])), Verdict::NotResolved);
        assert_eq!(positive_verdict(None), Verdict::NotResolved);
    }

    #[test]
    fn bands_from_the_papers_figures() {
        // 0 of 12 831: Wilson upper 1.96²/(12 831 + 1.96²) = 2.994e-4, × 1.2.
        let [lo, hi] = rate_band(0.0, 12_831);
        assert_eq!(lo, 0.0);
        assert!((hi - 1.2 * 2.9932e-4).abs() < 1e-7, "{hi}");
        // 25 % of 12 835 ± 5 points.
        let [lo, hi] = rate_band(0.25, 12_835);
        assert!(lo < 0.2 && lo > 0.19 && hi > 0.30 && hi < 0.31, "{lo} {hi}");
        // 0.011 vs 0.012 at three decimals: [0.0105/0.0125 − 1, 0.0115/0.0115 − 1].
        let [lo, hi] = ratio_band(0.011, 0.012, 3);
        assert!((lo + 16.0).abs() < 1e-9 && hi.abs() < 1e-9, "{lo} {hi}");
        let [lo, hi] = ratio_band(1.0, 0.9, 1);
        assert!(lo.abs() < 1e-9 && (hi - 100.0 * (1.05 / 0.85 - 1.0)).abs() < 1e-9);
        let [lo, hi] = rounding_band(0.9, 1);
        assert!((lo - 0.85).abs() < 1e-12 && (hi - 0.95).abs() < 1e-12);
    }
}
