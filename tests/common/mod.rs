//! Helpers shared by the integration tests (each test file includes this
//! module with `mod common;`).

use std::path::{Path, PathBuf};

/// A scratch folder, removed when the test ends (kept if it fails, for a look).
pub struct Tmp(PathBuf);

impl std::ops::Deref for Tmp {
    type Target = Path;
    fn deref(&self) -> &Path {
        &self.0
    }
}

impl Drop for Tmp {
    fn drop(&mut self) {
        if !std::thread::panicking() {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}

/// A fresh, empty `batchsim-{suite}-{name}-{pid}` in the temp dir.
pub fn tmp(suite: &str, name: &str) -> Tmp {
    let d = std::env::temp_dir().join(format!("batchsim-{suite}-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    Tmp(d)
}

/// A gzip CSV of SUMO's trajectories (`tests/data/...`): its header's column
/// names and its data lines.
#[allow(dead_code)] // used by the SUMO replay suites only
pub fn gz_csv(path: &Path) -> (Vec<String>, Vec<String>) {
    use std::io::BufRead;
    let f = std::fs::File::open(path).unwrap();
    let mut lines = std::io::BufReader::new(flate2::read::GzDecoder::new(f)).lines();
    let header = lines.next().unwrap().unwrap();
    let header = header.split(',').map(String::from).collect();
    (header, lines.map(Result::unwrap).collect())
}

/// `batchsim train` options of a run of a few seconds (16 environments,
/// small batches, a short warm-up and validation).
#[allow(dead_code)] // used by the train and stop suites only
pub const SMALL_TRAIN: &[&str] = &[
    "--envs",
    "16",
    "--set",
    "sac.learning_starts=512",
    "--set",
    "sac.batch_size=64",
    "--set",
    "traffic.warmup_s=5",
    "--set",
    "run.validate_episodes=200",
    "--quiet",
];
