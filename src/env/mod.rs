//! The batched merge environment (docs/MODEL.md §1, §4–§6): geometry, observation,
//! reward, episode statistics, and `BatchEnv`, which steps N environments in
//! structure-of-arrays form over rayon (`batch`; one block's merge step in
//! `step`, its optional per-phase clock in `phases`; block-major rollouts
//! under row-wise policies in `rollout`), with lossless state snapshots
//! (`state`).

pub mod batch;
mod block;
pub mod geometry;
pub mod observation;
pub mod phases;
pub mod reward;
mod rollout;
pub mod state;
pub mod stats;
mod step;

pub use batch::{BatchEnv, EnvParams};
pub use reward::{Outcome, Terms};
pub use stats::{EpisodeStats, StepInfo};
