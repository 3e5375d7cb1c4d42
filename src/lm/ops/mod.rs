//! Fused CPU kernels with a backward pass, for training and decoding
//! speed, one file per concern (all items re-exported here):
//!
//! - `softmax.rs`: [`softmax_last_dim`], [`causal_softmax`] and its
//!   [`causal_mask`];
//! - `activation.rs`: [`gelu_tanh`], and the branch-free [`fast_tanh`] and
//!   [`fast_exp_neg`];
//! - `cross_entropy.rs`: [`cross_entropy_rows`] and the tied head's
//!   [`head_cross_entropy`];
//! - `linear.rs`: [`linear`](fn@linear) (gemm onto the bias, its backward
//!   into the [`grad_sink`]), [`embedding`], [`matmul_nt`], [`linear_small`];
//! - `decode.rs`: the few-row kernels ([`SMALL_ROWS`], [`matmul_nt_small`]);
//! - `adamw.rs`: [`adamw_update`] ([`AdamHyper`]) and [`sum_squares`];
//! - [`grad_sink`]: where the backward passes write weight gradients.
//!
//! LayerNorm and the shared CPU storage helpers are in [`crate::nn::ops`].

mod activation;
mod adamw;
mod cross_entropy;
mod decode;
pub mod grad_sink;
mod linear;
mod softmax;

pub use activation::{fast_exp_neg, fast_tanh, gelu_tanh};
pub use adamw::{adamw_update, sum_squares, AdamHyper};
pub use cross_entropy::{cross_entropy_rows, head_cross_entropy};
pub use decode::{matmul_nt_small, SMALL_ROWS};
pub use linear::{embedding, linear, linear_small, matmul_nt};
pub use softmax::{causal_mask, causal_softmax, softmax_last_dim};
