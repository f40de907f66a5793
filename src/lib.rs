//! batchsim: a batched on-ramp merging simulator for a 2015 Toyota Prius
//! Plug-In, with SUMO-exact IDM traffic and a fast Soft Actor-Critic learner.
//!
//! Data flow (see DESIGN.md): `Config` → `env::BatchEnv` (traffic rings +
//! merging vehicles in structure-of-arrays form) → policy / `sac` learner →
//! evaluation and reports.

pub mod cli;
pub mod commands;
pub mod config;
pub mod env;
pub mod error;
pub mod eval;
pub mod mem;
pub mod policy;
pub mod report;
pub mod rng;
pub mod sac;
pub mod snapshot;
pub mod sweep;
pub mod traffic;
pub mod vecenv;
pub mod vehicle;

pub use config::{Approach, Config};
pub use error::{Error, Result};
