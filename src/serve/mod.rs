//! `corplex serve`: an OpenAI-compatible endpoint over a planner, and
//! `corplex serve-bench`, a load generator for it.
//!
//! `POST /v1/completions` and `POST /v1/chat/completions` answer in the
//! OpenAI schema; `GET /health` reports the queue; `GET /v1/models` lists the
//! model. The parts, in the order a request meets them:
//!
//! - `http`: the server, on `tiny_http` (keep-alive; each request answered
//!   on a thread of its own, at most `max_requests` completion requests at
//!   once, more get 503; body size → 413), routing, graceful shutdown
//!   ([`Server::shutdown`], SIGINT/SIGTERM in [`Server::run_until_signal`]).
//! - `openai`: request bodies checked (`max_tokens` and context length →
//!   400), the planner prompt, the JSON of answers and errors.
//! - `batcher`: the queue (full → 503) and the thread that gathers queued
//!   requests for up to `batch_wait` or `max_batch` prompts and calls
//!   [`Generator::generate`](crate::lm::Generator::generate) once per batch
//!   (per distinct sampling setting).
//! - `bench`: the load generator ([`load`], [`LoadReport`]) and its
//!   [`Client`] (a `ureq` agent).
//!
//! The command lines (`ServeArgs`, `ServeBenchArgs`) are in `crate::cli`.

mod batcher;
mod bench;
mod http;
mod openai;

pub use batcher::Stats;
pub use bench::{load, resolve_url, Client, LoadReport};
pub use http::{kick, set_nodelay, ServeConfig, Server};
pub use openai::planner_prompt;
