//! Main-road traffic exactly as SUMO 1.28 runs it (docs/MODEL.md §2): IDM car
//! following (`idm`), creation and insertion (`arrivals`), the per-environment
//! lane columns (`lane`, one environment's step in `env_lane`) and
//! single-road replay of SUMO arrivals (`replay`).

pub mod arrivals;
mod env_lane;
pub mod idm;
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
