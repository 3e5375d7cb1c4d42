//! Language models on candle: GPT-2 planning (on the shared pieces in
//! [`crate::nn`]: LayerNorm, weight loading, candle errors).
//!
//! The stages, in order: [`tokenizer`] (byte-level BPE with the study's
//! special tokens) → [`data`] (COST records → training text → ids, split,
//! batches) → [`gpt2`] (the model, one file) → [`train`] (the loop, one
//! file, its gradients from [`parallel`] shards, weight gradients written
//! through the [`ops::grad_sink`]) → [`model_dir`] (Hugging Face folder layout) → [`sample`] (KV-cache
//! sampling, the [`sample::Planner`], with optional [`grounding`]) → [`commands`] (`train`, `plan`).
//!
//! [`Generator`] is the seam that `plan`, `evaluate --model` and `serve`
//! share: anything that turns prompts into completions.

pub mod api;
pub mod bench;
pub mod commands;
pub mod data;
pub mod gpt2;
pub mod grounding;
pub mod model_dir;
pub mod ops;
pub mod parallel;
pub mod sample;
pub mod tokenizer;
pub mod train;

use std::path::Path;

pub use api::{FinishReason, Generation, Generator, Sampling};

use crate::error::Result;

/// Flush denormal floats to zero on this thread (x86-64: the FTZ and DAZ
/// bits of MXCSR; elsewhere nothing). As a model trains its softmax
/// probabilities and their gradients underflow into denormals, which x86
/// cores compute on through slow microcode assists: a planner's training
/// step slowed from 86 to 110 ms over a run with them. Threads inherit the
/// setting from the thread that starts them, so the binary calls this
/// first thing in `main`, before any pool exists. Results stay
/// deterministic; values below 1.2e-38 become 0.
pub fn flush_denormals() {
    #[cfg(target_arch = "x86_64")]
    // SAFETY: reads and writes this thread's MXCSR only, setting bit 15
    // (flush to zero) and bit 6 (denormals are zero).
    unsafe {
        let mut csr: u32 = 0;
        std::arch::asm!("stmxcsr [{}]", in(reg) &mut csr, options(nostack));
        csr |= 0x8040;
        std::arch::asm!("ldmxcsr [{}]", in(reg) &csr, options(nostack, readonly));
    }
}

/// Load a trained planner folder as a [`Generator`].
pub fn load_generator(dir: &Path) -> Result<Box<dyn Generator>> {
    Ok(Box::new(sample::Planner::load(dir)?))
}

/// A progress bar on a terminal, hidden otherwise (or when `quiet`).
pub fn progress(len: u64, quiet: bool) -> indicatif::ProgressBar {
    use std::io::IsTerminal;
    if quiet || !std::io::stderr().is_terminal() {
        return indicatif::ProgressBar::hidden();
    }
    let bar = indicatif::ProgressBar::new(len);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{spinner} [{elapsed_precise}] {bar:30} {pos}/{len} steps · {msg} · ETA {eta}",
        )
        .expect("template"),
    );
    bar
}
