//! Policies that act on observation columns: rule-based baselines and (with
//! the learner) the trained actor.

pub mod baselines;

pub use baselines::{Baseline, POLICY_NAMES};
