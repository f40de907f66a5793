//! The study's selection rules (docs/MODEL.md §8): which policy of each
//! training seed (or pair of seeds) stands for an approach in Table II —
//! the validated best, the final one, or the paper's rule over pairs — and
//! the sentence the report gives for each.

use super::results::{Protocol, RunResult};
use crate::eval::metrics::Table;
use serde::{Deserialize, Serialize};

/// How a study picks the policy of an approach.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Selection {
    /// Every seed's validated best checkpoint (the one of ≈ 41 with the
    /// fewest collisions and stops on validation traffic, then the highest
    /// mean return).
    ValidatedBest,
    /// Every seed's last checkpoint.
    Final,
    /// The paper's rule: of each pair of training seeds (0 and 1, 2 and 3,
    /// …), the final policy with zero collisions and zero stops on
    /// validation traffic (then the higher validation return).
    #[serde(rename = "paper-rule")]
    Paper,
}

impl Selection {
    pub const ALL: [Selection; 3] = [Selection::ValidatedBest, Selection::Final, Selection::Paper];

    pub fn name(self) -> &'static str {
        match self {
            Selection::ValidatedBest => "validated-best",
            Selection::Final => "final",
            Selection::Paper => "paper-rule",
        }
    }

    /// One sentence for the report, under the protocol `p` (how often and
    /// on how many episodes the runs were validated).
    pub fn description(self, p: &Protocol) -> String {
        match self {
            Selection::ValidatedBest => format!(
                "every training seed's validated best checkpoint (validated every {} steps \
                 on {} episodes of validation traffic: fewest collisions + stops, then \
                 highest mean return)",
                spaced(p.validate_every),
                spaced(p.validate_episodes)
            ),
            Selection::Final => {
                "every training seed's final checkpoint (the end of its training)".into()
            }
            Selection::Paper => "the paper's rule: of each pair of training seeds (0–1, 2–3, …) \
                 the final policy with zero collisions and zero stops on validation traffic \
                 (then the higher validation return); an unpaired last seed is left out"
                .into(),
        }
    }
}

/// A count with its thousands apart, as the report writes them (25 000).
fn spaced(n: u64) -> String {
    let digits = n.to_string();
    let mut out = String::new();
    for (i, c) in digits.chars().enumerate() {
        if i > 0 && (digits.len() - i).is_multiple_of(3) {
            out.push(' ');
        }
        out.push(c);
    }
    out
}

/// A selected policy: the seed (or pair) key, its test table and, for
/// seq-accel, its table without limits.
pub struct Chosen<'a> {
    pub key: u64,
    pub seed: u64,
    pub table: &'a Table,
    pub no_limits: Option<&'a Table>,
}

/// The policies `sel` picks from `runs` (one approach and reward, in seed order).
pub fn choose<'a>(runs: &[&'a RunResult], sel: Selection) -> Vec<Chosen<'a>> {
    let pick = |r: &'a RunResult, key: u64, best: bool| Chosen {
        key,
        seed: r.seed,
        table: if best { &r.best.table } else { &r.last.table },
        no_limits: if best {
            &r.nolimits_best
        } else {
            &r.nolimits_last
        }
        .as_ref()
        .map(|e| &e.table),
    };
    match sel {
        Selection::ValidatedBest => runs.iter().map(|r| pick(r, r.seed, true)).collect(),
        Selection::Final => runs.iter().map(|r| pick(r, r.seed, false)).collect(),
        Selection::Paper => runs
            .chunks_exact(2)
            .enumerate()
            .map(|(k, pair)| pick(paper_choice(pair[0], pair[1]), k as u64, false))
            .collect(),
    }
}

/// The paper's choice of two runs: zero validation failures first, then
/// fewer failures, then the higher validation return; the first on a tie.
pub fn paper_choice<'a>(a: &'a RunResult, b: &'a RunResult) -> &'a RunResult {
    let score = |r: &RunResult| match r.last_validation {
        Some((_, failures, ret)) => (failures == 0, u64::MAX - failures, ret),
        None => (false, 0, f64::NEG_INFINITY),
    };
    let (sa, sb) = (score(a), score(b));
    let b_better = (sb.0, sb.1) > (sa.0, sa.1) || ((sb.0, sb.1) == (sa.0, sa.1) && sb.2 > sa.2);
    if b_better {
        b
    } else {
        a
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_are_spaced_by_thousands() {
        let s: Vec<String> = [0, 999, 1000, 25_000, 1_234_567].map(spaced).into();
        assert_eq!(s, ["0", "999", "1 000", "25 000", "1 234 567"]);
    }
}
