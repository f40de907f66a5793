//! The trainer's resume state beside the checkpoint: `resume.bin` holds what
//! `checkpoint.safetensors` does not — the replay buffer's filled rows, the
//! environments' full dynamic state (`VecEnv::save_state`), the recent
//! episodes behind the rates of `training.csv` and the last update's
//! statistics — so that `train --resume` continues bit-identically.
//!
//! Format: a [`crate::snapshot`] (little-endian fields, raw f32 / f64 bits):
//! `format = "batchsim-resume-2"`, `xxh3_64` (the checksum, below),
//! `env_step`, `last` (6 f32), `recent` (7 words per episode), `env` (the
//! environment's own snapshot) and the replay fields. Size ≈ 4·(2·obs +
//! act + 2) bytes per stored transition plus the environment (≈ 7 KB per
//! merge environment): about 112 MB for co-opt's 1 M-transition buffer and
//! 2 MB for 256 environments.
//!
//! The checksum is XXH3-64 (`crate::checksum`) of the whole file with the
//! checksum's own 8 bytes (file offset 50..58) read as zeros; it is computed
//! while the file streams out and written into its slot last. A file whose
//! content does not hash to it is refused as corrupt, naming the file.
//! Files of `batchsim-resume-1` (before 2026-12-24) have no checksum field
//! and are read with a warning that they cannot be verified.
//!
//! The trainer writes the state of a checkpoint to `resume.next.bin` first,
//! then the checkpoint, which records the state's checksum and step, then
//! moves `resume.next.bin` over `resume.bin` (`super::train_state::Run::save`):
//! so [`load_paired`] looks for the checksum the checkpoint names in both
//! files. A missing or stale file (older batchsim, files removed or copied
//! by hand) is reported to the caller, which falls back to a
//! non-bit-identical continuation.

use super::learner::UpdateStats;
use super::replay::Replay;
use crate::checksum::{hex, Hasher, Hashing, ALGORITHM};
use crate::error::{Error, Result};
use crate::snapshot::{Reader, Writer};
use crate::vecenv::{EpisodeLog, VecEnv, EPISODE_LOG_WORDS, EPISODE_LOG_WORDS_V1};
use std::collections::VecDeque;
use std::io::{Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

/// File name of the resume state inside the run folder.
pub const RESUME: &str = "resume.bin";
/// The resume state of a checkpoint being committed (see the module header).
pub const RESUME_NEXT: &str = "resume.next.bin";
/// Format tag of the file.
pub const FORMAT: &str = "batchsim-resume-2";
/// Format tag of files without a checksum (read with a warning; their
/// episode logs have no near-miss term, their environment snapshot is of
/// format 1).
pub const FORMAT_V1: &str = "batchsim-resume-1";
/// Name of the checksum field, the file's second.
const SUM_FIELD: &str = "xxh3_64";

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
    /// The file belongs to another step than the checkpoint, or no file
    /// holds the state the checkpoint names (nothing restored): why.
    Stale(String),
}

/// The first two fields of a file of [`FORMAT`] with checksum `sum`.
fn header(sum: u64) -> Vec<u8> {
    let mut w = Writer::bytes();
    w.str("format", FORMAT);
    w.u64(SUM_FIELD, sum);
    w.into_bytes()
}

/// Bytes of the two header fields; the checksum is their last 8.
const HEADER_LEN: usize = 58;
const SUM_AT: usize = HEADER_LEN - 8;

/// The first field of a file of [`FORMAT_V1`].
fn header_v1() -> Vec<u8> {
    let mut w = Writer::bytes();
    w.str("format", FORMAT_V1);
    w.into_bytes()
}

/// The checksum of a file's bytes: XXH3-64 with the checksum slot as zeros.
fn content_sum(bytes: &[u8]) -> u64 {
    let mut h = Hasher::new();
    h.update(&bytes[..SUM_AT]);
    h.update(&[0; 8]);
    h.update(&bytes[HEADER_LEN..]);
    h.digest()
}

fn is_v2(bytes: &[u8]) -> bool {
    bytes.len() >= HEADER_LEN && bytes[..SUM_AT] == header(0)[..SUM_AT]
}

/// The refusal of a damaged file.
fn corrupt(path: &Path, what: impl std::fmt::Display) -> Error {
    Error::Input(format!(
        "{}: corrupt: {what}; it does not hold the state that was saved, so it is not used \
         (remove it to resume without it, not bit-identically)",
        path.display()
    ))
}

/// The checksum a file's header claims, reading only the header; `None`
/// when it has none (a file of [`FORMAT_V1`], or not a resume state).
pub fn stored_checksum(path: &Path) -> Result<Option<u64>> {
    let mut head = Vec::with_capacity(HEADER_LEN);
    std::fs::File::open(path)
        .and_then(|f| f.take(HEADER_LEN as u64).read_to_end(&mut head))
        .map_err(|e| Error::io(path, e))?;
    Ok(is_v2(&head).then(|| u64::from_le_bytes(head[SUM_AT..].try_into().expect("8 bytes"))))
}

/// The bytes of the resume state at `path`, checked: its checksum, or
/// `None` for a file of [`FORMAT_V1`] (with a warning on stderr); a file
/// whose content does not match its checksum, or of neither format, is an
/// error saying it is corrupt.
pub fn read_verified(path: &Path) -> Result<(Vec<u8>, Option<u64>)> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    if is_v2(&bytes) {
        let stored = u64::from_le_bytes(bytes[SUM_AT..HEADER_LEN].try_into().expect("8 bytes"));
        let computed = content_sum(&bytes);
        if stored != computed {
            return Err(corrupt(
                path,
                format!(
                    "its content hashes to {ALGORITHM} {}, its header says {}",
                    hex(computed),
                    hex(stored)
                ),
            ));
        }
        return Ok((bytes, Some(stored)));
    }
    if bytes.starts_with(&header_v1()) {
        eprintln!(
            "warning: {}: a resume state of {FORMAT_V1} (an older batchsim) has no checksum; \
             it cannot be verified",
            path.display()
        );
        return Ok((bytes, None));
    }
    Err(corrupt(
        path,
        format!("it does not begin with the header of {FORMAT} (or {FORMAT_V1})"),
    ))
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
/// (streamed through [`crate::fsio::write_atomic_with`]); returns its
/// checksum.
pub fn save<E: VecEnv + ?Sized>(
    path: &Path,
    env_step: u64,
    recent: &VecDeque<EpisodeLog>,
    last: &UpdateStats,
    replay: &Replay,
    env: &E,
) -> Result<u64> {
    let mut sum = 0;
    crate::fsio::write_atomic_with(path, |file| {
        let mut w = Writer::new(Hashing::new(&mut *file));
        w.str("format", FORMAT);
        w.u64(SUM_FIELD, 0);
        w.u64("env_step", env_step);
        w.f32s("last", &stats_words(last));
        w.u64s("recent", &EpisodeLog::list_to_words(recent));
        w.u8s("env", &env.save_state());
        replay.save_state(&mut w);
        sum = w.finish()?.digest();
        // The slot was hashed as zeros (`content_sum`); now it gets the value.
        file.seek(SeekFrom::Start(SUM_AT as u64))?;
        file.write_all(&sum.to_le_bytes())
    })?;
    Ok(sum)
}

/// Restore the resume state at `path` into `replay` (fresh) and `env`,
/// provided it was saved at `env_step` (the checkpoint's; checkpoints of
/// batchsim before 2026-12-24, which name no resume state). A shape
/// mismatch (other number of environments, widths, buffer capacity) or a
/// corrupt file is an error naming the file.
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
    let (bytes, sum) = read_verified(path)?;
    restore_from(
        path,
        &bytes,
        sum.is_some(),
        env_step,
        max_recent,
        replay,
        env,
    )
}

/// Restore the resume state whose checksum is `want` (the one the
/// checkpoint of `env_step` names) from the first of `candidates` that
/// holds it; returns what was restored and from which file. A corrupt file
/// is an error naming it; when no file holds the state, nothing is restored
/// (`Missing` when there is no file at all, else `Stale`).
pub fn load_paired<E: VecEnv + ?Sized>(
    candidates: &[&Path],
    want: u64,
    env_step: u64,
    max_recent: usize,
    replay: &mut Replay,
    env: &mut E,
) -> Result<(Loaded, Option<PathBuf>)> {
    let present: Vec<&Path> = candidates.iter().copied().filter(|p| p.exists()).collect();
    if present.is_empty() {
        return Ok((Loaded::Missing, None));
    }
    for &p in &present {
        if stored_checksum(p)? != Some(want) {
            continue;
        }
        let (bytes, _) = read_verified(p)?;
        return match restore_from(p, &bytes, true, env_step, max_recent, replay, env)? {
            Loaded::Stale(why) => Err(corrupt(
                p,
                format!("it has the checkpoint's checksum, but {why}"),
            )),
            loaded => Ok((loaded, Some(p.to_path_buf()))),
        };
    }
    // None holds the checkpoint's state: a damaged file is refused (its
    // header may be what was damaged), anything else is merely stale.
    for &p in &present {
        read_verified(p)?;
    }
    let names: Vec<String> = present.iter().map(|p| p.display().to_string()).collect();
    Ok((
        Loaded::Stale(format!(
            "{} does not hold the state the checkpoint was saved with ({ALGORITHM} {})",
            names.join(" nor "),
            hex(want)
        )),
        None,
    ))
}

/// Parse checked bytes of the file at `path` (of [`FORMAT`] when `v2`,
/// else [`FORMAT_V1`]) and restore them if saved at `env_step`.
fn restore_from<E: VecEnv + ?Sized>(
    path: &Path,
    bytes: &[u8],
    v2: bool,
    env_step: u64,
    max_recent: usize,
    replay: &mut Replay,
    env: &mut E,
) -> Result<Loaded> {
    let mut r = Reader::new(bytes, path.display().to_string());
    if v2 {
        r.expect_str("format", FORMAT)?;
        r.u64(SUM_FIELD)?;
    } else {
        r.expect_str("format", FORMAT_V1)?;
    }
    let saved_step = r.u64("env_step")?;
    if saved_step != env_step {
        return Ok(Loaded::Stale(format!(
            "{} is of env step {saved_step}, the checkpoint of {env_step}",
            path.display()
        )));
    }
    let mut last = [0f32; 6];
    r.f32s_into("last", &mut last)?;
    let per_log = if v2 {
        EPISODE_LOG_WORDS
    } else {
        EPISODE_LOG_WORDS_V1
    };
    let words = r.u64s("recent", max_recent * per_log)?;
    let recent = EpisodeLog::list_from_words(&words, per_log)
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sac::toy_env::ToyEnv;

    fn scratch(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("batchsim-resume-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    /// A saved state of a few toy-env steps, and a fresh replay + env to load it into.
    fn saved(path: &Path) -> (u64, Replay, ToyEnv) {
        let mut env = ToyEnv::new(3, 5);
        let mut replay = Replay::new(env.obs_dim(), env.act_dim(), 64, 8, 1);
        let obs = env.observations().to_vec();
        let act = vec![0.25f32; 3];
        env.step(&act);
        replay.push_env(&obs, &act, &env);
        let sum = save(
            path,
            3,
            &VecDeque::new(),
            &UpdateStats::default(),
            &replay,
            &env,
        )
        .unwrap();
        (sum, Replay::new(3, 1, 64, 8, 1), ToyEnv::new(3, 9))
    }

    #[test]
    fn the_checksum_covers_every_byte_and_old_files_still_load() {
        let dir = scratch("sum");
        let p = dir.join(RESUME);
        let (sum, mut replay, mut env) = saved(&p);
        assert_eq!(header(0).len(), HEADER_LEN);
        assert_eq!(stored_checksum(&p).unwrap(), Some(sum));
        let good = std::fs::read(&p).unwrap();
        assert_eq!(content_sum(&good), sum);
        assert!(matches!(
            load(&p, 3, 10, &mut replay, &mut env).unwrap(),
            Loaded::Restored(_)
        ));
        // One flipped bit anywhere, the checksum slot included, is refused
        // as corrupt, naming the file.
        for at in [
            0,
            20,
            SUM_AT + 3,
            HEADER_LEN + 5,
            good.len() / 2,
            good.len() - 1,
        ] {
            let mut bad = good.clone();
            bad[at] ^= 0x10;
            std::fs::write(&p, &bad).unwrap();
            let e = load(&p, 3, 10, &mut replay, &mut env)
                .unwrap_err()
                .to_string();
            assert!(
                e.contains(RESUME) && e.contains("corrupt"),
                "byte {at}: {e}"
            );
        }
        // A truncated file too.
        std::fs::write(&p, &good[..good.len() - 9]).unwrap();
        let e = load(&p, 3, 10, &mut replay, &mut env)
            .unwrap_err()
            .to_string();
        assert!(e.contains("corrupt"), "{e}");
        // The same state as an older batchsim wrote it: no checksum field.
        let mut v1 = header_v1();
        v1.extend_from_slice(&good[HEADER_LEN..]);
        std::fs::write(&p, &v1).unwrap();
        assert_eq!(stored_checksum(&p).unwrap(), None);
        assert!(matches!(
            load(&p, 3, 10, &mut replay, &mut env).unwrap(),
            Loaded::Restored(_)
        ));
        assert!(matches!(
            load(&p, 4, 10, &mut replay, &mut env).unwrap(),
            Loaded::Stale(_)
        ));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn the_paired_state_is_found_in_either_file() {
        let dir = scratch("paired");
        let (cur, next) = (dir.join(RESUME), dir.join(RESUME_NEXT));
        let (sum, mut replay, mut env) = saved(&next);
        let cands = [cur.as_path(), next.as_path()];
        let (l, from) = load_paired(&cands, sum, 3, 10, &mut replay, &mut env).unwrap();
        assert!(matches!(l, Loaded::Restored(_)) && from.as_deref() == Some(next.as_path()));
        // Another state beside it does not matter; a wrong checksum is stale.
        std::fs::copy(&next, &cur).unwrap();
        let (l, _) = load_paired(&cands, sum ^ 1, 3, 10, &mut replay, &mut env).unwrap();
        assert!(
            matches!(l, Loaded::Stale(ref why) if why.contains(RESUME_NEXT)),
            "{l:?}"
        );
        // A damaged file that should hold it is refused.
        let mut bad = std::fs::read(&cur).unwrap();
        let k = bad.len() / 2;
        bad[k] ^= 1;
        std::fs::write(&cur, &bad).unwrap();
        std::fs::remove_file(&next).unwrap();
        let e = load_paired(&cands, sum, 3, 10, &mut replay, &mut env).unwrap_err();
        assert!(e.to_string().contains("corrupt"), "{e}");
        std::fs::remove_file(&cur).unwrap();
        let (l, _) = load_paired(&cands, sum, 3, 10, &mut replay, &mut env).unwrap();
        assert!(matches!(l, Loaded::Missing));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
