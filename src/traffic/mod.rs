//! Main-road traffic exactly as SUMO 1.28 runs it (docs/MODEL.md §2): IDM car
//! following (`idm`), creation and insertion (`arrivals`), the per-environment
//! lane columns (`lane`, one environment's step in `env_lane`), the leader
//! rules around the junction and the merging vehicle (`junction`) and
//! single-road replay of SUMO arrivals (`replay`), among recorded merging
//! vehicles (`ego_replay`).

pub mod arrivals;
#[cfg(target_arch = "x86_64")]
mod chunk;
pub mod ego_replay;
mod env_lane;
pub mod idm;
pub mod junction;
pub mod kernel;
pub mod kernel512;
#[cfg(test)]
mod kernel_tests;
pub mod lane;
pub mod replay;
pub mod scan;

pub use idm::IdmConsts;
pub use lane::{
    cpu_has_avx2_fma, cpu_has_avx512, simd_enabled, ExtraLeader, Isa, LaneView, Road, TrafficBlock,
};
