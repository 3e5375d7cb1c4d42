//! `corplex world generate` and `corplex evaluate`.

use std::path::PathBuf;

use clap::{Args, Subcommand};

use crate::error::Result;
use crate::world::evaluate::EvaluateConfig;
use crate::world::generate::{self, parse_weight};
use crate::world::Family;

/// `corplex world ...`
#[derive(Debug, Subcommand)]
pub enum WorldCmd {
    /// Generate the tabletop COST dataset (train.json, test.json, split.json) with plans proven by execution.
    Generate(GenerateArgs),
}

/// `corplex world generate`
#[derive(Debug, Args)]
pub struct GenerateArgs {
    /// Items in all (train plus test).
    #[arg(long, default_value_t = 5000)]
    pub n: usize,
    /// Seed: the same seed gives byte-identical files.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Share of the items in the test split.
    #[arg(long, default_value_t = 0.1)]
    pub test_fraction: f64,
    /// Also write `dev.json`: this many held-out items (unseen phrasings or
    /// combinations, like the test's, but disjoint from it) for tuning.
    /// The test split does not change.
    #[arg(long, default_value_t = 0)]
    pub dev: usize,
    /// Weight a family in the training split, `FAMILY=W` (repeatable; 1 where
    /// not given): a family's training share is proportional to its weight.
    /// The test and dev splits keep the uniform mix and do not change.
    #[arg(long = "train-weight", value_name = "FAMILY=W", value_parser = parse_weight)]
    pub train_weights: Vec<(Family, f64)>,
    /// Output folder.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
}

impl From<&GenerateArgs> for generate::Options {
    fn from(a: &GenerateArgs) -> Self {
        generate::Options {
            dev: a.dev,
            train_weights: a.train_weights.iter().copied().collect(),
            ..generate::Options::new(a.n, a.seed, a.test_fraction)
        }
    }
}

/// Run `corplex world ...`.
pub fn run(cmd: &WorldCmd) -> Result<()> {
    match cmd {
        WorldCmd::Generate(a) => {
            let t = std::time::Instant::now();
            let g = generate::generate(&a.into())?;
            generate::write(&g, &a.out)?;
            eprintln!(
                "corplex: wrote {} train, {} test and {} dev items ({} families) to {} in {:.2}s",
                g.train.records.len(),
                g.test.records.len(),
                g.dev.records.len(),
                Family::ALL.len(),
                a.out.display(),
                t.elapsed().as_secs_f64()
            );
            Ok(())
        }
    }
}

/// `corplex evaluate`
#[derive(Debug, Args)]
pub struct EvaluateArgs {
    /// The COST dataset (e.g. `data/world/test.json`).
    #[arg(long, value_name = "FILE")]
    pub dataset: PathBuf,
    /// A trained planner: its outputs on every record's prompt are scored.
    #[arg(
        long,
        value_name = "DIR",
        conflicts_with = "plans",
        required_unless_present = "plans"
    )]
    pub model: Option<PathBuf>,
    /// Plans from any source: one `{"index": i, "output": "<raw plan text>"}` line per record (0-based).
    #[arg(long, value_name = "PLANS.jsonl")]
    pub plans: Option<PathBuf>,
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
    /// Write summary.json, results.jsonl, families.csv and failures.csv here.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Most new tokens per plan (`--model`).
    #[arg(long, default_value_t = 384)]
    pub max_new_tokens: usize,
    /// Prompts per generator call (`--model`).
    #[arg(long, default_value_t = 16)]
    pub batch_size: usize,
    /// Grounded decoding (`--model`): plans may name only objects on the table.
    #[arg(long)]
    pub grounded: bool,
}

impl From<EvaluateArgs> for EvaluateConfig {
    fn from(a: EvaluateArgs) -> Self {
        EvaluateConfig {
            dataset: a.dataset,
            model: a.model,
            plans: a.plans,
            json: a.json,
            out: a.out,
            max_new_tokens: a.max_new_tokens,
            batch_size: a.batch_size,
            grounded: a.grounded,
        }
    }
}

/// Run `corplex evaluate`.
pub fn run_evaluate(args: EvaluateArgs) -> Result<()> {
    crate::world::evaluate::run(&args.into())
}
