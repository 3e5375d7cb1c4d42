//! corplex: how linguistically complex is a text corpus?
//!
//! The analysis path, stage by stage:
//! [`corpus`] (readers: spec → items) → [`text`] (tokens, sentences,
//! syllables) → [`doc::Doc`] → [`metrics`] (mergeable accumulators) →
//! [`analyze::output`] (table, CSV, JSON, Markdown). [`analyze`] composes them;
//! [`report`] regenerates the study's tables and plots and compares corpora;
//! [`cli`] holds every command-line flag and the binary is a thin wrapper.

#![warn(missing_docs)]

pub mod analyze;
pub mod bench;
pub mod cli;
pub mod corpus;
pub mod cost;
pub mod doc;
pub mod error;
#[cfg(feature = "planning")]
pub mod generate;
pub mod io;
#[cfg(feature = "planning")]
pub mod lm;
pub mod metrics;
mod named;
#[cfg(feature = "transformer")]
pub mod nn;
pub mod report;
#[cfg(feature = "planning")]
pub mod serve;
pub mod syntax;
pub mod text;
#[cfg(feature = "planning")]
pub mod world;

pub use doc::Doc;
pub use error::{Error, Result};
