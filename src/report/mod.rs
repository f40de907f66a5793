//! Reports of evaluations and training runs (docs/MODEL.md §8–§9): the paper-style
//! episode figure ([`plots`]), the training curve ([`curve`]) and the
//! end-to-end reproduction of the study ([`reproduce`]).

pub mod curve;
pub mod plots;
pub mod reproduce;
