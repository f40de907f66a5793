//! Soft Actor-Critic learner (SPEC §7; CleanRL `sac_continuous_action.py`):
//! replay buffer, network layout, a candle-autograd reference update, the
//! fused fast path, the learner interface, checkpoints, a toy environment
//! and the trainer.

pub mod checkpoint;
pub mod fused;
pub mod learner;
pub mod nets;
pub mod reference;
pub mod replay;

pub use learner::{Backend, Learner, UpdateStats};
pub use replay::{Replay, Sample};

#[cfg(test)]
mod tests;
