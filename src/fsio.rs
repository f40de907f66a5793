//! The one way batchsim replaces a file: write a temporary file beside it
//! (a name unique to this process and call, so concurrent writers never
//! share one), flush it to the disk (`fsync`), rename it over the target,
//! then flush the folder's entry. A reader sees the old file or the new
//! one, never a part; a failed write removes its temporary file and leaves
//! the old file as it was, and the error names the file and the OS reason.
//!
//! Checkpoints, the resume state, sweep markers, JSON reports and the run
//! folder's config all go through [`write_atomic`] or [`write_atomic_with`].

use crate::error::{Error, Result};
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

/// Calls of this process so far: part of every temporary name.
static CALLS: AtomicU64 = AtomicU64::new(0);

/// The temporary file of one write of `path`: hidden, in the same folder
/// (so that the rename stays on one filesystem), unique to this call.
fn temp_path(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let k = CALLS.fetch_add(1, Ordering::Relaxed);
    path.with_file_name(format!(".{name}.tmp.{}.{k}", std::process::id()))
}

/// Replace `path` by `bytes` atomically (see the module header).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    write_atomic_with(path, |w| w.write_all(bytes))
}

/// Replace `path` atomically by what `fill` writes into a buffered writer
/// (for large files written piece by piece, such as `resume.bin`).
pub fn write_atomic_with(
    path: &Path,
    fill: impl FnOnce(&mut BufWriter<File>) -> std::io::Result<()>,
) -> Result<()> {
    let tmp = temp_path(path);
    let written = write_then_sync(&tmp, fill);
    let renamed = written.and_then(|()| std::fs::rename(&tmp, path));
    if let Err(e) = renamed {
        let _ = std::fs::remove_file(&tmp);
        return Err(Error::io(path, e));
    }
    sync_parent(path);
    Ok(())
}

fn write_then_sync(
    tmp: &Path,
    fill: impl FnOnce(&mut BufWriter<File>) -> std::io::Result<()>,
) -> std::io::Result<()> {
    let mut w = BufWriter::with_capacity(1 << 20, File::create(tmp)?);
    fill(&mut w)?;
    let file = w.into_inner().map_err(|e| e.into_error())?;
    file.sync_all()
}

/// Flush the folder entry of a renamed file (best effort: some filesystems
/// refuse to open or sync a directory, and the data itself is already safe).
fn sync_parent(path: &Path) {
    #[cfg(unix)]
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        if let Ok(d) = File::open(dir) {
            let _ = d.sync_all();
        }
    }
}

/// The JSON text of every report batchsim writes or prints: pretty, object
/// keys in sorted order (so that files diff cleanly and do not depend on
/// the order of a struct's fields), a trailing newline.
pub fn json_text<T: serde::Serialize + ?Sized>(value: &T) -> String {
    let v = serde_json::to_value(value).expect("reports serialise to JSON");
    serde_json::to_string_pretty(&v).expect("JSON values print") + "\n"
}

/// [`json_text`] of `value`, written atomically to `path`.
pub fn write_json<T: serde::Serialize + ?Sized>(path: &Path, value: &T) -> Result<()> {
    write_atomic(path, json_text(value).as_bytes())
}

/// Read and parse a JSON file into `T`; errors name the file.
pub fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    serde_json::from_str(&text).map_err(|e| Error::Parse {
        origin: path.display().to_string(),
        message: e.to_string(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("batchsim-fsio-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn replaces_and_leaves_no_temp() {
        let dir = scratch("replace");
        let p = dir.join("x.json");
        write_atomic(&p, b"one").unwrap();
        write_atomic(&p, b"two").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"two");
        assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 1);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_failed_write_keeps_the_old_file_and_removes_its_temp() {
        let dir = scratch("fail");
        let p = dir.join("state.bin");
        write_atomic(&p, b"old").unwrap();
        let err = write_atomic_with(&p, |w| {
            w.write_all(b"partial")?;
            Err(std::io::Error::other("disk full (injected)"))
        })
        .unwrap_err();
        let msg = err.to_string();
        assert!(
            msg.contains("state.bin") && msg.contains("injected"),
            "{msg}"
        );
        assert_eq!(std::fs::read(&p).unwrap(), b"old");
        assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 1);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn temp_names_differ_per_call() {
        let p = Path::new("/x/y.json");
        assert_ne!(temp_path(p), temp_path(p));
    }

    #[test]
    fn json_round_trips() {
        let dir = scratch("json");
        let p = dir.join("v.json");
        write_json(&p, &vec![1.5, 2.0]).unwrap();
        assert_eq!(
            std::fs::read_to_string(&p).unwrap(),
            "[\n  1.5,\n  2.0\n]\n"
        );
        #[derive(serde::Serialize)]
        struct Unsorted {
            b: u8,
            a: u8,
        }
        assert_eq!(
            json_text(&Unsorted { b: 1, a: 2 }),
            "{\n  \"a\": 2,\n  \"b\": 1\n}\n"
        );
        let v: Vec<f64> = read_json(&p).unwrap();
        assert_eq!(v, [1.5, 2.0]);
        assert!(read_json::<Vec<f64>>(&dir.join("none.json"))
            .unwrap_err()
            .to_string()
            .contains("none.json"));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
