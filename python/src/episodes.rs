//! The statistics of the episodes that ended in a step, as numpy columns:
//! one table of their names, dtypes and values ([`EPISODE`]), from which
//! the columns, `Env::views`' `episode.NAME` keys and
//! `batchsim.EPISODE_KEYS` (`_core.EPISODE_KEYS`) all come.

use batchsim::env::{EpisodeStats, Outcome};

/// The dtype of an episode column.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Kind {
    F64,
    I64,
    Bool,
}

/// A flag as the table's value.
fn flag(b: bool) -> f64 {
    if b {
        1.0
    } else {
        0.0
    }
}

/// How a statistic is read from an episode's record.
pub(crate) type Value = fn(&EpisodeStats) -> f64;

/// Every statistic of an ended episode, in the order of
/// `batchsim.EPISODE_KEYS`: its name, dtype and value (integers and flags
/// given as f64, which holds them exactly). The paper's Table II
/// quantities, the reward terms summed over the episode and the start
/// state (docs/PYTHON.md).
pub(crate) const EPISODE: [(&str, Kind, Value); 24] = [
    // Undiscounted episodic reward.
    ("return", Kind::F64, |s| s.ret),
    // Steps.
    ("length", Kind::I64, |s| f64::from(s.steps)),
    // The outcome: exactly one is true.
    ("collision", Kind::Bool, |s| {
        flag(s.outcome == Outcome::Collision)
    }),
    ("stop", Kind::Bool, |s| flag(s.outcome == Outcome::Stop)),
    ("success", Kind::Bool, |s| {
        flag(s.outcome == Outcome::Success)
    }),
    ("truncated", Kind::Bool, |s| {
        flag(s.outcome == Outcome::Truncated)
    }),
    // At least one power-limit saturated step (seq-accel), and how many.
    ("saturated", Kind::Bool, |s| flag(s.saturated_steps > 0)),
    ("saturated_steps", Kind::I64, |s| {
        f64::from(s.saturated_steps)
    }),
    // USD.
    ("cost_fuel_usd", Kind::F64, |s| s.cost_fuel),
    ("cost_electricity_usd", Kind::F64, |s| s.cost_elec),
    ("cost_combined_usd", Kind::F64, |s| s.cost()),
    // m/s³.
    ("mean_abs_jerk", Kind::F64, |s| s.mean_abs_jerk),
    // At d = 0: the initial f1 was ahead; the initial p1 was behind.
    ("merge_behind", Kind::Bool, |s| flag(s.merge_behind)),
    ("merge_ahead_p1", Kind::Bool, |s| flag(s.merge_ahead_p1)),
    ("reached_merge", Kind::Bool, |s| flag(s.reached_merge)),
    ("init_speed", Kind::F64, |s| s.init_speed),
    ("init_soc", Kind::F64, |s| s.init_soc),
    ("final_soc", Kind::F64, |s| s.final_soc),
    ("r_merge", Kind::F64, |s| s.terms.merge),
    ("r_braking", Kind::F64, |s| s.terms.braking),
    ("r_gap", Kind::F64, |s| s.terms.gap),
    ("r_jerk", Kind::F64, |s| s.terms.jerk),
    ("r_energy", Kind::F64, |s| s.terms.energy),
    ("r_terminal", Kind::F64, |s| s.terms.terminal),
];

/// One column of [`EPISODE`], one row per environment.
pub(crate) enum Column {
    F64(Vec<f64>),
    I64(Vec<i64>),
    Bool(Vec<bool>),
}

/// The statistics of the episodes that ended in the last step, one row per
/// environment (zeros where none ended), with the mask of those rows.
pub(crate) struct EpisodeColumns {
    pub(crate) mask: Vec<bool>,
    cols: Vec<Column>,
}

impl EpisodeColumns {
    pub(crate) fn new(n: usize) -> Self {
        let col = |k: Kind| match k {
            Kind::F64 => Column::F64(vec![0.0; n]),
            Kind::I64 => Column::I64(vec![0; n]),
            Kind::Bool => Column::Bool(vec![false; n]),
        };
        Self {
            mask: vec![false; n],
            cols: EPISODE.iter().map(|&(_, k, _)| col(k)).collect(),
        }
    }

    /// Every column with its name, in [`EPISODE`]'s order.
    pub(crate) fn columns(&self) -> impl Iterator<Item = (&'static str, &Column)> {
        EPISODE.iter().map(|&(name, _, _)| name).zip(&self.cols)
    }

    pub(crate) fn clear(&mut self, e: usize) {
        self.mask[e] = false;
        for c in &mut self.cols {
            match c {
                Column::F64(c) => c[e] = 0.0,
                Column::I64(c) => c[e] = 0,
                Column::Bool(c) => c[e] = false,
            }
        }
    }

    pub(crate) fn write(&mut self, s: &EpisodeStats) {
        let e = s.env;
        self.mask[e] = true;
        for (c, &(_, _, value)) in self.cols.iter_mut().zip(&EPISODE) {
            let x = value(s);
            match c {
                Column::F64(c) => c[e] = x,
                Column::I64(c) => c[e] = x as i64,
                Column::Bool(c) => c[e] = x != 0.0,
            }
        }
    }
}
