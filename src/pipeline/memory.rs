//! What each pipeline allocates per environment and per replay row,
//! estimated from the allocations' own sizes (`BatchEnv::bytes_for`,
//! `Replay::bytes_for`, `Learner::act_bytes_for`) and checked against the
//! memory available (`mem::ensure_fits`) before the first large allocation,
//! so that an impossible size is refused at once (exit code 2) instead of
//! growing until the machine runs out. Each part names the option that sets
//! its size.

use crate::env::BatchEnv;
use crate::eval::VALIDATION_ENVS;
use crate::mem::Item;
use crate::sac::{Learner, Replay};
use crate::Config;

/// `n` environments of `cfg`, their size set by `option`.
pub fn envs(cfg: &Config, n: usize, option: &str) -> Item {
    Item::new(
        format!(
            "{n} environments ({option}; traffic.max_vehicles = {})",
            cfg.traffic.max_vehicles
        ),
        BatchEnv::bytes_for(cfg, n),
    )
}

/// Evaluation of `cfg`'s policy on `n` environments: the environments,
/// the action rows and the actor's inference on every row.
pub fn eval(cfg: &Config, n: usize, option: &str) -> Vec<Item> {
    let a = cfg.run.approach;
    let rows = (n as u64).saturating_mul(a.act_dim() as u64 * 4);
    let act = Learner::act_bytes_for(cfg, a.obs_dim(), a.act_dim(), n);
    vec![
        envs(cfg, n, option),
        Item::new(
            format!("actions and inference on {n} rows"),
            rows.saturating_add(act),
        ),
    ]
}

/// Training `cfg` (`pipeline::train_run`): `run.envs` environments and, at
/// its peak, their snapshot for `resume.bin` (or, when resuming, the file
/// read back: `resume_bytes`), `sac.buffer_size` replay rows, acting on
/// every row, and the validator's 1024 environments with the copy each
/// validation runs on.
pub fn train(cfg: &Config, resume_bytes: u64) -> Vec<Item> {
    let (a, n, s) = (cfg.run.approach, cfg.run.envs, &cfg.sac);
    let env = BatchEnv::bytes_for(cfg, n);
    let mut val = BatchEnv::bytes_for(cfg, VALIDATION_ENVS);
    if cfg.run.validate_every > 0 {
        val = val.saturating_mul(2).saturating_add(Learner::act_bytes_for(
            cfg,
            a.obs_dim(),
            a.act_dim(),
            VALIDATION_ENVS,
        ));
    }
    vec![
        envs(cfg, n, "--envs, run.envs"),
        Item::new(
            "their snapshot in resume.bin (or the file read back)",
            env.max(resume_bytes),
        ),
        Item::new(
            format!("{} replay rows (sac.buffer_size)", s.buffer_size),
            Replay::bytes_for(a.obs_dim(), a.act_dim(), s.buffer_size, s.batch_size),
        ),
        Item::new(
            format!("acting on {n} rows"),
            Learner::act_bytes_for(cfg, a.obs_dim(), a.act_dim(), n),
        ),
        Item::new(format!("validation on {VALIDATION_ENVS} environments"), val),
    ]
}

/// The total of `items`.
pub fn total(items: &[Item]) -> u64 {
    items.iter().fold(0u64, |s, i| s.saturating_add(i.bytes))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The figures grow with the sizes that set them, and an impossible size
    /// is refused, naming the option, without being allocated.
    #[test]
    fn estimates_follow_their_options() {
        let cfg = Config::default();
        let t = total(&train(&cfg, 0));
        // ≈ 7.3 KB per environment, ≈ 112 B per replay row at the defaults.
        let per_env = BatchEnv::bytes_for(&cfg, 1000) as f64 / 1000.0;
        assert!((6_000.0..9_000.0).contains(&per_env), "{per_env}");
        assert!((100e6..200e6).contains(&(t as f64)), "{t}");
        let mut big = cfg.clone();
        big.sac.buffer_size = 10_000_000;
        assert!(total(&train(&big, 0)) > t + 1_000_000_000);
        let items = eval(&cfg, usize::MAX / 2, "--envs");
        let avail = crate::mem::Available {
            bytes: 1 << 40,
            source: "test".into(),
        };
        let e = crate::mem::check(&items, &avail).unwrap_err().to_string();
        assert!(e.contains("--envs") && e.contains("environments"), "{e}");
    }
}
