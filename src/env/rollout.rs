//! Block-major rollouts: many merge steps of each block of environments in
//! one parallel task, under a policy that acts on each observation row alone
//! (the built-in `constant` and `idm`, `policy::RowPolicy`).
//!
//! The lockstep loop — the policy over the whole batch, then
//! [`BatchEnv::step_unchecked`] — is what a learner needs, since its network
//! acts on all observations at once. It pays a rayon fork/join per step and
//! streams every environment's traffic columns (≈ 4 MB at 4096
//! environments) through the caches once per step. Environments never
//! interact, and a row-wise policy gives each environment the action it
//! would get in the batch, so a block can instead take `steps` steps in a
//! row while its columns stay in the core's own caches: the same states,
//! outputs and episodes as `steps` lockstep steps, bit for bit (the test
//! below holds the two to each other), in another order of work.

use super::batch::BatchEnv;
use super::stats::EpisodeStats;
use rayon::prelude::*;

impl BatchEnv {
    /// Take `steps` merge steps of every environment, each under the actions
    /// `policy(observation rows, action rows)` gives for the rows of its
    /// block; the policy must act on each row alone (any split of the rows
    /// gives the same actions). Each block runs all its steps in one rayon
    /// task.
    ///
    /// Afterwards the environments, the output columns and [`finished`]
    /// (the episodes of the last step) are as after `steps` lockstep steps
    /// under the same policy. Returns every episode that ended, block by
    /// block and within a block in the order they ended (lockstep lists
    /// them step by step; each environment's episodes keep their order).
    ///
    /// [`finished`]: BatchEnv::finished
    pub fn rollout<F>(&mut self, steps: u32, policy: &F) -> Vec<EpisodeStats>
    where
        F: Fn(&[f32], &mut [f32]) + Sync,
    {
        let ad = self.params.act_dim;
        let (p, blocks) = self.par_blocks();
        let per_block: Vec<Vec<EpisodeStats>> = blocks
            .map(|(b, mut out)| {
                let mut actions = vec![0f32; b.len() * ad];
                let mut ended = Vec::new();
                for _ in 0..steps {
                    policy(out.obs, &mut actions);
                    b.step(p, &actions, out.reborrow());
                    ended.extend_from_slice(&b.done);
                }
                ended
            })
            .collect();
        per_block.into_iter().flatten().collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::policy::Baseline;
    use crate::vecenv::VecEnv;
    use crate::{Approach, Config};

    /// `rollout(k)` under `constant` and `idm` equals k lockstep steps of the
    /// same policy for every approach: the whole snapshot (traffic columns,
    /// queues, streams, merging vehicles, episode accumulators), every
    /// output column, the last step's episodes and every episode that ended
    /// (per environment, in order), with a partial last block, and for one
    /// and two threads; the steps include merging vehicles before the
    /// junction, on it, with their backs on it past its end and beyond.
    #[test]
    fn rollout_equals_lockstep_steps() {
        for approach in [Approach::CoOpt, Approach::SeqPower, Approach::SeqAccel] {
            for name in ["constant:0", "constant:-1.5", "idm"] {
                let mut cfg = Config::default();
                cfg.run.approach = approach;
                let pt = crate::vehicle::Powertrain::from_config(&cfg).unwrap();
                let mut b = Baseline::parse(name, &cfg, 0).unwrap();
                let rp = b.row_wise().unwrap();
                let (n, k) = (45, 170);
                let mut lock = BatchEnv::with_block_size(&cfg, n, 3, 16).unwrap();
                let mut actions = vec![0f32; n * approach.act_dim()];
                let mut lock_eps = Vec::new();
                let g = &cfg.geometry;
                let mut seen = [0usize; 4];
                for _ in 0..k {
                    for e in 0..n {
                        let d = lock.merging_state(e).0;
                        let r = if d < g.junction_start {
                            0
                        } else if d < g.junction_end {
                            1
                        } else if d - g.vehicle_length < g.junction_end {
                            2
                        } else {
                            3
                        };
                        seen[r] += 1;
                    }
                    b.act(&pt, approach, lock.observations(), &mut actions);
                    lock.step_unchecked(&actions);
                    lock_eps.extend(lock.finished().copied());
                }
                let by_env = |mut v: Vec<EpisodeStats>| {
                    v.sort_by_key(|s| s.env); // stable: each env's order kept
                    v
                };
                let lock_eps = by_env(lock_eps);
                if name != "constant:-1.5" {
                    assert!(seen.iter().all(|&c| c > 10), "{name}: {seen:?}");
                }
                assert!(
                    lock_eps.len() > n / 2,
                    "{name}: {} episodes",
                    lock_eps.len()
                );
                for threads in [1, 2] {
                    let pool = rayon::ThreadPoolBuilder::new()
                        .num_threads(threads)
                        .build()
                        .unwrap();
                    let mut roll = BatchEnv::with_block_size(&cfg, n, 3, 16).unwrap();
                    let f =
                        |obs: &[f32], out: &mut [f32]| rp.act_rows(&pt, approach, true, obs, out);
                    let eps = pool.install(|| {
                        let mut e = roll.rollout(k / 2, &f);
                        e.extend(roll.rollout(k - k / 2, &f));
                        e
                    });
                    let at = format!("{approach:?} {name} threads {threads}");
                    assert_eq!(by_env(eps), lock_eps, "{at}");
                    assert!(roll.save_state() == lock.save_state(), "{at}: state");
                    assert_eq!(roll.observations(), lock.observations(), "{at}");
                    assert_eq!(roll.final_observations(), lock.final_observations(), "{at}");
                    assert_eq!(roll.rewards(), lock.rewards(), "{at}");
                    assert_eq!(roll.terminated(), lock.terminated(), "{at}");
                    assert_eq!(roll.truncated(), lock.truncated(), "{at}");
                    let last = |e: &BatchEnv| e.finished().copied().collect::<Vec<_>>();
                    assert_eq!(last(&roll), last(&lock), "{at}");
                }
            }
        }
    }
}
