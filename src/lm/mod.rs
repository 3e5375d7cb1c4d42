//! Language models: GPT-2 planning (training, sampling, plan parsing) and a
//! transformer POS backend, on candle.
//!
//! [`Generator`] is the seam that `plan`, `evaluate --model` and `serve`
//! share: anything that turns prompts into completions.

pub mod api;

pub use api::{FinishReason, Generation, Generator, Sampling};

/// Load the trained planner in a model folder (written by `corplex train`)
/// as a [`Generator`]; `evaluate --model`, `serve --model` and `plan` call it.
pub fn load_generator(dir: &std::path::Path) -> crate::error::Result<Box<dyn Generator>> {
    Err(crate::error::Error::Usage(format!(
        "{}: loading a trained planner is not built yet",
        dir.display()
    )))
}
