//! The command-line side of `corplex serve` and `corplex serve-bench`:
//! their arguments, and [`run`] / [`run_bench`].

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use clap::Args;
use serde_json::json;

use crate::cost::prompt_text;
use crate::error::{Error, Result};
use crate::lm::Generator;
use crate::serve::{load, resolve_url, ServeConfig, Server};

/// `corplex serve`
#[derive(Debug, Args)]
pub struct ServeArgs {
    /// The trained planner's folder.
    #[arg(
        long,
        value_name = "DIR",
        required_unless_present = "oracle",
        conflicts_with = "oracle"
    )]
    pub model: Option<PathBuf>,
    /// Serve the world's reference planner instead of a model (wiring and load tests).
    #[arg(long)]
    pub oracle: bool,
    /// Address to listen on (loopback unless --allow-remote).
    #[arg(long, default_value = "127.0.0.1:8080")]
    pub addr: String,
    /// Allow a non-loopback address.
    #[arg(long)]
    pub allow_remote: bool,
    /// Most completion requests handled at once (read, queued or
    /// generating; more get 503).
    #[arg(long, visible_alias = "max-connections", default_value_t = 64)]
    pub max_requests: usize,
    /// Most prompts per generator call.
    #[arg(long, default_value_t = 16)]
    pub max_batch: usize,
    /// How long to wait for more requests to fill a batch, in ms.
    #[arg(long, default_value_t = 2)]
    pub batch_wait_ms: u64,
    /// Requests queued before new ones get 503.
    #[arg(long, default_value_t = 256)]
    pub max_queue: usize,
    /// Largest request body in bytes (larger: 413).
    #[arg(long, default_value_t = 65536)]
    pub max_body_bytes: usize,
    /// Largest max_tokens a request may ask for (larger: 400).
    #[arg(long, default_value_t = 1024)]
    pub max_tokens: usize,
    /// max_tokens when a request gives none.
    #[arg(long, default_value_t = 256)]
    pub default_max_tokens: usize,
    /// Grounded decoding by default: plans name only objects of the prompt's
    /// `Objects=` list (a request's `"grounded": false` turns it off).
    #[arg(long)]
    pub grounded: bool,
}

/// Run `corplex serve` until SIGINT/SIGTERM.
pub fn run(a: &ServeArgs) -> Result<()> {
    let addr = resolve_url(&a.addr)?;
    if !addr.ip().is_loopback() && !a.allow_remote {
        return Err(Error::Usage(format!(
            "{} is not a loopback address; pass --allow-remote to listen on it",
            a.addr
        )));
    }
    let (gen, name): (Arc<dyn Generator>, String) = match &a.model {
        Some(dir) => (
            Arc::from(crate::world::load_planner(dir)?),
            dir.file_name().map_or("corplex-planner".into(), |n| {
                n.to_string_lossy().into_owned()
            }),
        ),
        None => (
            Arc::new(crate::world::OracleGenerator),
            "world-oracle".into(),
        ),
    };
    let cfg = ServeConfig {
        addr: addr.to_string(),
        model_name: name.clone(),
        max_requests: a.max_requests,
        max_batch: a.max_batch,
        batch_wait: Duration::from_millis(a.batch_wait_ms),
        max_queue: a.max_queue,
        max_body_bytes: a.max_body_bytes,
        max_tokens_limit: a.max_tokens,
        default_max_tokens: a.default_max_tokens,
        grounded: a.grounded,
    };
    let server = Server::start(gen, cfg)?;
    eprintln!("corplex: serving {name} on http://{}", server.addr());
    server.run_until_signal()
}

/// `corplex serve-bench`
#[derive(Debug, Args)]
pub struct ServeBenchArgs {
    /// The server.
    #[arg(long, default_value = "http://127.0.0.1:8080")]
    pub url: String,
    /// Concurrent clients (one keep-alive connection each).
    #[arg(long, default_value_t = 8)]
    pub concurrency: usize,
    /// Requests in all.
    #[arg(long, default_value_t = 1000)]
    pub requests: usize,
    /// Take the prompts from this COST dataset (cycled); default: one tabletop prompt.
    #[arg(long, value_name = "FILE")]
    pub dataset: Option<PathBuf>,
    /// max_tokens of every request.
    #[arg(long, default_value_t = 256)]
    pub max_tokens: usize,
    /// Use /v1/chat/completions instead of /v1/completions.
    #[arg(long)]
    pub chat: bool,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
}

/// Run `corplex serve-bench`.
pub fn run_bench(a: &ServeBenchArgs) -> Result<()> {
    let addr = resolve_url(&a.url)?;
    let pairs: Vec<(Vec<String>, String)> = match &a.dataset {
        Some(p) => crate::cost::Dataset::read(p)?
            .records
            .into_iter()
            .map(|r| (r.objects_on_table, r.command))
            .collect(),
        None => vec![(
            vec![
                "Yellow square block".into(),
                "Red square block".into(),
                "Yellow bowl".into(),
                "Green square block".into(),
            ],
            "Arrange the square blocks in different corners.".into(),
        )],
    };
    if pairs.is_empty() {
        return Err(Error::Usage("the dataset has no records".into()));
    }
    let bodies: Vec<Vec<u8>> = pairs
        .iter()
        .map(|(o, c)| {
            let v = if a.chat {
                json!({"messages": [{"role": "user", "content": c}], "objects": o, "max_tokens": a.max_tokens})
            } else {
                json!({"prompt": prompt_text(o, c), "max_tokens": a.max_tokens})
            };
            v.to_string().into_bytes()
        })
        .collect();
    let path = if a.chat {
        "/v1/chat/completions"
    } else {
        "/v1/completions"
    };
    let r = load(addr, path, &bodies, a.concurrency, a.requests);
    if a.json {
        println!("{}", serde_json::to_string_pretty(&r).expect("json"));
    } else {
        println!(
            "{} requests, {} concurrent, {} errors in {:.2}s: {:.1} req/s, p50 {:.2} ms, p90 {:.2} ms, p99 {:.2} ms, max {:.2} ms",
            r.requests,
            r.concurrency,
            r.errors,
            r.seconds,
            r.requests_per_second,
            r.p50_ms,
            r.p90_ms,
            r.p99_ms,
            r.max_ms
        );
    }
    if r.errors > 0 {
        return Err(Error::Other(format!(
            "{} of {} requests failed",
            r.errors, r.requests
        )));
    }
    Ok(())
}
