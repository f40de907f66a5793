//! One process writes a run folder at a time: [`RunLock::take`] holds an
//! exclusive advisory lock (`flock`) on the folder itself, released when the
//! lock is dropped or the process dies (a killed writer never leaves a stale
//! lock behind). A second `train` on the same `--out`, or a second sweep
//! process reaching a run another one is writing (a scheduler's replacement
//! started while the old task is still stopping), is refused instead of
//! interleaving its logs with the first one's. Where a folder cannot be
//! opened as a file (not on Unix), no lock is taken.

use crate::error::{Error, Result};
use std::fs::{File, TryLockError};
use std::path::Path;

/// The held lock of a run folder (released on drop).
#[derive(Debug)]
pub struct RunLock {
    _file: Option<File>,
}

impl RunLock {
    /// Lock `dir` (which must exist) for this process, or say which folder
    /// another process is writing.
    pub fn take(dir: &Path) -> Result<Self> {
        let Ok(file) = File::open(dir) else {
            return Ok(Self { _file: None });
        };
        match file.try_lock() {
            Ok(()) => Ok(Self { _file: Some(file) }),
            Err(TryLockError::WouldBlock) => Err(Error::Input(format!(
                "{} is being written by another batchsim process (a second train, sweep or \
                 reproduce on the same folder); wait for it to end or stop it, then run again",
                dir.display()
            ))),
            // A file system without locks: go on unlocked, as before.
            Err(TryLockError::Error(_)) => Ok(Self { _file: None }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_second_lock_on_a_folder_is_refused_until_the_first_is_dropped() {
        let dir = std::env::temp_dir().join(format!("batchsim-lock-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let first = RunLock::take(&dir).unwrap();
        let m = RunLock::take(&dir).unwrap_err().to_string();
        assert!(
            m.contains("another batchsim process") && m.contains("batchsim-lock"),
            "{m}"
        );
        drop(first);
        RunLock::take(&dir).unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
