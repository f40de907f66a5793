//! The one way batchsim replaces a file: write a temporary file beside it
//! (a name unique to this process and call, so concurrent writers never
//! share one), flush it to the disk (`fsync`), rename it over the target,
//! then flush the folder's entry. A reader sees the old file or the new
//! one, never a part; a failed write removes its temporary file and leaves
//! the old file as it was, and the error names the file and the OS reason.
//!
//! Checkpoints, the resume state, sweep markers, JSON reports and the run
//! folder's config all go through [`write_atomic`] or [`write_atomic_with`];
//! [`replace`] moves a complete file over another the same way (the resume
//! state's commit, `sac::train_state`), and [`remove_stale_temps`] clears
//! the temporary files a killed process could not remove. Folders are made
//! with [`create_dir_all`], which names a part of the path that is a file.
//!
//! Unit tests can make one write fail at a chosen stage (`fault::inject`,
//! compiled only under `cfg(test)`), to check what a full disk leaves.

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

/// Make folder `dir` and its missing parents. Where a part of the path is
/// a file, the error says which (the OS only says "File exists").
pub fn create_dir_all(dir: &Path) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| match dir.ancestors().find(|a| a.is_file()) {
        Some(file) => Error::Input(format!(
            "cannot make the folder {}: {} is a file",
            dir.display(),
            file.display()
        )),
        None => Error::io(dir, e),
    })
}

/// The folder `path` is in, unless it is the current one (a bare name).
fn parent_dir(path: &Path) -> Option<&Path> {
    path.parent().filter(|d| !d.as_os_str().is_empty())
}

/// Make the folder `path` is written into, if it has one.
pub fn create_parent(path: &Path) -> Result<()> {
    parent_dir(path).map_or(Ok(()), create_dir_all)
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
    let written = write_then_sync(path, &tmp, fill);
    let renamed = written.and_then(|()| rename(path, &tmp, path));
    if let Err(e) = renamed {
        let _ = std::fs::remove_file(&tmp);
        return Err(Error::io(path, e));
    }
    sync_parent(path);
    Ok(())
}

fn write_then_sync(
    path: &Path,
    tmp: &Path,
    fill: impl FnOnce(&mut BufWriter<File>) -> std::io::Result<()>,
) -> std::io::Result<()> {
    let _ = path; // read by the test hook only
    let mut w = BufWriter::with_capacity(1 << 20, File::create(tmp)?);
    fill(&mut w)?;
    #[cfg(test)]
    fault::strike(path, fault::Stage::Write)?;
    let file = w.into_inner().map_err(|e| e.into_error())?;
    #[cfg(test)]
    fault::strike(path, fault::Stage::Sync)?;
    file.sync_all()
}

/// `std::fs::rename`, with the test hook of a write of `target`.
fn rename(target: &Path, from: &Path, to: &Path) -> std::io::Result<()> {
    #[cfg(test)]
    fault::strike(target, fault::Stage::Rename)?;
    let _ = target; // read by the test hook only
    std::fs::rename(from, to)
}

/// Move the complete, synced file `from` over `to` atomically (a reader
/// sees the old `to` or `from`'s content), then flush the folder's entry.
/// On failure both files stay as they were; the error names `to`.
pub fn replace(from: &Path, to: &Path) -> Result<()> {
    rename(to, from, to).map_err(|e| Error::io(to, e))?;
    sync_parent(to);
    Ok(())
}

/// Remove from `dir` the temporary files of earlier writes of the files
/// `names` (`.NAME.tmp.PID.K`), which a process killed in the middle of a
/// write leaves behind. Call it only where no other process writes these
/// files at the same time (a run folder being resumed). Returns how many
/// were removed.
pub fn remove_stale_temps(dir: &Path, names: &[&str]) -> usize {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return 0;
    };
    let prefixes: Vec<String> = names.iter().map(|n| format!(".{n}.tmp.")).collect();
    entries
        .flatten()
        .filter(|e| {
            let name = e.file_name();
            let name = name.to_string_lossy();
            prefixes.iter().any(|p| name.starts_with(p.as_str()))
        })
        .filter(|e| std::fs::remove_file(e.path()).is_ok())
        .count()
}

/// Whether `name` is the temporary file of a write (see [`temp_path`]).
pub fn is_temp_name(name: &str) -> bool {
    name.starts_with('.') && name.contains(".tmp.")
}

/// Failures injected into writes, for unit tests only: the next write of a
/// file with a given name fails at a given stage, as a full disk or a
/// failing device would make it fail, and the write's own cleanup runs as it
/// would then. Per thread, so that tests running in parallel do not see
/// each other's faults; each injected fault strikes once.
#[cfg(test)]
pub(crate) mod fault {
    use std::cell::RefCell;
    use std::path::Path;

    /// Where in a write the fault strikes.
    #[derive(Debug, Clone, Copy, PartialEq, Eq)]
    pub enum Stage {
        /// After the content went to the temporary file (ENOSPC while writing).
        Write,
        /// At the `fsync` of the temporary file.
        Sync,
        /// At the rename over the target (`write_atomic*` and [`super::replace`]).
        Rename,
    }

    /// Every stage, for tests that try each.
    pub const STAGES: [Stage; 3] = [Stage::Write, Stage::Sync, Stage::Rename];

    thread_local! {
        static NEXT: RefCell<Option<(String, Stage)>> = const { RefCell::new(None) };
    }

    /// The next write of a file named `name` (any folder) fails at `stage`.
    pub fn inject(name: &str, stage: Stage) {
        NEXT.with(|n| *n.borrow_mut() = Some((name.to_string(), stage)));
    }

    /// Whether an injected fault is still waiting to strike (then the write
    /// it was meant for never happened).
    pub fn pending() -> bool {
        NEXT.with(|n| n.borrow().is_some())
    }

    /// Forget a fault that has not struck.
    pub fn clear() {
        NEXT.with(|n| *n.borrow_mut() = None);
    }

    pub(super) fn strike(target: &Path, stage: Stage) -> std::io::Result<()> {
        let name = target.file_name().map(|n| n.to_string_lossy().into_owned());
        NEXT.with(|n| {
            let mut n = n.borrow_mut();
            match &*n {
                Some((want, s)) if Some(want) == name.as_ref() && *s == stage => {
                    *n = None;
                    Err(std::io::Error::new(
                        std::io::ErrorKind::StorageFull,
                        format!("no space left on device (injected at {stage:?})"),
                    ))
                }
                _ => Ok(()),
            }
        })
    }
}

/// Flush the folder entry of a renamed file (best effort: some filesystems
/// refuse to open or sync a directory, and the data itself is already safe).
fn sync_parent(path: &Path) {
    #[cfg(unix)]
    if let Some(dir) = parent_dir(path) {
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
    fn an_injected_fault_at_each_stage_keeps_the_old_file_and_no_temp() {
        let dir = scratch("inject");
        let p = dir.join("marker.json");
        write_atomic(&p, b"old").unwrap();
        for stage in fault::STAGES {
            fault::inject("marker.json", stage);
            let msg = write_atomic(&p, b"new").unwrap_err().to_string();
            assert!(
                msg.contains("marker.json") && msg.contains("no space left"),
                "{stage:?}: {msg}"
            );
            assert!(!fault::pending());
            assert_eq!(std::fs::read(&p).unwrap(), b"old", "{stage:?}");
            assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 1, "{stage:?}");
        }
        // A fault for another file leaves this one alone.
        fault::inject("other.json", fault::Stage::Write);
        write_atomic(&p, b"new").unwrap();
        assert!(fault::pending());
        fault::clear();
        assert_eq!(std::fs::read(&p).unwrap(), b"new");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn replace_moves_and_stale_temps_are_removed() {
        let dir = scratch("replace-move");
        let (a, b) = (dir.join("next.bin"), dir.join("state.bin"));
        write_atomic(&a, b"new").unwrap();
        write_atomic(&b, b"old").unwrap();
        fault::inject("state.bin", fault::Stage::Rename);
        assert!(replace(&a, &b)
            .unwrap_err()
            .to_string()
            .contains("state.bin"));
        assert_eq!(std::fs::read(&b).unwrap(), b"old");
        replace(&a, &b).unwrap();
        assert_eq!(std::fs::read(&b).unwrap(), b"new");
        assert!(!a.exists());
        // What a killed writer leaves: removed for the names given only.
        for n in [
            ".state.bin.tmp.1.0",
            ".state.bin.tmp.99.3",
            ".keep.json.tmp.1.0",
        ] {
            std::fs::write(dir.join(n), b"partial").unwrap();
            assert!(is_temp_name(n));
        }
        assert!(!is_temp_name("state.bin"));
        assert_eq!(remove_stale_temps(&dir, &["state.bin", "next.bin"]), 2);
        let mut left: Vec<String> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        left.sort();
        assert_eq!(left, [".keep.json.tmp.1.0", "state.bin"]);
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
