//! The value enums of the command line (`--approach`, `train --backend`,
//! `bench env --schedule`) and their library types.

use batchsim::sac::Backend;
use batchsim::Approach;
use clap::ValueEnum;

/// `--approach`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ApproachArg {
    /// Co-optimisation: the policy sets engine and motor-generator power.
    CoOpt,
    /// Sequential approach I: the policy sets the power demand.
    SeqPower,
    /// Sequential approach II: the policy sets the acceleration demand.
    SeqAccel,
}

impl From<ApproachArg> for Approach {
    fn from(a: ApproachArg) -> Self {
        match a {
            ApproachArg::CoOpt => Approach::CoOpt,
            ApproachArg::SeqPower => Approach::SeqPower,
            ApproachArg::SeqAccel => Approach::SeqAccel,
        }
    }
}

/// `train --backend`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum BackendArg {
    /// The fused kernels (fast).
    Fused,
    /// candle-nn autograd (the readable reference).
    Candle,
}

impl From<BackendArg> for Backend {
    fn from(b: BackendArg) -> Self {
        match b {
            BackendArg::Fused => Backend::Fused,
            BackendArg::Candle => Backend::Candle,
        }
    }
}

/// `bench env --schedule`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Schedule {
    Auto,
    Lockstep,
    Blocks,
}
