//! Fused numeric kernels for batchsim's Soft Actor-Critic learner (docs/MODEL.md §7):
//! dense layers with fused bias + ReLU, Adam, the tanh-squashed Gaussian
//! head (with branch-free f32 exp/ln/tanh), polyak averaging, optional
//! input batch norm and an update driver over flat `f32` slices with
//! preallocated workspaces (zero allocation per update).
//!
//! Scalar bodies are the reference; AVX2+FMA variants of the same bodies are
//! selected at run time, so the crate runs on any x86-64 (or other) CPU.

// The API docs are read with their private items (`cargo doc
// --document-private-items`, as CI builds them).
#![allow(rustdoc::private_intra_doc_links)]

pub mod adam;
#[cfg(target_arch = "x86_64")]
pub mod adam512;
pub mod batch_norm;
pub mod dense;
#[cfg(target_arch = "x86_64")]
pub mod dense256;
#[cfg(target_arch = "x86_64")]
pub mod dense512;
pub mod elementwise;
pub mod fastmath;
pub mod mlp;
#[cfg(target_arch = "x86_64")]
pub mod narrow256;
#[cfg(target_arch = "x86_64")]
pub mod narrow512;
pub mod polyak;
pub mod sac;
pub mod squashed_gaussian;
pub mod team;
#[cfg(all(test, target_arch = "x86_64"))]
mod tile_tests;
#[cfg(target_arch = "x86_64")]
pub mod vec256;
