//! Typed configuration of a batchsim run (docs/MODEL.md §1–§7).
//!
//! One serde struct per model (`sections`), every field documented with
//! meaning, unit and default. `Config::default()` is exactly
//! `configs/default.toml` (a test round-trips the file). A config is
//! assembled from the built-in defaults, an optional TOML file and `--set
//! section.key=value` overrides, then validated once (`validate`); the hot
//! loops never check parameters again.

use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};
use std::path::Path;

mod sections;
#[cfg(test)]
mod tests;
mod validate;

pub use crate::rng::validation_seed;
pub use sections::{Geometry, Idm, Phev, Reward, Run, Sac, Traffic};
pub use validate::{MAX_DT, MAX_ENVS, MAX_PHASE_STEPS, MIN_DT};

/// Which quantity the policy outputs (docs/MODEL.md §4).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Approach {
    /// Co-optimisation: action `[P_eng, P_cb]`, observation includes SOC.
    #[default]
    CoOpt,
    /// Sequential approach I: action `P_d`, blended charge-depleting split.
    SeqPower,
    /// Sequential approach II: action `a_d`, inverse dynamics + blended CD.
    SeqAccel,
}

impl Approach {
    /// All approaches, in the paper's order.
    pub const ALL: [Approach; 3] = [Approach::CoOpt, Approach::SeqPower, Approach::SeqAccel];

    /// Number of action dimensions.
    pub fn act_dim(self) -> usize {
        match self {
            Approach::CoOpt => 2,
            _ => 1,
        }
    }

    /// Number of observation values (12 with SOC, 11 without).
    pub fn obs_dim(self) -> usize {
        match self {
            Approach::CoOpt => 12,
            _ => 11,
        }
    }

    /// Kebab-case name as used on the command line and in configs.
    pub fn name(self) -> &'static str {
        match self {
            Approach::CoOpt => "co-opt",
            Approach::SeqPower => "seq-power",
            Approach::SeqAccel => "seq-accel",
        }
    }

    /// Parse a kebab-case name; the error lists the accepted names.
    pub fn parse(s: &str) -> Result<Self> {
        Approach::ALL
            .into_iter()
            .find(|a| a.name() == s)
            .ok_or_else(|| {
                Error::invalid(
                    "approach",
                    s,
                    "one of co-opt, seq-power, seq-accel".to_string(),
                )
            })
    }
}

impl std::fmt::Display for Approach {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// The whole effective configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct Config {
    pub geometry: Geometry,
    pub traffic: Traffic,
    pub idm: Idm,
    pub phev: Phev,
    pub reward: Reward,
    pub sac: Sac,
    pub run: Run,
}

/// Keys of earlier versions that no longer exist, with what replaced them,
/// so that a config (or a run folder's `config.toml`) written before the
/// change is refused with a message saying what to do.
const REMOVED_KEYS: &[(&str, &str, &str)] = &[(
    "geometry",
    "junction_length",
    "replaced on 2026-12-24 by SUMO's junction span, `geometry.junction_start` \
     (default -13.65) and `geometry.junction_end` (default 1.71) (docs/MODEL.md §1); \
     remove the key (a run folder's config.toml written before then describes the \
     older traffic rule; its policy can be evaluated with the current config)",
)];

fn check_removed_keys(table: &toml::Table, origin: &str) -> Result<()> {
    for (section, key, why) in REMOVED_KEYS {
        let found = table
            .get(*section)
            .and_then(|s| s.as_table())
            .is_some_and(|s| s.contains_key(*key));
        if found {
            return Err(Error::Parse {
                origin: origin.to_string(),
                message: format!("`{section}.{key}` no longer exists: {why}"),
            });
        }
    }
    Ok(())
}

/// Every section must be a table: serde would also fill a section's fields
/// from an array, in declaration order (`reward = [1, 2]` setting w_m, w_b).
fn check_sections_are_tables(table: &toml::Table, origin: &str) -> Result<()> {
    match table.iter().find(|(_, v)| !v.is_table()) {
        Some((name, v)) => Err(Error::Parse {
            origin: origin.to_string(),
            message: format!(
                "`{name}` must be a table of key = value settings (a [{name}] section), \
                 got {} {v}",
                v.type_str()
            ),
        }),
        None => Ok(()),
    }
}

/// The built-in default config shipped in the repository (identical to
/// `Config::default()`).
pub const DEFAULT_TOML: &str = include_str!("../../configs/default.toml");
/// The paper's reward exactly: the default with `reward.w_gap = 0`.
pub const PAPER_TOML: &str = include_str!("../../configs/paper.toml");

impl Config {
    /// Parse TOML text (a partial file is completed with defaults) and validate.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self> {
        let table: toml::Table = text.parse().map_err(|e: toml::de::Error| Error::Parse {
            origin: origin.to_string(),
            message: e.to_string(),
        })?;
        Self::from_table(table, origin)
    }

    fn from_table(table: toml::Table, origin: &str) -> Result<Self> {
        Self::from_table_with(table, origin, |_| {})
    }

    fn from_table_with(
        table: toml::Table,
        origin: &str,
        edit: impl FnOnce(&mut Config),
    ) -> Result<Self> {
        check_removed_keys(&table, origin)?;
        check_sections_are_tables(&table, origin)?;
        let mut cfg: Config =
            toml::Value::Table(table)
                .try_into()
                .map_err(|e: toml::de::Error| Error::Parse {
                    origin: origin.to_string(),
                    message: e.to_string(),
                })?;
        edit(&mut cfg);
        cfg.validate()?;
        Ok(cfg)
    }

    /// Assemble a config: defaults, then `file` (if any), then `--set` overrides
    /// of the form `section.key=value` (value in TOML syntax; bare words are strings).
    pub fn load(file: Option<&Path>, sets: &[String]) -> Result<Self> {
        Self::load_with(file, sets, |_| {})
    }

    /// [`Config::load`] with `edit` applied before the one validation (so
    /// that typed options, such as a command's `--approach` or `--envs`,
    /// are checked together with the file and the overrides).
    pub fn load_with(
        file: Option<&Path>,
        sets: &[String],
        edit: impl FnOnce(&mut Config),
    ) -> Result<Self> {
        let table: toml::Table = match file {
            Some(path) => {
                let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
                text.parse().map_err(|e: toml::de::Error| Error::Parse {
                    origin: path.display().to_string(),
                    message: e.to_string(),
                })?
            }
            None => toml::Table::new(),
        };
        let origin = file.map_or("built-in config".to_string(), |p| p.display().to_string());
        Self::load_table_with(table, &origin, sets, edit)
    }

    /// [`Config::load`] with the file's contents given as a TOML table in
    /// memory (the Python package's `config={...}` dict); `origin` names it
    /// in errors, as the file's path does. Missing keys take the defaults,
    /// then the `--set` overrides apply, then the whole is validated.
    pub fn load_table(table: toml::Table, origin: &str, sets: &[String]) -> Result<Self> {
        Self::load_table_with(table, origin, sets, |_| {})
    }

    /// [`Config::load_table`] with `edit` applied before the validation.
    pub fn load_table_with(
        mut table: toml::Table,
        origin: &str,
        sets: &[String],
        edit: impl FnOnce(&mut Config),
    ) -> Result<Self> {
        let before = (!sets.is_empty()).then(|| table.clone());
        for set in sets {
            apply_set(&mut table, set)?;
        }
        match Self::from_table_with(table, origin, edit) {
            // A value of the wrong type that only the overrides brought in:
            // name them, not the file.
            Err(Error::Parse { message, .. })
                if before.is_some_and(|t| toml::Value::Table(t).try_into::<Config>().is_ok()) =>
            {
                Err(Error::Parse {
                    origin: "the overrides (--set)".to_string(),
                    message,
                })
            }
            r => r,
        }
    }

    /// The effective config as TOML text.
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("config serialises")
    }

    /// The first setting (in file order) where `self` and `other` differ, as
    /// `section.key` with both values in TOML syntax; `None` when equal.
    pub fn first_difference(&self, other: &Config) -> Option<(String, String, String)> {
        let (a, b) = (self.to_table(), other.to_table());
        for (name, sa) in &a {
            let (Some(sa), Some(sb)) = (sa.as_table(), b.get(name).and_then(|s| s.as_table()))
            else {
                continue;
            };
            for (key, va) in sa {
                // As TOML text, so that NaN (an unset target entropy) equals NaN.
                let show = |v: Option<&toml::Value>| v.map_or("(none)".into(), |v| v.to_string());
                let (ta, tb) = (show(Some(va)), show(sb.get(key)));
                if ta != tb {
                    return Some((format!("{name}.{key}"), ta, tb));
                }
            }
        }
        None
    }

    pub(crate) fn to_table(&self) -> toml::Table {
        toml::Table::try_from(self).expect("config serialises")
    }

    /// Target entropy for `approach`: the configured value or −dim(action).
    pub fn target_entropy(&self) -> f64 {
        if self.sac.target_entropy.is_nan() {
            -(self.run.approach.act_dim() as f64)
        } else {
            self.sac.target_entropy
        }
    }
}

/// Apply one `section.key=value` override to a raw TOML table.
fn apply_set(table: &mut toml::Table, set: &str) -> Result<()> {
    let bad = |why: &str| Error::Input(format!("--set {set:?}: {why}"));
    let (path, value) = set
        .split_once('=')
        .ok_or_else(|| bad("expected section.key=value"))?;
    let (section, key) = path
        .trim()
        .split_once('.')
        .ok_or_else(|| bad("the key must be section.key, e.g. phev.mass"))?;
    let value = value.trim();
    let parsed: toml::Value = format!("v = {value}")
        .parse::<toml::Table>()
        .ok()
        .and_then(|mut t| t.remove("v"))
        .unwrap_or_else(|| toml::Value::String(value.to_string()));
    let entry = table
        .entry(section.to_string())
        .or_insert_with(|| toml::Value::Table(toml::Table::new()));
    let sec = entry
        .as_table_mut()
        .ok_or_else(|| bad("that section is not a table"))?;
    sec.insert(key.to_string(), parsed);
    Ok(())
}
