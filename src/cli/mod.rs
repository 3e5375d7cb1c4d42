//! Every subcommand and flag, in one place: the clap parsers live only in
//! this folder and turn into the plain configuration structs and enums the
//! library takes.
//!
//! - `mod.rs`: [`Cli`], [`Command`], the dispatch [`run`], [`set_threads`]
//!   and [`choice`] (a library enum's names as possible values);
//! - [`accurate`] for `--syntax` and `syntax train accurate`'s flags;
//! - [`analyze`] for `analyze`, the reader flags and `syllables`;
//! - [`merge`] for `merge` (shard profiles into `analyze`'s output);
//! - [`syntax`] for `syntax train|eval|parse|clusters`;
//! - [`report`] for `report` (and `compare`);
//! - [`mod@bench`] for `bench`;
//! - `lm` for `train` and `plan` (feature `planning`);
//! - `generate` for `generate objects|commands|steps|all|bench` (`planning`);
//! - `world` for `world generate` and `evaluate` (`planning`);
//! - `serve` for `serve` and `serve-bench` (`planning`).

pub mod accurate;
pub mod analyze;
pub mod bench;
#[cfg(feature = "planning")]
pub mod generate;
#[cfg(feature = "planning")]
pub mod lm;
pub mod merge;
pub mod report;
#[cfg(feature = "planning")]
pub mod serve;
pub mod syntax;
#[cfg(feature = "planning")]
pub mod world;

use std::fmt::Display;
use std::str::FromStr;

use clap::builder::{PossibleValue, PossibleValuesParser, TypedValueParser};
use clap::{Parser, Subcommand};

use crate::error::Result;

pub use analyze::{AnalyzeArgs, ReadArgs, SyllablesCmd};

/// corplex: linguistic complexity of text corpora.
#[derive(Debug, Parser)]
#[command(name = "corplex", version, about, propagate_version = true)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Measure corpora: Flesch–Kincaid grade, word types, sentence lengths, tree depth, POS-family entropy.
    Analyze(AnalyzeArgs),
    /// Merge shard profiles (`analyze --shard I/N --profile-out`) into the whole corpus's metrics.
    Merge(merge::MergeArgs),
    /// Build the syllable table from the CMU Pronouncing Dictionary.
    Syllables {
        /// What to do with the table.
        #[command(subcommand)]
        action: SyllablesCmd,
    },
    /// Train, evaluate and run the POS tagger and dependency parser.
    Syntax {
        /// What to do.
        #[command(subcommand)]
        action: syntax::SyntaxCmd,
    },
    /// Regenerate the complexity tables, plots and profiles of the registered corpora.
    Report(report::ReportArgs),
    /// Put a new dataset beside the reference corpora (bootstrap intervals, depth test, vocabulary overlap).
    Compare(report::CompareArgs),
    /// Benchmark `analyze` against a peer (textstat or spaCy) timed in the same run.
    Bench(bench::BenchArgs),
    /// Train (or fine-tune) a GPT-2 planner on command-steps data.
    #[cfg(feature = "planning")]
    Train(lm::TrainArgs),
    /// Plan steps for a command with a trained GPT-2 planner.
    #[cfg(feature = "planning")]
    Plan(lm::PlanArgs),
    /// Build a COST command-steps dataset for a domain with an LLM (objects, commands, steps).
    #[cfg(feature = "planning")]
    Generate {
        /// Which stage.
        #[command(subcommand)]
        action: generate::GenerateCmd,
    },
    /// The symbolic tabletop world: generate a dataset with plans proven by execution.
    #[cfg(feature = "planning")]
    World {
        /// What to do.
        #[command(subcommand)]
        action: world::WorldCmd,
    },
    /// Score plans (from a model or a JSONL file) against a COST dataset: success, executability, format, grounding.
    #[cfg(feature = "planning")]
    Evaluate(world::EvaluateArgs),
    /// Serve a planner over an OpenAI-compatible HTTP API (/v1/completions, /v1/chat/completions, /health).
    #[cfg(feature = "planning")]
    Serve(serve::ServeArgs),
    /// Load-test a running `serve`: requests/s and p50/p90/p99 latency from concurrent keep-alive clients.
    #[cfg(feature = "planning")]
    ServeBench(serve::ServeBenchArgs),
}

impl Command {
    /// Whether the command talks over the network (`serve`, `serve-bench`,
    /// `generate`) or to child processes (`bench`): those keep Rust's
    /// default of an ignored SIGPIPE, so a closed socket or pipe is an
    /// error they handle.
    pub fn uses_network(&self) -> bool {
        match self {
            Command::Bench(_) => true,
            #[cfg(feature = "planning")]
            Command::Serve(_) | Command::ServeBench(_) | Command::Generate { .. } => true,
            _ => false,
        }
    }

    /// Whether the command runs the accurate syntax pipeline's inference
    /// (`--syntax accurate` on `analyze`, `report`, `compare`, `bench`,
    /// `syntax eval`, `syntax parse`). Training is not included.
    pub fn runs_accurate(&self) -> bool {
        use crate::syntax::accurate::SyntaxMode;
        let mode = match self {
            Command::Analyze(a) => a.syntax.syntax,
            Command::Report(a) => a.syntax.syntax,
            Command::Compare(a) => a.syntax.syntax,
            Command::Bench(a) => a.syntax.syntax,
            Command::Syntax { action } => match action {
                syntax::SyntaxCmd::Eval(a) => a.syntax.syntax,
                syntax::SyntaxCmd::Parse(a) => a.syntax.syntax,
                _ => SyntaxMode::Fast,
            },
            _ => SyntaxMode::Fast,
        };
        mode == SyntaxMode::Accurate
    }
}

/// Size the global thread pool (once per process).
pub fn set_threads(n: Option<usize>) {
    if let Some(n) = n {
        let _ = rayon::ThreadPoolBuilder::new()
            .num_threads(n.max(1))
            .build_global();
    }
}

/// A value parser for a library enum: `values` (name, description) are
/// the possible values `--help` lists, and the chosen name is parsed with
/// the enum's [`FromStr`].
pub fn choice<T>(
    values: &'static [(&'static str, &'static str)],
) -> impl TypedValueParser<Value = T>
where
    T: FromStr + Clone + Send + Sync + 'static,
    T::Err: Display,
{
    PossibleValuesParser::new(
        values
            .iter()
            .map(|&(name, help)| PossibleValue::new(name).help(help)),
    )
    .try_map(|s| s.parse::<T>().map_err(|e| e.to_string()))
}

/// Run a parsed command line.
pub fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Analyze(args) => analyze::run(&args),
        Command::Merge(args) => merge::run(&args),
        Command::Syllables { action } => analyze::run_syllables(&action),
        Command::Syntax { action } => syntax::run(&action),
        Command::Report(args) => report::run(args),
        Command::Compare(args) => report::run_compare(&args),
        Command::Bench(args) => bench::run(args),
        #[cfg(feature = "planning")]
        Command::Train(args) => lm::run_train(&args),
        #[cfg(feature = "planning")]
        Command::Plan(args) => lm::run_plan(&args),
        #[cfg(feature = "planning")]
        Command::Generate { action } => generate::run(&action),
        #[cfg(feature = "planning")]
        Command::World { action } => world::run(&action),
        #[cfg(feature = "planning")]
        Command::Evaluate(args) => world::run_evaluate(args),
        #[cfg(feature = "planning")]
        Command::Serve(args) => serve::run(&args),
        #[cfg(feature = "planning")]
        Command::ServeBench(args) => serve::run_bench(&args),
    }
}
