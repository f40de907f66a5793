//! Episode traces (docs/MODEL.md §9, paper Figs. 5–6): every step of one episode
//! of one environment, as recorded by `BatchEnv::record_info`, and the CSV
//! they are written to.
//!
//! [`record_episode`] runs environment 0 of `BatchEnv::new(cfg, 1, seed)` —
//! the same stream as environment 0 of an evaluation with that seed — and
//! keeps the first episode that matches a [`Select`]ion, buffering the
//! current episode's rows until it ends. CSV columns: t \[s], d \[m], v [m/s],
//! a [m/s²], j [m/s³], p_d, p_eng, p_mg, p_fbk, p_b \[W], soc, c, cost_fuel,
//! cost_elec [USD per step], d/v of p2, p1, f1, f2, saturated (0/1),
//! a_demand [m/s²] (seq-accel's demanded acceleration; NaN otherwise), the
//! reward terms and their sum, outcome ("running" until the last row).

use crate::env::{BatchEnv, EpisodeStats, Outcome, StepInfo};
use crate::policy::Policy;
use crate::vecenv::VecEnv;
use crate::{Config, Error, Result};
use std::io::Write;
use std::path::Path;

/// One condition an episode can be selected by.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// Successful, and the initial first follower f1 was ahead at d = 0.
    MergeBehind,
    /// Successful, and the order p1 – merging vehicle – f1 was kept at d = 0.
    MergeAhead,
    /// At least one power-limit saturated step.
    Saturated,
    /// Ended in a collision.
    Collision,
}

impl Kind {
    /// Every kind, in the order of names.
    pub const ALL: [Kind; 4] = [
        Kind::MergeBehind,
        Kind::MergeAhead,
        Kind::Saturated,
        Kind::Collision,
    ];

    /// The name on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Kind::MergeBehind => "merge-behind",
            Kind::MergeAhead => "merge-ahead",
            Kind::Saturated => "saturated",
            Kind::Collision => "collision",
        }
    }

    fn matches(self, s: &EpisodeStats) -> bool {
        let success = s.outcome == Outcome::Success;
        match self {
            Kind::MergeBehind => success && s.merge_behind,
            Kind::MergeAhead => success && s.reached_merge && !s.merge_behind && !s.merge_ahead_p1,
            Kind::Saturated => s.saturated_steps > 0,
            Kind::Collision => s.outcome == Outcome::Collision,
        }
    }
}

/// Which episode a trace shows: the first episode that is of every kind
/// selected (`any`: the first episode).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Select {
    /// `kinds[k]` for `Kind::ALL[k]`.
    kinds: [bool; 4],
}

impl Select {
    /// Accepted names, for error messages.
    pub const NAMES: &'static str = "any, or one or more of merge-behind, merge-ahead, saturated, \
                                     collision joined by commas (all must hold)";
    /// The first episode.
    pub const ANY: Select = Select { kinds: [false; 4] };

    /// Episodes of all of `kinds`.
    pub fn of(kinds: &[Kind]) -> Self {
        let mut s = Self::ANY;
        for k in kinds {
            s.kinds[Kind::ALL.iter().position(|x| x == k).expect("a kind")] = true;
        }
        s
    }

    /// Parse a `--select` value: `any`, a kind, or kinds joined by commas.
    pub fn parse(text: &str) -> Result<Self> {
        let bad =
            |why: &str| Error::invalid("select", format!("{text:?}{why}"), Self::NAMES.into());
        if text.trim() == "any" {
            return Ok(Self::ANY);
        }
        let mut kinds = Vec::new();
        for part in text.split(',').map(str::trim) {
            let k = Kind::ALL
                .into_iter()
                .find(|k| k.name() == part)
                .ok_or_else(|| bad(""))?;
            kinds.push(k);
        }
        let s = Self::of(&kinds);
        if s.has(Kind::MergeBehind) && s.has(Kind::MergeAhead)
            || s.has(Kind::Collision) && (s.has(Kind::MergeBehind) || s.has(Kind::MergeAhead))
        {
            return Err(bad(" (no episode can be both)"));
        }
        Ok(s)
    }

    /// Whether `kind` is one of the conditions.
    pub fn has(self, kind: Kind) -> bool {
        Kind::ALL
            .iter()
            .zip(self.kinds)
            .any(|(&k, on)| on && k == kind)
    }

    /// The name `parse` accepts.
    pub fn name(self) -> String {
        let names: Vec<&str> = Kind::ALL
            .iter()
            .filter(|&&k| self.has(k))
            .map(|k| k.name())
            .collect();
        if names.is_empty() {
            "any".into()
        } else {
            names.join(",")
        }
    }

    /// Whether a finished episode is of every selected kind.
    pub fn matches(self, s: &EpisodeStats) -> bool {
        Kind::ALL
            .iter()
            .filter(|&&k| self.has(k))
            .all(|k| k.matches(s))
    }
}

/// One recorded episode.
#[derive(Debug, Clone, PartialEq)]
pub struct Trace {
    /// One row per step, in order.
    pub rows: Vec<StepInfo>,
    /// The episode's statistics as the environment reported them.
    pub stats: EpisodeStats,
    /// Episodes run to find it (1 = the first one).
    pub episodes_tried: u64,
    /// Time step \[s].
    pub dt: f64,
    pub select: Select,
}

/// Run one environment until an episode matching `select` finishes, within
/// `max_episodes` episodes.
pub fn record_episode(
    cfg: &Config,
    policy: &mut dyn Policy,
    seed: u64,
    select: Select,
    max_episodes: u64,
) -> Result<Trace> {
    crate::mem::ensure_fits(&[crate::mem::Item::new(
        "1 environment (traffic.max_vehicles, traffic.max_queue)",
        BatchEnv::bytes_for(cfg, 1),
    )])?;
    if max_episodes == 0 {
        return Err(Error::invalid("--max-episodes", 0, "≥ 1".into()));
    }
    let mut env = BatchEnv::new(cfg, 1, seed)?;
    env.record_info(true);
    let mut actions = vec![0f32; env.act_dim()];
    let mut rows = Vec::with_capacity(512);
    let mut tried = 0u64;
    while tried < max_episodes {
        policy.act(env.observations(), &mut actions);
        env.check_actions(&actions)
            .map_err(|e| Error::Input(format!("policy {}: {e}", policy.name())))?;
        env.step_unchecked(&actions);
        rows.push(*env.info(0).expect("recording is on"));
        if let Some(stats) = env.finished().next().copied() {
            tried += 1;
            if select.matches(&stats) {
                return Ok(Trace {
                    rows,
                    stats,
                    episodes_tried: tried,
                    dt: cfg.run.dt,
                    select,
                });
            }
            rows.clear();
        }
    }
    let kind = if select == Select::ANY {
        String::new()
    } else {
        format!(" {}", select.name())
    };
    Err(Error::Input(format!(
        "no{kind} episode finished in the {tried} episodes tried (seed {seed}, policy {}); \
         raise --max-episodes or try another seed",
        policy.name()
    )))
}

/// Name of an outcome as written in traces and reports.
pub fn outcome_name(o: Option<Outcome>) -> &'static str {
    match o {
        None | Some(Outcome::Running) => "running",
        Some(Outcome::Collision) => "collision",
        Some(Outcome::Stop) => "stop",
        Some(Outcome::Success) => "success",
        Some(Outcome::Truncated) => "truncated",
    }
}

/// The CSV header of [`write_csv`].
pub const CSV_HEADER: &str = "t,d,v,a,j,p_d,p_eng,p_mg,p_fbk,p_b,soc,c,cost_fuel,cost_elec,\
d_p2,v_p2,d_p1,v_p1,d_f1,v_f1,d_f2,v_f2,saturated,a_demand,\
r_merge,r_braking,r_gap,r_jerk,r_energy,r_terminal,reward,outcome";

/// Decimal places that write every multiple of `dt` \[s] exactly: the
/// fewest (at least one) with which `dt` is a whole number, at most 9.
fn time_decimals(dt: f64) -> usize {
    (1..9)
        .find(|&k| {
            let x = dt * 10f64.powi(k as i32);
            (x - x.round()).abs() <= 1e-9 * x.max(1.0)
        })
        .unwrap_or(9)
}

/// Write the trace as CSV to `w`.
pub fn write_csv_to(trace: &Trace, w: &mut dyn Write) -> std::io::Result<()> {
    writeln!(w, "{CSV_HEADER}")?;
    let places = time_decimals(trace.dt);
    for r in &trace.rows {
        write!(
            w,
            "{:.places$},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            r.step as f64 * trace.dt,
            r.d,
            r.v,
            r.a,
            r.jerk,
            r.p_d,
            r.p_eng,
            r.p_mg,
            r.p_fbk,
            r.p_b,
            r.soc,
            r.cost_fuel + r.cost_elec,
            r.cost_fuel,
            r.cost_elec
        )?;
        for (d, v) in r.neighbours {
            write!(w, ",{d},{v}")?;
        }
        let t = &r.terms;
        writeln!(
            w,
            ",{},{},{},{},{},{},{},{},{},{}",
            r.saturated as u8,
            r.a_demand,
            t.merge,
            t.braking,
            t.gap,
            t.jerk,
            t.energy,
            t.terminal,
            t.total(),
            outcome_name(r.outcome)
        )?;
    }
    Ok(())
}

/// Write the trace as CSV to `path`.
pub fn write_csv(trace: &Trace, path: &Path) -> Result<()> {
    let f = std::fs::File::create(path).map_err(|e| Error::io(path, e))?;
    let mut w = std::io::BufWriter::new(f);
    write_csv_to(trace, &mut w)
        .and_then(|_| w.flush())
        .map_err(|e| Error::io(path, e))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::policy::BaselinePolicy;

    #[test]
    fn times_are_written_with_the_places_the_step_needs() {
        let cases = [
            (0.1, 1),
            (0.05, 2),
            (0.25, 2),
            (1.0, 1),
            (0.001, 3),
            (1.0 / 3.0, 9),
        ];
        for (dt, k) in cases {
            assert_eq!(time_decimals(dt), k, "dt {dt}");
        }
        // Every step of 0.05 s is written as itself, none twice.
        let p = time_decimals(0.05);
        let t: Vec<String> = (0..81)
            .map(|s| format!("{:.p$}", s as f64 * 0.05))
            .collect();
        assert_eq!((t[3].as_str(), t[80].as_str()), ("0.15", "4.00"));
        assert!(t.windows(2).all(|w| w[0] != w[1]));
    }

    #[test]
    fn trace_costs_and_length_match_the_episode() {
        let cfg = Config::load(None, &["traffic.warmup_s=20".into()]).unwrap();
        let mut pol = BaselinePolicy::new("idm", &cfg, 0).unwrap();
        let tr = record_episode(&cfg, &mut pol, 3, Select::ANY, 10).unwrap();
        assert_eq!(tr.rows.len() as u32, tr.stats.steps);
        assert_eq!(tr.episodes_tried, 1);
        let fuel: f64 = tr.rows.iter().map(|r| r.cost_fuel).sum();
        let elec: f64 = tr.rows.iter().map(|r| r.cost_elec).sum();
        assert!((fuel - tr.stats.cost_fuel).abs() < 1e-12);
        assert!((elec - tr.stats.cost_elec).abs() < 1e-12);
        assert_eq!(tr.rows.last().unwrap().outcome, Some(tr.stats.outcome));
        let mut csv = Vec::new();
        write_csv_to(&tr, &mut csv).unwrap();
        let text = String::from_utf8(csv).unwrap();
        assert_eq!(text.lines().count(), tr.rows.len() + 1);
        let cols = CSV_HEADER.split(',').count();
        assert!(text.lines().all(|l| l.split(',').count() == cols));
    }

    #[test]
    fn select_names_round_trip() {
        for s in [
            "any",
            "merge-behind",
            "merge-ahead",
            "saturated",
            "collision",
            "merge-behind,saturated",
            "saturated,collision",
        ] {
            assert_eq!(Select::parse(s).unwrap().name(), s);
        }
        assert_eq!(
            Select::parse("saturated, merge-behind").unwrap(),
            Select::of(&[Kind::MergeBehind, Kind::Saturated])
        );
        for bad in [
            "crash",
            "merge-behind,merge-ahead",
            "collision,merge-ahead",
            "",
        ] {
            let e = Select::parse(bad).unwrap_err().to_string();
            assert!(
                e.contains("merge-behind") && e.contains("collision"),
                "{bad}: {e}"
            );
        }
    }

    /// A combination matches exactly the episodes that each of its kinds
    /// matches (over every combination of the four flags).
    #[test]
    fn a_combination_is_the_conjunction_of_its_kinds() {
        let mut s = EpisodeStats::default();
        for bits in 0..32u32 {
            s.outcome = if bits & 1 == 0 {
                Outcome::Success
            } else {
                Outcome::Collision
            };
            s.merge_behind = bits & 2 != 0;
            s.merge_ahead_p1 = bits & 4 != 0;
            s.saturated_steps = bits >> 3;
            s.reached_merge = true;
            for a in Kind::ALL {
                for b in Kind::ALL {
                    let both = Select::of(&[a, b]).matches(&s);
                    assert_eq!(both, a.matches(&s) && b.matches(&s), "{a:?} {b:?} {bits}");
                }
            }
            assert!(Select::ANY.matches(&s));
        }
    }
}
