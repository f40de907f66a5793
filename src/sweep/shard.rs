//! Shards: which runs of a plan one process executes.
//!
//! `K/N` is **0-based**: shard K of N runs the runs whose plan index i
//! satisfies `i mod N == K` (round-robin, so every shard gets a mix of
//! approaches and seeds), with `0 ≤ K < N`. When `--shard` is not given the
//! shard comes from the environment, so one command line serves as
//! - a Slurm job array: `SLURM_ARRAY_TASK_ID`, with N from
//!   `SLURM_ARRAY_TASK_COUNT` or `MAX − MIN + 1` (K = (ID − MIN) / STEP, so
//!   `--array=1-8` works as well as `--array=0-7`);
//! - a Kubernetes Indexed Job: `JOB_COMPLETION_INDEX`, with N from `--shards N`
//!   or `BATCHSIM_SHARDS` (the Job's `completions`);
//! - anything else (GNU parallel, a shell loop): pass `--shard {}/N`.
//!
//! Without any of these, the process runs every run (shard 0/1).

use crate::error::{Error, Result};

/// Shard K of N (0-based).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

impl Default for Shard {
    fn default() -> Self {
        Shard { index: 0, count: 1 }
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

impl Shard {
    /// Build a shard, checking `count ≥ 1` and `index < count`; `what` names the source.
    pub fn new(index: usize, count: usize, what: &str) -> Result<Self> {
        if count == 0 {
            return Err(Error::Input(format!(
                "{what}: the shard count N must be at least 1"
            )));
        }
        if index >= count {
            return Err(Error::Input(format!(
                "{what}: shard index {index} is out of range for {count} shards \
                 (K is 0-based: 0 ≤ K < N, i.e. 0..={})",
                count - 1
            )));
        }
        Ok(Shard { index, count })
    }

    /// Parse `K/N` (0-based K).
    pub fn parse(s: &str) -> Result<Self> {
        let what = format!("--shard {s:?}");
        let bad = || {
            Error::Input(format!(
                "{what}: expected K/N with whole numbers, 0 ≤ K < N (e.g. 0/4)"
            ))
        };
        let (k, n) = s.split_once('/').ok_or_else(bad)?;
        let k: usize = k.trim().parse().map_err(|_| bad())?;
        let n: usize = n.trim().parse().map_err(|_| bad())?;
        Shard::new(k, n, &what)
    }

    /// Whether the run at plan index `i` belongs to this shard.
    pub fn contains(&self, i: usize) -> bool {
        i % self.count == self.index
    }

    /// Resolve the shard: `--shard` first, then Slurm's array variables, then
    /// a Kubernetes Indexed Job's index (count from `shards` / `BATCHSIM_SHARDS`),
    /// else everything. `env` looks a variable up (`std::env::var` in the binary).
    pub fn resolve(
        flag: Option<&str>,
        shards: Option<usize>,
        env: &dyn Fn(&str) -> Option<String>,
    ) -> Result<Self> {
        if let Some(s) = flag {
            return Shard::parse(s);
        }
        let num = |name: &str| -> Result<Option<usize>> {
            match env(name) {
                None => Ok(None),
                Some(v) if v.trim().is_empty() => Ok(None),
                Some(v) => v.trim().parse().map(Some).map_err(|_| {
                    Error::Input(format!(
                        "environment variable {name}={v:?}: expected a whole number"
                    ))
                }),
            }
        };
        if let Some(id) = num("SLURM_ARRAY_TASK_ID")? {
            let min = num("SLURM_ARRAY_TASK_MIN")?.unwrap_or(0);
            let step = num("SLURM_ARRAY_TASK_STEP")?.unwrap_or(1).max(1);
            let count = match (num("SLURM_ARRAY_TASK_COUNT")?, num("SLURM_ARRAY_TASK_MAX")?) {
                (Some(c), _) => c,
                (None, Some(max)) if max >= min => (max - min) / step + 1,
                _ => shards
                    .or(num("BATCHSIM_SHARDS")?)
                    .ok_or_else(|| Error::Input("SLURM_ARRAY_TASK_ID is set but neither SLURM_ARRAY_TASK_COUNT nor SLURM_ARRAY_TASK_MAX is; pass --shards N".into()))?,
            };
            let index = id.checked_sub(min).ok_or_else(|| {
                Error::Input(format!(
                    "SLURM_ARRAY_TASK_ID={id} is below SLURM_ARRAY_TASK_MIN={min}"
                ))
            })? / step;
            return Shard::new(index, count, &format!("Slurm array task {id}"));
        }
        if let Some(index) = num("JOB_COMPLETION_INDEX")? {
            let count = shards.or(num("BATCHSIM_SHARDS")?).ok_or_else(|| {
                Error::Input(format!(
                    "JOB_COMPLETION_INDEX={index} is set but the shard count is not: pass --shards N \
                     or set BATCHSIM_SHARDS to the Job's completions"
                ))
            })?;
            return Shard::new(index, count, &format!("JOB_COMPLETION_INDEX={index}"));
        }
        match shards {
            Some(n) => Err(Error::Input(format!(
                "--shards {n} given without a shard index: pass --shard K/{n}, or run under a Slurm array or an Indexed Job"
            ))),
            None => Ok(Shard::default()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashMap;

    fn env(pairs: &[(&str, &str)]) -> impl Fn(&str) -> Option<String> {
        let m: HashMap<String, String> = pairs
            .iter()
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect();
        move |k| m.get(k).cloned()
    }

    #[test]
    fn parse_accepts_zero_based_and_rejects_garbage() {
        assert_eq!(Shard::parse("0/2").unwrap(), Shard { index: 0, count: 2 });
        assert_eq!(Shard::parse("1/2").unwrap(), Shard { index: 1, count: 2 });
        for bad in ["2/2", "3/2", "0/0", "a/b", "x", "1/", "-1/2", "1/2/3"] {
            let msg = Shard::parse(bad).unwrap_err().to_string();
            assert!(msg.contains("--shard"), "{bad}: {msg}");
        }
        assert!(Shard::parse("3/2")
            .unwrap_err()
            .to_string()
            .contains("0-based"));
    }

    #[test]
    fn round_robin_partitions_the_indices() {
        let shards: Vec<Shard> = (0..3).map(|k| Shard::new(k, 3, "t").unwrap()).collect();
        for i in 0..20 {
            assert_eq!(shards.iter().filter(|s| s.contains(i)).count(), 1);
            assert!(shards[i % 3].contains(i));
        }
    }

    #[test]
    fn slurm_variables() {
        let s = Shard::resolve(
            None,
            None,
            &env(&[
                ("SLURM_ARRAY_TASK_ID", "3"),
                ("SLURM_ARRAY_TASK_COUNT", "4"),
            ]),
        )
        .unwrap();
        assert_eq!(s, Shard { index: 3, count: 4 });
        // --array=1-4: ids 1..=4 map to shards 0..=3.
        let e = env(&[
            ("SLURM_ARRAY_TASK_ID", "1"),
            ("SLURM_ARRAY_TASK_MIN", "1"),
            ("SLURM_ARRAY_TASK_MAX", "4"),
        ]);
        assert_eq!(
            Shard::resolve(None, None, &e).unwrap(),
            Shard { index: 0, count: 4 }
        );
        // The flag wins over the environment.
        assert_eq!(
            Shard::resolve(Some("1/2"), None, &e).unwrap(),
            Shard { index: 1, count: 2 }
        );
        let e = env(&[
            ("SLURM_ARRAY_TASK_ID", "5"),
            ("SLURM_ARRAY_TASK_COUNT", "4"),
        ]);
        assert!(Shard::resolve(None, None, &e).is_err());
    }

    #[test]
    fn kubernetes_index_needs_a_count() {
        let e = env(&[("JOB_COMPLETION_INDEX", "2")]);
        assert!(Shard::resolve(None, None, &e)
            .unwrap_err()
            .to_string()
            .contains("--shards"));
        assert_eq!(
            Shard::resolve(None, Some(5), &e).unwrap(),
            Shard { index: 2, count: 5 }
        );
        let e = env(&[("JOB_COMPLETION_INDEX", "2"), ("BATCHSIM_SHARDS", "3")]);
        assert_eq!(
            Shard::resolve(None, None, &e).unwrap(),
            Shard { index: 2, count: 3 }
        );
        assert_eq!(
            Shard::resolve(None, None, &env(&[])).unwrap(),
            Shard::default()
        );
    }
}
