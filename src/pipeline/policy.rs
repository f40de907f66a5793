//! The policy a user names: a trained actor (a run folder, its checkpoint,
//! or a kept copy in its `checkpoints/`) or a built-in one (`idm`,
//! `constant:A`, `random`), together with the config it runs under.
//!
//! A trained actor runs under its run folder's `config.toml` (the config it
//! was trained with) unless another config file is given; overrides and an
//! approach apply on top, as for every command.

use crate::error::{Error, Result};
use crate::policy::{self, BaselinePolicy, Policy};
use crate::{Approach, Config};
use std::path::{Path, PathBuf};

/// Which policy to run.
#[derive(Debug, Clone, PartialEq)]
pub enum PolicySource {
    /// A run folder or a checkpoint file.
    Checkpoint(PathBuf),
    /// A built-in policy name (`policy::POLICY_NAMES`).
    Builtin(String),
}

/// How a command's config is assembled: defaults, then `file`, then the
/// `section.key=value` overrides, then the approach (if given).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ConfigSource {
    pub file: Option<PathBuf>,
    pub sets: Vec<String>,
    pub approach: Option<Approach>,
}

impl ConfigSource {
    /// The effective, validated config.
    pub fn load(&self) -> Result<Config> {
        self.load_with(|_| {})
    }

    /// The effective config with `edit` applied before it is validated.
    pub fn load_with(&self, edit: impl FnOnce(&mut Config)) -> Result<Config> {
        Config::load_with(self.file.as_deref(), &self.sets, |cfg| self.edit(cfg, edit))
    }

    /// [`load`](Self::load) with `table`, a config file's contents given in
    /// memory and named `origin` in errors, in place of `file` (the Python
    /// package's `config={...}` dict).
    pub fn load_table(&self, table: toml::Table, origin: &str) -> Result<Config> {
        Config::load_table_with(table, origin, &self.sets, |cfg| self.edit(cfg, |_| {}))
    }

    /// The typed options (`approach`), then `edit`.
    fn edit(&self, cfg: &mut Config, edit: impl FnOnce(&mut Config)) {
        if let Some(a) = self.approach {
            cfg.run.approach = a;
        }
        edit(cfg);
    }
}

/// The run folder a checkpoint path belongs to: the folder itself, the
/// checkpoint's folder, or the run folder above a kept copy in
/// `checkpoints/`.
pub fn run_folder_of(checkpoint: &Path) -> Option<&Path> {
    if checkpoint.is_dir() {
        return Some(checkpoint);
    }
    checkpoint
        .parent()
        .map(|p| match (p.file_name(), p.parent()) {
            (Some(n), Some(up)) if n == "checkpoints" => up,
            _ => p,
        })
}

/// The config and policy of `source`; `seed` seeds the `random` policy.
pub fn load_policy(
    source: &PolicySource,
    config: &ConfigSource,
    seed: u64,
) -> Result<(Config, Box<dyn Policy>)> {
    match source {
        PolicySource::Checkpoint(ck) => {
            let mut config = config.clone();
            let run_cfg = run_folder_of(ck).map(|d| d.join("config.toml"));
            if let Some(run_cfg) = run_cfg.filter(|p| config.file.is_none() && p.is_file()) {
                config.file = Some(run_cfg);
            }
            let cfg = config.load()?;
            let pol = policy::from_checkpoint(ck, &cfg)
                .map_err(|e| Error::Input(format!("loading checkpoint {}: {e}", ck.display())))?;
            Ok((cfg, pol))
        }
        PolicySource::Builtin(name) => {
            let cfg = config.load()?;
            let pol = Box::new(BaselinePolicy::new(name, &cfg, seed)?);
            Ok((cfg, pol))
        }
    }
}
