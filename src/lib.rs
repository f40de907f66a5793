//! batchsim: a batched on-ramp merging simulator for a 2015 Toyota Prius
//! Plug-In, with SUMO-exact IDM traffic and a fast Soft Actor-Critic learner.
//!
//! Data flow (docs/DESIGN.md): `Config` → `env::BatchEnv` (traffic rings +
//! merging vehicles in structure-of-arrays form) → policy / `sac` learner →
//! evaluation and reports. [`pipeline`] holds what the command line, sweeps
//! and the Python package do with it; the command line itself is the
//! `batchsim` binary (`src/bin/batchsim/`), which this library never sees.

// The API docs are read with their private items (`cargo doc
// --document-private-items`, as CI builds them): module headers link the
// internals they describe.
#![allow(rustdoc::private_intra_doc_links)]

pub mod checksum;
pub mod config;
pub mod env;
pub mod error;
pub mod eval;
pub mod fsio;
pub mod lock;
pub mod mem;
pub mod pipeline;
pub mod policy;
pub mod report;
pub mod rng;
pub mod sac;
pub mod snapshot;
pub mod stop;
pub mod sweep;
pub mod traffic;
pub mod vecenv;
pub mod vehicle;

pub use config::{Approach, Config};
pub use error::{Error, Result};
