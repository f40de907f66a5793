//! The trainer's resume state beside the checkpoint: `resume.bin` holds what
//! `checkpoint.safetensors` does not — the replay buffer's filled rows, the
//! environments' full dynamic state (`VecEnv::save_state`), the recent
//! episodes behind the rates of `training.csv` and the last update's
//! statistics — so that `train --resume` continues bit-identically.
//!
//! Format: a [`crate::snapshot`] (little-endian fields, raw f32 / f64 bits):
//! `format = "batchsim-resume-1"`, `env_step`, `last` (6 f32), `recent`
//! (7 words per episode), `env` (the environment's own snapshot) and the
//! replay fields. Size ≈ 4·(2·obs + act + 2) bytes per stored transition
//! plus the environment (≈ 7 KB per merge environment): about 112 MB for
//! co-opt's 1 M-transition buffer and 2 MB for 256 environments.
//!
//! The trainer writes it atomically (temporary file + rename) *before* the
//! checkpoint, and a loaded state must carry the checkpoint's `env_step`;
//! a missing or stale file (older batchsim, or a kill between the two
//! writes) is reported to the caller, which falls back to a
//! non-bit-identical continuation.

use super::learner::UpdateStats;
use super::replay::Replay;
use crate::error::{Error, Result};
use crate::snapshot::{Reader, Writer};
use crate::vecenv::{EpisodeLog, VecEnv, EPISODE_LOG_WORDS};
use std::collections::VecDeque;
use std::path::Path;

/// File name of the resume state inside the run folder.
pub const RESUME: &str = "resume.bin";
/// Format tag of the file.
pub const FORMAT: &str = "batchsim-resume-2";

/// What a successful load restores besides the replay buffer and the env.
#[derive(Debug, Clone, Default)]
pub struct Restored {
    pub recent: VecDeque<EpisodeLog>,
    pub last: UpdateStats,
}

/// Outcome of [`load`].
#[derive(Debug)]
pub enum Loaded {
    /// Replay and env restored.
    Restored(Restored),
    /// No resume file (run folder of an older batchsim).
    Missing,
    /// The file belongs to another step than the checkpoint (nothing restored).
    Stale { saved_step: u64 },
}

fn stats_words(s: &UpdateStats) -> [f32; 6] {
    let UpdateStats {
        critic_loss,
        actor_loss,
        alpha,
        alpha_loss,
        mean_q,
        entropy,
    } = *s;
    [critic_loss, actor_loss, alpha, alpha_loss, mean_q, entropy]
}

fn stats_of(w: [f32; 6]) -> UpdateStats {
    let [critic_loss, actor_loss, alpha, alpha_loss, mean_q, entropy] = w;
    UpdateStats {
        critic_loss,
        actor_loss,
        alpha,
        alpha_loss,
        mean_q,
        entropy,
    }
}

/// Write the resume state of step `env_step` to `path` atomically
/// (streamed through [`crate::fsio::write_atomic_with`]).
pub fn save<E: VecEnv + ?Sized>(
    path: &Path,
    env_step: u64,
    recent: &VecDeque<EpisodeLog>,
    last: &UpdateStats,
    replay: &Replay,
    env: &E,
) -> Result<()> {
    crate::fsio::write_atomic_with(path, |file| {
        let mut w = Writer::new(file);
        w.str("format", FORMAT);
        w.u64("env_step", env_step);
        w.f32s("last", &stats_words(last));
        w.u64s("recent", &EpisodeLog::list_to_words(recent));
        w.u8s("env", &env.save_state());
        replay.save_state(&mut w);
        w.finish().map(|_| ())
    })
}

/// Restore the resume state at `path` into `replay` (fresh) and `env`,
/// provided it was saved at `env_step` (the checkpoint's). A shape mismatch
/// (other number of environments, widths, buffer capacity) or a corrupt file
/// is an error naming the file.
pub fn load<E: VecEnv + ?Sized>(
    path: &Path,
    env_step: u64,
    max_recent: usize,
    replay: &mut Replay,
    env: &mut E,
) -> Result<Loaded> {
    if !path.exists() {
        return Ok(Loaded::Missing);
    }
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let mut r = Reader::new(&bytes, path.display().to_string());
    r.expect_str("format", FORMAT)?;
    let saved_step = r.u64("env_step")?;
    if saved_step != env_step {
        return Ok(Loaded::Stale { saved_step });
    }
    let mut last = [0f32; 6];
    r.f32s_into("last", &mut last)?;
    let words = r.u64s("recent", max_recent * EPISODE_LOG_WORDS)?;
    let recent = EpisodeLog::list_from_words(&words)
        .ok_or_else(|| r.error("corrupt field `recent`"))?
        .into();
    let env_bytes = r.u8s("env")?;
    env.load_state(env_bytes)
        .map_err(|e| Error::Input(format!("{}: {e}", path.display())))?;
    replay.load_state(&mut r)?;
    r.finish()?;
    Ok(Loaded::Restored(Restored {
        recent,
        last: stats_of(last),
    }))
}
