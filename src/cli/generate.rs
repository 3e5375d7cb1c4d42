//! `corplex generate objects|commands|steps|all|bench`.

use std::path::PathBuf;

use clap::{Args, Subcommand};

use crate::error::Result;
use crate::generate::client::DEFAULT_BASE_URL;
use crate::generate::{BenchConfig, RunConfig, Stage};

/// `corplex generate …`
#[derive(Debug, Subcommand)]
pub enum GenerateCmd {
    /// Ask for the domain's objects (writes DIR/objects.json).
    Objects(RunArgs),
    /// Ask for commands over the objects (writes DIR/commands.json).
    Commands(RunArgs),
    /// Ask for the steps of every command (writes DIR/Dataset.json and DIR/dataset.jsonl).
    Steps(RunArgs),
    /// objects, commands, steps in one run.
    All(RunArgs),
    /// Throughput of the steps stage against a local instant server.
    Bench(BenchArgs),
}

/// Flags of the generating stages.
#[derive(Debug, Clone, Args)]
pub struct RunArgs {
    /// Domain file (TOML).
    #[arg(long, value_name = "FILE")]
    pub domain: PathBuf,
    /// Output folder (journal, stage files, dataset).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Chat-completions base URL (`/chat/completions` is appended).
    #[arg(long, default_value = DEFAULT_BASE_URL, value_name = "URL")]
    pub base_url: String,
    /// Model (default: the domain file's `llm.model`).
    #[arg(long, value_name = "NAME")]
    pub model: Option<String>,
    /// Environment variable holding the API key.
    #[arg(long, default_value = "OPENAI_API_KEY", value_name = "VAR")]
    pub api_key_env: String,
    /// How many: objects for `objects`, commands for `commands` and `all`.
    #[arg(long, value_name = "N")]
    pub count: Option<usize>,
    /// Seed of every random choice (object samples, distractors).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Continue a run from DIR/journal.jsonl.
    #[arg(long)]
    pub resume: bool,
    /// Print the filled prompts of the first requests; send nothing.
    #[arg(long)]
    pub dry_run: bool,
    /// Sampling temperature (default: domain file, else 0.7).
    #[arg(long)]
    pub temperature: Option<f32>,
    /// Most completion tokens (default: domain file, else 1500).
    #[arg(long, value_name = "N")]
    pub max_tokens: Option<u32>,
    /// Requests in flight at once.
    #[arg(long, default_value_t = 8, value_name = "N")]
    pub concurrency: usize,
    /// Requests per minute (default: domain file, else unlimited).
    #[arg(long, value_name = "N")]
    pub rpm: Option<u32>,
    /// Per-request timeout in seconds.
    #[arg(long, default_value_t = 120.0, value_name = "S")]
    pub timeout: f64,
    /// Retries after the first attempt (429, 5xx, timeouts, broken bodies).
    #[arg(long, default_value_t = 6, value_name = "N")]
    pub retries: u32,
    /// First backoff delay, in milliseconds (doubles per retry, with jitter).
    #[arg(long, default_value_t = 1000, value_name = "MS")]
    pub retry_base_ms: u64,
    /// Longest backoff or honoured Retry-After, in milliseconds.
    #[arg(long, default_value_t = 60_000, value_name = "MS")]
    pub retry_max_ms: u64,
    /// Price per 1M prompt tokens, in dollars (default: by model name).
    #[arg(long, value_name = "USD")]
    pub price_in: Option<f64>,
    /// Price per 1M completion tokens, in dollars (default: by model name).
    #[arg(long, value_name = "USD")]
    pub price_out: Option<f64>,
    /// Folder with objects.j2, commands.j2, steps_fixed.j2, steps_flexible.j2.
    #[arg(long, value_name = "DIR")]
    pub templates: Option<PathBuf>,
    /// Drop requests that fail after their retries instead of stopping.
    #[arg(long)]
    pub skip_failed: bool,
    /// No progress bar.
    #[arg(long, short)]
    pub quiet: bool,
}

/// `corplex generate bench`
#[derive(Debug, Clone, Args)]
pub struct BenchArgs {
    /// Concurrency levels.
    #[arg(long, default_value = "1,8,32", value_delimiter = ',')]
    pub concurrency: Vec<usize>,
    /// Requests (commands) per level.
    #[arg(long, default_value_t = 2000)]
    pub requests: usize,
    /// Domain file (default: the embedded tabletop domain).
    #[arg(long, value_name = "FILE")]
    pub domain: Option<PathBuf>,
}

impl From<RunArgs> for RunConfig {
    fn from(a: RunArgs) -> Self {
        RunConfig {
            domain: a.domain,
            out: a.out,
            base_url: a.base_url,
            model: a.model,
            api_key_env: a.api_key_env,
            count: a.count,
            seed: a.seed,
            resume: a.resume,
            dry_run: a.dry_run,
            temperature: a.temperature,
            max_tokens: a.max_tokens,
            concurrency: a.concurrency,
            rpm: a.rpm,
            timeout: a.timeout,
            retries: a.retries,
            retry_base_ms: a.retry_base_ms,
            retry_max_ms: a.retry_max_ms,
            price_in: a.price_in,
            price_out: a.price_out,
            templates: a.templates,
            skip_failed: a.skip_failed,
            quiet: a.quiet,
        }
    }
}

impl From<BenchArgs> for BenchConfig {
    fn from(a: BenchArgs) -> Self {
        BenchConfig {
            concurrency: a.concurrency,
            requests: a.requests,
            domain: a.domain,
        }
    }
}

/// Run `corplex generate …`.
pub fn run(cmd: &GenerateCmd) -> Result<()> {
    let (args, stage) = match cmd {
        GenerateCmd::Objects(a) => (a, Stage::Objects),
        GenerateCmd::Commands(a) => (a, Stage::Commands),
        GenerateCmd::Steps(a) => (a, Stage::Steps),
        GenerateCmd::All(a) => (a, Stage::All),
        GenerateCmd::Bench(b) => return crate::generate::bench(&b.clone().into()),
    };
    crate::generate::run(&args.clone().into(), stage)
}
