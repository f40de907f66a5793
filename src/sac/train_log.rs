//! The run folder's logs: `training.csv` (one row every `log_every`
//! environment steps and at the end; on resume trimmed to the checkpoint's
//! step and appended to, so a resumed run's rows equal an uninterrupted
//! one's but for the timing column), the grid that logs and checkpoints
//! fall on, and the progress bar.

use super::train_state::{summary, Run};
use super::trainer::TrainOptions;
use crate::error::{Error, Result};
use crate::vecenv::VecEnv;
use indicatif::ProgressBar;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// The first multiple of `every` after `x` (the log / checkpoint grid, so
/// a resumed run logs and saves where an uninterrupted one does).
pub(super) fn next_on_grid(x: u64, every: u64) -> u64 {
    (x / every.max(1) + 1) * every.max(1)
}

/// Drop the rows of a log logged after `env_step` (by a run killed after its
/// last checkpoint), and a last line cut short without its newline (killed
/// mid-write), so that the resumed run's rows follow on whole; a file left
/// without even its `header` gets it back.
fn trim_csv(path: &Path, header: &str, env_step: u64) -> Result<()> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let whole = text.rfind('\n').map_or("", |end| &text[..=end]);
    let keep = |l: &&str| {
        l.split(',')
            .next()
            .and_then(|f| f.parse::<u64>().ok())
            .is_none_or(|s| s <= env_step)
    };
    let mut kept: Vec<&str> = whole.lines().filter(keep).collect();
    if kept.len() < text.lines().count() {
        if kept.is_empty() {
            kept.push(header);
        }
        let mut out = kept.join("\n");
        out.push('\n');
        crate::fsio::write_atomic(path, out.as_bytes())?;
    }
    Ok(())
}

/// Open a csv log of the run folder: fresh with its `header`, or — when
/// resuming at `resumed_at` and the file exists — trimmed to the rows up to
/// that step and appended to.
pub(super) fn open_log(
    path: &Path,
    header: &str,
    resumed_at: Option<u64>,
) -> Result<std::fs::File> {
    let append = match resumed_at {
        Some(step) if path.exists() => {
            trim_csv(path, header, step)?;
            true
        }
        _ => false,
    };
    let mut f = std::fs::OpenOptions::new()
        .create(true)
        .append(append)
        .write(true)
        .truncate(!append)
        .open(path)
        .map_err(|e| Error::io(path, e))?;
    if !append {
        writeln!(f, "{header}").map_err(|e| Error::io(path, e))?;
    }
    Ok(f)
}

/// `training.csv`: one row every `log_every` env steps and at the end.
pub(super) struct Log {
    csv: std::fs::File,
    path: PathBuf,
    every: u64,
    next: u64,
    since: Instant,
    since_step: u64,
}

/// The header of `training.csv`.
const TRAINING_CSV_HEADER: &str = "env_step,episodes,episodic_reward,critic_loss,actor_loss,alpha,collision_rate,stop_rate,success_rate,near_miss_reward,steps_per_s";

impl Log {
    pub(super) fn open(dir: &Path, every: u64, env_step: u64, resumed: bool) -> Result<Self> {
        let path = dir.join("training.csv");
        let csv = open_log(&path, TRAINING_CSV_HEADER, resumed.then_some(env_step))?;
        Ok(Self {
            csv,
            path,
            every,
            next: next_on_grid(env_step, every),
            since: Instant::now(),
            since_step: env_step,
        })
    }

    /// Write a row when due (on the grid, or at the end of the run).
    pub(super) fn row<E: VecEnv>(
        &mut self,
        run: &Run<'_, E>,
        total: u64,
        bar: &ProgressBar,
    ) -> Result<()> {
        let env_step = run.c.env_step;
        if env_step < self.next && env_step < total {
            return Ok(());
        }
        let r = summary(&run.recent);
        let sps =
            (env_step - self.since_step) as f64 / self.since.elapsed().as_secs_f64().max(1e-9);
        let l = &run.last;
        // One write per row: a process killed mid-row leaves no row torn
        // at a field (the file is unbuffered, each write! piece a syscall).
        let line = format!(
            "{env_step},{},{:.6},{},{},{},{:.4},{:.4},{:.4},{:.6},{sps:.1}\n",
            run.c.episodes,
            r.reward,
            l.critic_loss,
            l.actor_loss,
            l.alpha,
            r.collision_rate,
            r.stop_rate,
            r.success_rate,
            r.near_miss
        );
        self.csv
            .write_all(line.as_bytes())
            .map_err(|e| Error::io(&self.path, e))?;
        bar.set_message(format!(
            "{sps:.0} steps/s  R {:.3}  coll {:.1}%  stop {:.1}%",
            r.reward,
            r.collision_rate * 100.0,
            r.stop_rate * 100.0
        ));
        (self.since, self.since_step) = (Instant::now(), env_step);
        self.next += self.every.max(1);
        Ok(())
    }

    /// Flush the rows to the disk (`fsync`).
    pub(super) fn sync(&mut self) -> Result<()> {
        self.csv.flush().map_err(|e| Error::io(&self.path, e))?;
        self.csv.sync_data().map_err(|e| Error::io(&self.path, e))
    }
}

pub(super) fn progress_bar(opts: &TrainOptions, total: u64) -> ProgressBar {
    if opts.quiet || !std::io::IsTerminal::is_terminal(&std::io::stderr()) {
        return ProgressBar::hidden();
    }
    let b = ProgressBar::new(total);
    b.set_style(
        indicatif::ProgressStyle::with_template("{bar:30} {pos}/{len} {msg}").expect("template"),
    );
    b
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Rows past the checkpoint and a last line cut short go; a file cut
    /// inside its header gets the header back; an intact one is untouched.
    #[test]
    fn trim_keeps_whole_rows_up_to_the_checkpoint() {
        let dir = std::env::temp_dir().join(format!("batchsim-trim-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("log.csv");
        let trimmed = |text: &str, step: u64| {
            std::fs::write(&p, text).unwrap();
            trim_csv(&p, "env_step,x", step).unwrap();
            std::fs::read_to_string(&p).unwrap()
        };
        let head = "env_step,x\n";
        let rows = format!("{head}100,a\n200,b\n");
        assert_eq!(trimmed(&format!("{rows}300,c\n"), 200), rows);
        // Cut inside a row whose step is kept: "10" would merge with the
        // next row appended.
        assert_eq!(trimmed(&format!("{rows}10"), 400), rows);
        assert_eq!(trimmed("env_st", 400), head);
        assert_eq!(trimmed(&rows, 400), rows);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
