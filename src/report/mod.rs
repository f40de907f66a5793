//! Reports of evaluations and training runs (docs/MODEL.md §8–§9): the
//! paper-style episode figure ([`plots`]), the training curve ([`curve`])
//! the number formatting of every table ([`format`](mod@format)) and the date
//! and CPU a report names ([`provenance`]).

pub mod bands;
pub mod curve;
pub mod format;
pub mod plots;
pub mod provenance;
