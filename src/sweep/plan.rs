//! Sweep plans: a TOML file naming a base config, approaches, seeds, fixed
//! overrides (`[set]`) and crossed axes (`[axes]`), expanded into runs.
//!
//! ```toml
//! base = "../default.toml"          # optional; relative to the plan file
//! approaches = ["co-opt", "seq-power", "seq-accel"]
//! seeds = [0, 1, 2, 3, 4]
//! [set]
//! "run.steps" = 1000000
//! [axes]
//! "reward.w_c" = [0.0, 0.005, 0.02]
//! [eval]                            # optional; defaults shown
//! steps = 1000000
//! seed_offset = 1000000             # eval seed = run seed + seed_offset
//! ```
//!
//! Expansion order is stable: approaches (outer) × axes in declared order ×
//! seeds (inner). Every override is validated by building each run's
//! [`Config`]; errors name the plan field or key. A run's id is
//! `<approach>[_<key>=<value>…]_seed<seed>-<8 hex>`, the hex being FNV-1a of
//! the run's canonical settings (sorted `key=value` lines), so the same
//! settings give the same id in any process, on any machine.

use super::id::run_id;
use crate::error::{Error, Result};
use crate::{Approach, Config};
use serde::de::{Deserializer, MapAccess, Visitor};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Evaluation budget of every run of a plan (`[eval]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EvalPlan {
    /// Environment steps of the test run. Default 1 000 000 (paper).
    pub steps: u64,
    /// Stop after this many episodes instead (takes precedence). Default none.
    pub episodes: Option<u64>,
    /// Parallel evaluation environments. Default none (= `run.envs`).
    pub envs: Option<usize>,
    /// Evaluation seed = run seed + this, so test traffic differs from training. Default 1 000 000.
    pub seed_offset: u64,
}

/// The `[eval]` budget, checked before anything runs: at least one step
/// (or episode) and one environment.
fn check_eval(e: &EvalPlan, bad: &dyn Fn(&str, String) -> Error) -> Result<()> {
    match e.episodes {
        Some(0) => return Err(bad("[eval] episodes", "0 (allowed: ≥ 1)".into())),
        None if e.steps == 0 => return Err(bad("[eval] steps", "0 (allowed: ≥ 1)".into())),
        _ => {}
    }
    if let Some(n) = e.envs {
        if n == 0 || n > crate::config::MAX_ENVS {
            return Err(bad(
                "[eval] envs",
                format!("{n} (allowed: 1 to {})", crate::config::MAX_ENVS),
            ));
        }
    }
    Ok(())
}

impl Default for EvalPlan {
    fn default() -> Self {
        Self {
            steps: 1_000_000,
            episodes: None,
            envs: None,
            seed_offset: 1_000_000,
        }
    }
}

/// A parsed, validated sweep plan.
#[derive(Debug, Clone)]
pub struct Plan {
    /// Where the plan came from (for messages).
    pub origin: String,
    /// The plan text as read (copied into the output folder).
    pub text: String,
    /// Base config file, resolved against the plan's folder; `None` = built-in paper config.
    pub base: Option<PathBuf>,
    /// Approaches, in plan order.
    pub approaches: Vec<Approach>,
    /// Seeds (`run.seed`), in plan order.
    pub seeds: Vec<u64>,
    /// Fixed overrides `(section.key, value)` in declared order.
    pub set: Vec<(String, toml::Value)>,
    /// Axes `(section.key, values)` in declared order.
    pub axes: Vec<(String, Vec<toml::Value>)>,
    /// Evaluation budget.
    pub eval: EvalPlan,
}

/// One run of an expanded plan.
#[derive(Debug, Clone, Serialize)]
pub struct RunSpec {
    /// Position in the plan's expansion (the shard key).
    pub index: usize,
    /// Stable id, also the run folder's name.
    pub id: String,
    pub approach: Approach,
    pub seed: u64,
    /// This run's axis values `(key, value as TOML)`, in axis order.
    pub axes: Vec<(String, String)>,
    /// Every override applied to the base config, as `section.key=value`.
    pub overrides: Vec<String>,
    /// Evaluation budget.
    pub eval: EvalPlan,
    /// The effective config.
    #[serde(skip)]
    pub config: Config,
}

/// The plan file's shape (before validation).
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawPlan {
    base: Option<String>,
    #[serde(default)]
    approaches: Option<Vec<String>>,
    seeds: Vec<u64>,
    #[serde(default)]
    set: Ordered,
    #[serde(default)]
    axes: Ordered,
    #[serde(default)]
    eval: EvalPlan,
}

/// A TOML table read in document order (`toml::Table` would sort its keys).
/// Nested tables (unquoted `run.steps = …`) are flattened to dotted keys.
#[derive(Default)]
struct Ordered(Vec<(String, toml::Value)>);

impl<'de> Deserialize<'de> for Ordered {
    fn deserialize<D: Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = Ordered;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a table of \"section.key\" = value")
            }
            fn visit_map<A: MapAccess<'de>>(
                self,
                mut m: A,
            ) -> std::result::Result<Ordered, A::Error> {
                let mut out = Vec::new();
                while let Some((k, v)) = m.next_entry::<String, toml::Value>()? {
                    flatten(k, v, &mut out);
                }
                Ok(Ordered(out))
            }
        }
        d.deserialize_map(V)
    }
}

fn flatten(key: String, v: toml::Value, out: &mut Vec<(String, toml::Value)>) {
    match v {
        toml::Value::Table(t) => {
            for (k, v) in t {
                flatten(format!("{key}.{k}"), v, out);
            }
        }
        v => out.push((key, v)),
    }
}

/// Keys the plan sets through `approaches` and `seeds`, never through overrides.
const RESERVED: [&str; 2] = ["run.approach", "run.seed"];

impl Plan {
    /// Read and validate a plan file (every run's config is built once).
    pub fn from_file(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        let dir = path.parent().unwrap_or(Path::new("."));
        Self::from_str(&text, &path.display().to_string(), dir)
    }

    /// Parse plan text; a relative `base` is resolved against `dir`.
    pub fn from_str(text: &str, origin: &str, dir: &Path) -> Result<Self> {
        let raw: RawPlan = toml::from_str(text).map_err(|e| Error::Parse {
            origin: origin.to_string(),
            message: e.to_string(),
        })?;
        let bad = |field: &str, why: String| Error::Input(format!("{origin}: `{field}`: {why}"));
        let approaches = match raw.approaches {
            None => Approach::ALL.to_vec(),
            Some(names) => {
                if names.is_empty() {
                    return Err(bad(
                        "approaches",
                        "empty list (name at least one of co-opt, seq-power, seq-accel)".into(),
                    ));
                }
                let mut out = Vec::new();
                for (i, n) in names.iter().enumerate() {
                    let a = Approach::parse(n)
                        .map_err(|e| bad(&format!("approaches[{i}]"), e.to_string()))?;
                    if out.contains(&a) {
                        return Err(bad("approaches", format!("{n:?} is listed twice")));
                    }
                    out.push(a);
                }
                out
            }
        };
        if raw.seeds.is_empty() {
            return Err(bad(
                "seeds",
                "empty list (give at least one seed, e.g. seeds = [0, 1, 2])".into(),
            ));
        }
        for (i, s) in raw.seeds.iter().enumerate() {
            if raw.seeds[..i].contains(s) {
                return Err(bad("seeds", format!("seed {s} is listed twice")));
            }
        }
        let mut keys: Vec<String> = Vec::new();
        let mut check_key = |table: &str, key: &str| -> Result<()> {
            if RESERVED.contains(&key) {
                return Err(bad(
                    &format!("[{table}] \"{key}\""),
                    "set by `approaches` / `seeds`, not by an override".into(),
                ));
            }
            if keys.iter().any(|k| k == key) {
                return Err(bad(
                    &format!("[{table}] \"{key}\""),
                    "key given twice (in [set] or [axes])".into(),
                ));
            }
            keys.push(key.to_string());
            Ok(())
        };
        for (k, _) in &raw.set.0 {
            check_key("set", k)?;
        }
        let mut axes = Vec::new();
        for (k, v) in raw.axes.0 {
            check_key("axes", &k)?;
            let field = format!("[axes] \"{k}\"");
            let values = match v {
                toml::Value::Array(a) => a,
                other => {
                    return Err(bad(
                        &field,
                        format!("expected a list of values, found {other}"),
                    ))
                }
            };
            if values.is_empty() {
                return Err(bad(
                    &field,
                    "empty list (an axis needs at least one value)".into(),
                ));
            }
            for (i, x) in values.iter().enumerate() {
                if values[..i].contains(x) {
                    return Err(bad(&field, format!("value {x} is listed twice")));
                }
            }
            axes.push((k, values));
        }
        check_eval(&raw.eval, &bad)?;
        let plan = Plan {
            origin: origin.to_string(),
            text: text.to_string(),
            base: raw.base.map(|b| dir.join(b)),
            approaches,
            seeds: raw.seeds,
            set: raw.set.0,
            axes,
            eval: raw.eval,
        };
        plan.check_keys()?;
        Ok(plan)
    }

    /// Build a config with each override alone, so an error names its key.
    fn check_keys(&self) -> Result<()> {
        let base = self.base.as_deref();
        Config::load(base, &[])
            .map_err(|e| Error::Input(format!("{}: `base`: {e}", self.origin)))?;
        let singles = self.set.iter().map(|(k, v)| ("set", k, v));
        let firsts = self
            .axes
            .iter()
            .flat_map(|(k, vs)| vs.iter().map(move |v| ("axes", k, v)));
        for (table, k, v) in singles.chain(firsts) {
            Config::load(base, &[format!("{k}={v}")]).map_err(|e| {
                Error::Input(format!("{}: [{table}] \"{k}\" = {v}: {e}", self.origin))
            })?;
        }
        Ok(())
    }

    /// Number of runs: approaches × Π axis lengths × seeds.
    pub fn len(&self) -> usize {
        self.approaches.len()
            * self.axes.iter().map(|(_, v)| v.len()).product::<usize>()
            * self.seeds.len()
    }

    /// Whether the plan has no runs (never, once validated).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Every run, in the stable order approaches × axes × seeds, each config
    /// built and validated.
    pub fn expand(&self) -> Result<Vec<RunSpec>> {
        let combos = cartesian(&self.axes);
        let mut runs = Vec::with_capacity(self.len());
        for &approach in &self.approaches {
            for combo in &combos {
                for &seed in &self.seeds {
                    runs.push(self.run(runs.len(), approach, combo, seed)?);
                }
            }
        }
        Ok(runs)
    }

    fn run(
        &self,
        index: usize,
        approach: Approach,
        combo: &[(String, String)],
        seed: u64,
    ) -> Result<RunSpec> {
        let mut overrides: Vec<String> = self.set.iter().map(|(k, v)| format!("{k}={v}")).collect();
        overrides.extend(combo.iter().map(|(k, v)| format!("{k}={v}")));
        overrides.push(format!("run.approach=\"{approach}\""));
        overrides.push(format!("run.seed={seed}"));
        let id = run_id(approach, combo, seed, &overrides, &self.eval);
        let config = Config::load(self.base.as_deref(), &overrides)
            .map_err(|e| Error::Input(format!("{}: run {id}: {e}", self.origin)))?;
        Ok(RunSpec {
            index,
            id,
            approach,
            seed,
            axes: combo.to_vec(),
            overrides,
            eval: self.eval.clone(),
            config,
        })
    }
}

/// Every combination of the axes (first axis outermost), values as TOML text.
fn cartesian(axes: &[(String, Vec<toml::Value>)]) -> Vec<Vec<(String, String)>> {
    let mut combos: Vec<Vec<(String, String)>> = vec![Vec::new()];
    for (k, values) in axes {
        combos = combos
            .into_iter()
            .flat_map(|c| {
                values.iter().map(move |v| {
                    let mut c = c.clone();
                    c.push((k.clone(), v.to_string()));
                    c
                })
            })
            .collect();
    }
    combos
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plan(text: &str) -> Result<Plan> {
        Plan::from_str(text, "test.toml", Path::new("."))
    }

    const TWO_AXES: &str = r#"
approaches = ["seq-power", "co-opt"]
seeds = [3, 1]
[set]
"run.steps" = 100
[axes]
"reward.w_c" = [0.0, 0.02]
"sac.lr" = [0.001, 0.0003]
"#;

    #[test]
    fn expansion_order_is_approach_axes_in_declared_order_seed() {
        let runs = plan(TWO_AXES).unwrap().expand().unwrap();
        assert_eq!(runs.len(), 2 * 2 * 2 * 2);
        let key = |r: &RunSpec| (r.approach, r.axes[0].1.clone(), r.axes[1].1.clone(), r.seed);
        assert_eq!(
            key(&runs[0]),
            (Approach::SeqPower, "0.0".into(), "0.001".into(), 3)
        );
        assert_eq!(
            key(&runs[1]),
            (Approach::SeqPower, "0.0".into(), "0.001".into(), 1)
        );
        assert_eq!(
            key(&runs[2]),
            (Approach::SeqPower, "0.0".into(), "0.0003".into(), 3)
        );
        assert_eq!(
            key(&runs[4]),
            (Approach::SeqPower, "0.02".into(), "0.001".into(), 3)
        );
        assert_eq!(
            key(&runs[8]),
            (Approach::CoOpt, "0.0".into(), "0.001".into(), 3)
        );
        assert!(runs.iter().enumerate().all(|(i, r)| r.index == i));
        let r = &runs[5];
        assert_eq!(r.config.run.steps, 100);
        assert_eq!(r.config.reward.w_c, 0.02);
        assert_eq!(r.config.sac.lr, 0.001);
        assert_eq!(r.config.run.seed, 1);
        assert_eq!(r.config.run.approach, Approach::SeqPower);
        assert!(
            r.id.starts_with("seq-power_w_c=0.02_lr=0.001_seed1-"),
            "{}",
            r.id
        );
    }

    #[test]
    fn ids_are_distinct_and_independent_of_declaration_order() {
        let runs = plan(TWO_AXES).unwrap().expand().unwrap();
        let mut ids: Vec<&str> = runs.iter().map(|r| r.id.as_str()).collect();
        ids.sort();
        ids.dedup();
        assert_eq!(ids.len(), runs.len());
        // The hash covers sorted settings: [set] written another way, same hash.
        let other = plan(
            "approaches = [\"co-opt\"]\nseeds = [3]\n[set]\nrun = { steps = 100 }\n\
             [axes]\n\"reward.w_c\" = [0.0]\n\"sac.lr\" = [0.001]\n",
        )
        .unwrap()
        .expand()
        .unwrap();
        assert_eq!(other[0].id, runs[8].id);
        // Different settings outside the label still change the id.
        let more = plan(&TWO_AXES.replace("= 100", "= 101"))
            .unwrap()
            .expand()
            .unwrap();
        assert_ne!(more[0].id, runs[0].id);
        assert_eq!(
            more[0].id[..more[0].id.len() - 8],
            runs[0].id[..runs[0].id.len() - 8]
        );
    }

    #[test]
    fn errors_name_the_field() {
        let cases = [
            ("seeds = [0]\ncolour = 1\n", "colour"),
            ("seeds = []\n", "seeds"),
            ("seeds = [0, 0]\n", "seeds"),
            ("approaches = []\nseeds = [0]\n", "approaches"),
            ("approaches = [\"co-op\"]\nseeds = [0]\n", "approaches[0]"),
            ("seeds = [0]\n[set]\n\"reward.w_cc\" = 1.0\n", "reward.w_cc"),
            (
                "seeds = [0]\n[axes]\n\"reward.w_cc\" = [1.0]\n",
                "reward.w_cc",
            ),
            ("seeds = [0]\n[axes]\n\"reward.w_c\" = []\n", "reward.w_c"),
            ("seeds = [0]\n[axes]\n\"reward.w_c\" = 0.1\n", "reward.w_c"),
            (
                "seeds = [0]\n[axes]\n\"reward.w_c\" = [-1.0]\n",
                "reward.w_c",
            ),
            ("seeds = [0]\n[set]\n\"run.seed\" = 4\n", "run.seed"),
            (
                "seeds = [0]\n[set]\n\"reward.w_c\" = 0.1\n[axes]\n\"reward.w_c\" = [0.2]\n",
                "reward.w_c",
            ),
            ("seeds = [0]\n[eval]\nstep = 4\n", "step"),
            ("base = \"no/such.toml\"\nseeds = [0]\n", "no/such.toml"),
        ];
        for (text, needle) in cases {
            let msg = plan(text).unwrap_err().to_string();
            assert!(msg.contains(needle), "{text:?}: {msg}");
        }
    }

    #[test]
    fn approaches_default_to_all_three() {
        let p = plan("seeds = [7]\n").unwrap();
        assert_eq!(p.approaches, Approach::ALL.to_vec());
        assert_eq!(p.len(), 3);
    }
}
