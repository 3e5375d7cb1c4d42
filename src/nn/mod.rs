//! The transformer encoder, on candle, that the analysis core (`syntax`'s
//! `--tagger bert:DIR`) and the language models (`lm`) share:
//!
//! - [`bert`]: a BERT token classifier (Hugging Face names and layout) and
//!   the POS backend built on it;
//! - [`attention`]: BERT self-attention for inference, fused on CPU;
//! - [`ops`]: fused LayerNorm with its backward pass, inference GELU, the CPU storage
//!   helpers that corplex's custom candle ops use;
//! - [`weights`]: safetensors files loaded as f32 tensors;
//! - [`cerr`]: a candle error as corplex's.
//!
//! It imports nothing of corplex's but [`crate::error`].

pub mod attention;
pub mod bert;
pub mod ops;
pub mod weights;

/// A candle error as corplex's (exit status 1: a model failure, not bad input).
pub fn cerr(e: candle_core::Error) -> crate::error::Error {
    crate::error::Error::Other(format!("model: {e}"))
}
