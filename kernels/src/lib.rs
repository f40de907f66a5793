//! Fused numeric kernels for the SAC learner of batchsim (SPEC.md §7).
//!
//! Hand-written forward/backward passes for small dense networks, Adam and
//! Polyak averaging, operating on preallocated `f32` slices.
