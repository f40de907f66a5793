//! SAC checkpoints as safetensors (one format for both backends, docs/MODEL.md §7):
//! every named tensor of [`super::nets::specs`] (parameters and, with
//! input batch norm, the running statistics `<net>.bn.running_mean` / `_var`),
//! the Adam state (`adam.<name>.m`, `adam.<name>.v`, `adam.step` as U64) and a
//! `__metadata__` entry `batchsim` holding a JSON object (network shape,
//! approach, `batch_norm: "true"` when on — absent means off, so files
//! without batch norm are unchanged — and whatever resume state the trainer
//! adds). The metadata is a single sorted JSON string so that the file
//! bytes are deterministic.
//! With `sac.actor_ema_horizon` > 0 the file also holds the actor's moving
//! average (`sac::ema`): `ema.<actor tensor>` as F64 and `ema.updates` (U64);
//! files without it load as before.
//! The metadata's `checksum` is `xxh3-64:<16 hex digits>` (`crate::checksum`)
//! of the file's content ([`content_sum`]: the metadata without `checksum`,
//! then every tensor in name order with its dtype, shape and bytes), so a
//! change of any tensor byte or metadata value is refused as corrupt. Files
//! without it (before 2026-12-24) load with a warning. The tensors and the
//! rest of the metadata are as before, so a run's weights are bit for bit
//! those of a build without checksums.
//! Files are written atomically: a temporary file in the same folder, then
//! `rename`.

use super::ema::ActorEma;
use super::nets::{moments_mut, param, param_mut, specs, specs_of, Buf, Dims, State};
use crate::checksum::{hex, parse_hex, Hasher, ALGORITHM};
use crate::error::{Error, Result};
use safetensors::tensor::{Dtype, TensorView};
use std::collections::{BTreeMap, HashMap};
use std::path::Path;

/// Format tag stored in the metadata.
pub const FORMAT: &str = "batchsim-sac-1";
/// Metadata key of the file's checksum.
pub const CHECKSUM: &str = "checksum";

fn dtype_name(d: Dtype) -> String {
    match d {
        Dtype::F32 => "F32".into(),
        Dtype::F64 => "F64".into(),
        Dtype::U64 => "U64".into(),
        other => format!("{other:?}"),
    }
}

/// The checksum of a checkpoint's content: XXH3-64 of the metadata map's
/// JSON without [`CHECKSUM`], then, for each tensor in name order, its
/// name, dtype, shape and data, each behind its length.
pub fn content_sum<'a>(
    meta: &BTreeMap<String, String>,
    tensors: impl IntoIterator<Item = (&'a str, Dtype, &'a [usize], &'a [u8])>,
) -> u64 {
    let mut h = Hasher::new();
    let mut put = |b: &[u8]| {
        h.update(&(b.len() as u64).to_le_bytes());
        h.update(b);
    };
    let mut m = meta.clone();
    m.remove(CHECKSUM);
    put(serde_json::to_string(&m)
        .expect("metadata serialises")
        .as_bytes());
    let mut ts: Vec<_> = tensors.into_iter().collect();
    ts.sort_by(|a, b| a.0.cmp(b.0));
    for (name, dtype, shape, data) in ts {
        put(name.as_bytes());
        put(dtype_name(dtype).as_bytes());
        let dims: Vec<u8> = shape
            .iter()
            .flat_map(|&d| (d as u64).to_le_bytes())
            .collect();
        put(&dims);
        put(data);
    }
    h.digest()
}

/// Check a checkpoint's bytes against the checksum in its metadata `meta`:
/// a mismatch is an error saying the file is corrupt; a file without a
/// checksum (an older batchsim) passes with a warning.
fn verify(path: &Path, bytes: &[u8], meta: &BTreeMap<String, String>) -> Result<()> {
    let Some(stored) = meta.get(CHECKSUM) else {
        eprintln!(
            "warning: {}: a checkpoint without a checksum (an older batchsim); \
             its tensors cannot be verified",
            path.display()
        );
        return Ok(());
    };
    let st = safetensors::SafeTensors::deserialize(bytes).map_err(|e| bad(path, e))?;
    let tensors = st.tensors();
    let computed = content_sum(
        meta,
        tensors
            .iter()
            .map(|(n, t)| (n.as_str(), t.dtype(), t.shape(), t.data())),
    );
    let want = format!("{ALGORITHM}:{}", hex(computed));
    let well_formed = stored
        .strip_prefix(ALGORITHM)
        .and_then(|s| s.strip_prefix(':'))
        .and_then(parse_hex)
        .is_some();
    if *stored != want {
        return Err(Error::Input(format!(
            "{}: corrupt: its content hashes to {want}, its metadata says {stored}{}; \
             the file was damaged after it was written and is not used",
            path.display(),
            if well_formed { "" } else { " (malformed)" }
        )));
    }
    Ok(())
}

/// What the file claims to hold; compared before any tensor is read.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Identity {
    pub approach: String,
    pub dims: Dims,
    /// Input batch norm (`sac.batch_norm`) on.
    pub batch_norm: bool,
}

impl std::fmt::Display for Identity {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let d = self.dims;
        write!(
            f,
            "approach {}, obs {}, act {}, hidden {}, sac.batch_norm = {}",
            self.approach, d.obs, d.act, d.hidden, self.batch_norm
        )
    }
}

fn f32_bytes(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

/// Write `state`, the actor's moving average `ema` if any, and `extra`
/// metadata to `path` atomically.
pub fn save(
    path: &Path,
    id: &Identity,
    state: &State,
    ema: Option<&ActorEma>,
    extra: &BTreeMap<String, String>,
) -> Result<()> {
    assert_eq!(
        id.batch_norm,
        state.batch_norm(),
        "identity and state disagree"
    );
    let specs = specs_of(state);
    let mut owned: Vec<(String, Vec<usize>, Dtype, Vec<u8>)> = Vec::new();
    let mut s = state.clone();
    for sp in &specs {
        owned.push((
            sp.name.clone(),
            sp.shape.clone(),
            Dtype::F32,
            f32_bytes(param(&s, sp)),
        ));
        if sp.trainable {
            let (m, v) = moments_mut(&mut s, sp);
            owned.push((
                format!("adam.{}.m", sp.name),
                sp.shape.clone(),
                Dtype::F32,
                f32_bytes(m),
            ));
            owned.push((
                format!("adam.{}.v", sp.name),
                sp.shape.clone(),
                Dtype::F32,
                f32_bytes(v),
            ));
        }
    }
    owned.push((
        "adam.step".into(),
        vec![1],
        Dtype::U64,
        state.step.to_le_bytes().to_vec(),
    ));
    if let Some(e) = ema {
        for sp in specs.iter().filter(|sp| sp.buf == Buf::Actor) {
            let w = &e.weights()[sp.range.clone()];
            let bytes = w.iter().flat_map(|x| x.to_le_bytes()).collect();
            owned.push((
                format!("ema.{}", sp.name),
                sp.shape.clone(),
                Dtype::F64,
                bytes,
            ));
        }
        owned.push((
            "ema.updates".into(),
            vec![1],
            Dtype::U64,
            e.updates().to_le_bytes().to_vec(),
        ));
    }
    let mut meta: BTreeMap<String, String> = extra.clone();
    meta.insert("format".into(), FORMAT.into());
    meta.insert("approach".into(), id.approach.clone());
    meta.insert("obs_dim".into(), id.dims.obs.to_string());
    meta.insert("act_dim".into(), id.dims.act.to_string());
    meta.insert("hidden".into(), id.dims.hidden.to_string());
    if id.batch_norm {
        meta.insert("batch_norm".into(), "true".into());
    }
    let sum = content_sum(
        &meta,
        owned
            .iter()
            .map(|(n, shape, dt, bytes)| (n.as_str(), *dt, shape.as_slice(), bytes.as_slice())),
    );
    meta.insert(CHECKSUM.into(), format!("{ALGORITHM}:{}", hex(sum)));
    let json = serde_json::to_string(&meta).expect("metadata serialises");
    let views = owned.iter().map(|(n, shape, dt, bytes)| {
        (
            n.clone(),
            TensorView::new(*dt, shape.clone(), bytes).expect("tensor view"),
        )
    });
    let info = HashMap::from([("batchsim".to_string(), json)]);
    let bytes = safetensors::serialize(views, Some(info))
        .map_err(|e| Error::Input(format!("{}: {e}", path.display())))?;
    crate::fsio::write_atomic(path, &bytes)
}

/// Read the identity and metadata of a checkpoint (verified against its
/// checksum) without loading its tensors.
pub fn read_meta(path: &Path) -> Result<(Identity, BTreeMap<String, String>)> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let (id, meta) = meta_of(path, &bytes)?;
    verify(path, &bytes, &meta)?;
    Ok((id, meta))
}

fn bad(path: &Path, what: impl std::fmt::Display) -> Error {
    Error::Parse {
        origin: path.display().to_string(),
        message: format!("corrupt or not a batchsim SAC checkpoint: {what}"),
    }
}

fn meta_of(path: &Path, bytes: &[u8]) -> Result<(Identity, BTreeMap<String, String>)> {
    let (_, md) = safetensors::SafeTensors::read_metadata(bytes).map_err(|e| bad(path, e))?;
    let json = md
        .metadata()
        .as_ref()
        .and_then(|m| m.get("batchsim"))
        .ok_or_else(|| bad(path, "no `batchsim` metadata"))?;
    let meta: BTreeMap<String, String> = serde_json::from_str(json).map_err(|e| bad(path, e))?;
    let num = |k: &str| -> Result<usize> {
        meta.get(k)
            .and_then(|v| v.parse().ok())
            .ok_or_else(|| bad(path, format!("missing `{k}`")))
    };
    let dims = Dims {
        obs: num("obs_dim")?,
        act: num("act_dim")?,
        hidden: num("hidden")?,
    };
    let approach = meta.get("approach").cloned().unwrap_or_default();
    let batch_norm = match meta.get("batch_norm").map(String::as_str) {
        None | Some("false") => false,
        Some("true") => true,
        Some(v) => return Err(bad(path, format!("`batch_norm` is {v:?}"))),
    };
    Ok((
        Identity {
            approach,
            dims,
            batch_norm,
        },
        meta,
    ))
}

/// What [`load`] returns: the state, the metadata and, when asked for, the
/// actor's moving average (`None` if the file has none).
pub type Loaded = (State, BTreeMap<String, String>, Option<ActorEma>);

/// Load a checkpoint that must match `want` (approach, network shape and
/// batch norm); a mismatch is refused with a message naming both. With
/// `ema_horizon` the actor's moving average is read too, with that horizon
/// (`None` when the file was trained with `sac.actor_ema_horizon = 0` or by
/// an older version).
pub fn load(path: &Path, want: &Identity, ema_horizon: Option<f64>) -> Result<Loaded> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let (got, meta) = meta_of(path, &bytes)?;
    verify(path, &bytes, &meta)?;
    if got != *want {
        return Err(Error::Input(format!(
            "{}: checkpoint holds {got}, but this run needs {want}",
            path.display()
        )));
    }
    let st = safetensors::SafeTensors::deserialize(&bytes).map_err(|e| bad(path, e))?;
    let mut s = State::zeros(want.dims);
    if want.batch_norm {
        s = s.with_batch_norm();
    }
    let read = |name: &str, shape: &[usize], out: &mut [f32]| -> Result<()> {
        let t = st
            .tensor(name)
            .map_err(|e| bad(path, format!("{name}: {e}")))?;
        if t.dtype() != Dtype::F32 || t.shape() != shape {
            return Err(bad(
                path,
                format!(
                    "{name}: {:?} {:?}, expected F32 {shape:?}",
                    t.dtype(),
                    t.shape()
                ),
            ));
        }
        for (o, c) in out.iter_mut().zip(t.data().chunks_exact(4)) {
            *o = f32::from_le_bytes([c[0], c[1], c[2], c[3]]);
        }
        Ok(())
    };
    for sp in specs(want.dims, want.batch_norm) {
        read(&sp.name, &sp.shape, param_mut(&mut s, &sp))?;
        if sp.trainable {
            let (m, v) = moments_mut(&mut s, &sp);
            read(&format!("adam.{}.m", sp.name), &sp.shape, m)?;
            read(&format!("adam.{}.v", sp.name), &sp.shape, v)?;
        }
        debug_assert!(sp.buf != Buf::LogAlpha || sp.shape == [1]);
    }
    let t = st
        .tensor("adam.step")
        .map_err(|e| bad(path, format!("adam.step: {e}")))?;
    let d = t.data();
    if t.dtype() != Dtype::U64 || d.len() != 8 {
        return Err(bad(path, "adam.step is not one U64"));
    }
    s.step = u64::from_le_bytes(d.try_into().expect("8 bytes"));
    let ema = match ema_horizon {
        Some(h) => read_ema(path, &st, want, h)?,
        None => None,
    };
    Ok((s, meta, ema))
}

/// The actor's moving average among the tensors `st` of the checkpoint at
/// `path` (already checked to match `want`), with horizon `horizon`.
fn read_ema(
    path: &Path,
    st: &safetensors::SafeTensors<'_>,
    want: &Identity,
    horizon: f64,
) -> Result<Option<ActorEma>> {
    let Ok(t) = st.tensor("ema.updates") else {
        return Ok(None);
    };
    let d = t.data();
    if t.dtype() != Dtype::U64 || d.len() != 8 {
        return Err(bad(path, "ema.updates is not one U64"));
    }
    let updates = u64::from_le_bytes(d.try_into().expect("8 bytes"));
    let actor: Vec<_> = specs(want.dims, want.batch_norm)
        .into_iter()
        .filter(|sp| sp.buf == Buf::Actor)
        .collect();
    let n = actor.iter().map(|sp| sp.range.end).max().unwrap_or(0);
    let mut w = vec![0f64; n];
    for sp in &actor {
        let name = format!("ema.{}", sp.name);
        let t = st
            .tensor(&name)
            .map_err(|e| bad(path, format!("{name}: {e}")))?;
        if t.dtype() != Dtype::F64 || t.shape() != sp.shape.as_slice() {
            return Err(bad(
                path,
                format!(
                    "{name}: {:?} {:?}, expected F64 {:?}",
                    t.dtype(),
                    t.shape(),
                    sp.shape
                ),
            ));
        }
        for (o, c) in w[sp.range.clone()].iter_mut().zip(t.data().chunks_exact(8)) {
            *o = f64::from_le_bytes(c.try_into().expect("8 bytes"));
        }
    }
    Ok(Some(ActorEma::from_parts(horizon, updates, w)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sac::{Backend, Learner};
    use crate::Config;

    #[test]
    fn a_changed_byte_or_value_is_refused_and_old_files_load() {
        let dir = std::env::temp_dir().join(format!("batchsim-ckpt-sum-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("c.safetensors");
        let cfg = Config::default();
        let mut l = Learner::new(&cfg, 12, 2, 3, Backend::Fused).unwrap();
        let extra = BTreeMap::from([("train.env_step".to_string(), "2000".to_string())]);
        l.save_with(&p, &extra).unwrap();
        let good = std::fs::read(&p).unwrap();
        let (_, meta) = read_meta(&p).unwrap();
        assert!(meta[CHECKSUM].starts_with("xxh3-64:"), "{meta:?}");
        l.load(&p).unwrap();
        let header = 8 + u64::from_le_bytes(good[..8].try_into().unwrap()) as usize;
        // A flipped bit in a tensor (the middle of the file, and its last byte).
        for at in [header + (good.len() - header) / 2, good.len() - 1] {
            let mut bad = good.clone();
            bad[at] ^= 0x04;
            std::fs::write(&p, &bad).unwrap();
            let e = l.load(&p).unwrap_err().to_string();
            assert!(e.contains("c.safetensors") && e.contains("corrupt"), "{e}");
        }
        // A metadata value changed by one digit.
        let mut bad = good.clone();
        let find = |from: usize, pat: &[u8]| {
            from + bad[from..header]
                .windows(pat.len())
                .position(|w| w == pat)
                .unwrap()
        };
        let at = find(find(8, b"train.env_step"), b"2000");
        bad[at + 3] = b'1';
        std::fs::write(&p, &bad).unwrap();
        let e = read_meta(&p).unwrap_err().to_string();
        assert!(e.contains("corrupt"), "{e}");
        // The same file without a checksum (an older batchsim) still loads.
        let st = safetensors::SafeTensors::deserialize(&good).unwrap();
        let mut m = meta.clone();
        m.remove(CHECKSUM);
        let info = HashMap::from([("batchsim".to_string(), serde_json::to_string(&m).unwrap())]);
        let old = safetensors::serialize(st.tensors(), Some(info)).unwrap();
        std::fs::write(&p, &old).unwrap();
        let loaded = l.load(&p).unwrap();
        assert!(!loaded.contains_key(CHECKSUM));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
