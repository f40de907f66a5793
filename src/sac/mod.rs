//! Soft Actor-Critic learner (docs/MODEL.md §7; CleanRL `sac_continuous_action.py`):
//! replay buffer, network layout, a candle-autograd reference update, the
//! fused fast path, the learner interface, checkpoints and resume state, the
//! actor's moving average, a toy environment and the trainer.

pub mod checkpoint;
pub mod ema;
pub mod fused;
pub mod learner;
pub mod nets;
pub mod reference;
pub mod replay;
pub mod resume;
pub mod toy_env;
pub mod train_log;
pub mod train_state;
pub mod trainer;
pub mod validation;

pub use learner::{Backend, Learner, UpdateStats};
pub use replay::{Replay, Sample};
pub use trainer::{train, train_validated, PhaseTimes, TrainOptions, TrainReport};
pub use validation::{Validation, Validator};

#[cfg(test)]
mod tests;
#[cfg(test)]
mod train_tests;
