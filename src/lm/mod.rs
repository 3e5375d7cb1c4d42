//! Language models: GPT-2 planning (training, sampling, plan parsing) and a
//! transformer POS backend, on candle.
//!
//! [`Generator`] is the seam that `plan`, `evaluate --model` and `serve`
//! share: anything that turns prompts into completions.

pub mod api;

pub use api::{FinishReason, Generation, Generator, Sampling};
