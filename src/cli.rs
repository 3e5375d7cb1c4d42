//! Every subcommand and flag, in one place.

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand};

use crate::analyze::output;
use crate::analyze::{analyze_spec, CorpusResult, Settings};
use crate::corpus::{CorpusSpec, Format, Per, ReadOptions, Role, StepsText};
use crate::error::Result;
use crate::metrics::entropy::{Base, Norm};
use crate::metrics::Groups;
use crate::syntax::tree::TreeStyle;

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
        action: crate::syntax::commands::SyntaxCmd,
    },
    /// Regenerate the complexity tables, plots and profiles of the registered corpora.
    Report(crate::report::ReportArgs),
    /// Put a new dataset beside the reference corpora (bootstrap intervals, depth test, vocabulary overlap).
    Compare(crate::report::compare::CompareArgs),
    /// Benchmark `analyze` against a peer (textstat or spaCy) timed in the same run.
    Bench(crate::bench::BenchArgs),
    /// Train (or fine-tune) a GPT-2 planner on command-steps data.
    Train(crate::lm::commands::TrainArgs),
    /// Plan steps for a command with a trained GPT-2 planner.
    Plan(crate::lm::commands::PlanArgs),
    /// Build a COST command-steps dataset for a domain with an LLM (objects, commands, steps).
    Generate {
        /// Which stage.
        #[command(subcommand)]
        action: crate::generate::GenerateCmd,
    },
    /// The symbolic tabletop world: generate a dataset with plans proven by execution.
    World {
        /// What to do.
        #[command(subcommand)]
        action: crate::world::WorldCmd,
    },
    /// Score plans (from a model or a JSONL file) against a COST dataset: success, executability, format, grounding.
    Evaluate(crate::world::evaluate::EvaluateArgs),
    /// Serve a planner over an OpenAI-compatible HTTP API (/v1/completions, /v1/chat/completions, /health).
    Serve(crate::serve::ServeArgs),
    /// Load-test a running `serve`: requests/s and p50/p90/p99 latency from concurrent keep-alive clients.
    ServeBench(crate::serve::ServeBenchArgs),
}

/// `corplex syllables ...`
#[derive(Debug, Subcommand)]
pub enum SyllablesCmd {
    /// Derive `models/cmudict_syllables.tsv` from `cmudict.dict`.
    Build {
        /// The CMU dictionary (`cmudict.dict`).
        #[arg(long)]
        cmudict: PathBuf,
        /// Where to write the table.
        #[arg(long, default_value = "models/cmudict_syllables.tsv")]
        out: PathBuf,
    },
}

/// Reader options shared by commands that read corpora.
#[derive(Debug, Clone, Args)]
pub struct ReadArgs {
    /// Format of every file, instead of detection by extension.
    #[arg(long, value_name = "F")]
    pub format: Option<String>,
    /// LIMA turns to read.
    #[arg(long, value_enum, default_value_t = Role::All)]
    pub role: Role,
    /// COST steps: `plain` strips `Step N.` and `(ACTION: … | TARGET: …)`.
    #[arg(long, value_enum, default_value_t = StepsText::Plain)]
    pub steps_text: StepsText,
    /// Skip malformed records (reported with their location) instead of stopping.
    #[arg(long)]
    pub skip_bad: bool,
    /// Longest line or record accepted, in bytes.
    #[arg(long, default_value_t = 16 << 20, value_name = "N")]
    pub max_record_bytes: usize,
    /// TFRecord (RLDS) episodes: one item per `episode` or per `step`.
    #[arg(long, value_enum, default_value_t = Per::Episode)]
    pub per: Per,
}

impl ReadArgs {
    /// The reader options these flags give.
    pub fn options(&self) -> Result<ReadOptions> {
        Ok(ReadOptions {
            format: self
                .format
                .as_deref()
                .map(str::parse::<Format>)
                .transpose()?,
            role: self.role,
            steps_text: self.steps_text,
            skip_bad: self.skip_bad,
            max_record_bytes: self.max_record_bytes,
            per: self.per,
        })
    }
}

/// `corplex analyze`
#[derive(Debug, Args)]
pub struct AnalyzeArgs {
    /// Corpora: `[NAME=]PATH[,PATH...][#FIELD]`.
    #[arg(required = true, value_name = "SPEC")]
    pub specs: Vec<String>,
    /// Write metrics.csv, metrics.json and metrics.md into this folder.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Metric groups: readability, types, lengths, syntax, entropy (comma list; default all).
    #[arg(long, default_value = "all", value_name = "LIST")]
    pub metrics: String,
    /// Tree style for depth: `spacy` (function heads, comparable with published tables) or `ud`.
    #[arg(long, value_enum, default_value_t = TreeStyle::Spacy)]
    pub tree_style: TreeStyle,
    /// Entropy log base.
    #[arg(long, value_enum, default_value_t = Base::Two)]
    pub entropy_base: Base,
    /// Entropy normalization: by the family's tokens or by all tokens.
    #[arg(long, value_enum, default_value_t = Norm::Family)]
    pub entropy_norm: Norm,
    /// Print the JSON to stdout instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Worker threads (default: all cores).
    #[arg(long, value_name = "N")]
    pub threads: Option<usize>,
    /// POS tagger: `perceptron` (built in) or `bert:DIR` (a local Hugging
    /// Face BERT token-classification folder with PTB tag labels).
    #[arg(long, default_value = "perceptron", value_name = "T")]
    pub tagger: String,
    /// No progress bar.
    #[arg(long, short)]
    pub quiet: bool,
    /// Reader options.
    #[command(flatten)]
    pub read: ReadArgs,
}

/// Size the global thread pool (once per process).
pub fn set_threads(n: Option<usize>) {
    if let Some(n) = n {
        let _ = rayon::ThreadPoolBuilder::new()
            .num_threads(n.max(1))
            .build_global();
    }
}

/// Run `analyze` and return the per-corpus results.
pub fn analyze(args: &AnalyzeArgs) -> Result<Vec<CorpusResult>> {
    let groups: Groups = args.metrics.parse()?;
    let settings = Settings {
        groups,
        tree_style: args.tree_style,
        entropy_base: args.entropy_base,
        entropy_norm: args.entropy_norm,
        vocabulary: false,
        pipeline: args.tagger.parse()?,
    };
    let opts = args.read.options()?;
    let specs: Vec<CorpusSpec> = args
        .specs
        .iter()
        .map(|s| s.parse())
        .collect::<Result<_>>()?;
    specs
        .iter()
        .map(|s| analyze_spec(s, &opts, &settings, args.quiet))
        .collect()
}

/// Run a parsed command line.
pub fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Analyze(args) => {
            set_threads(args.threads);
            let results = analyze(&args)?;
            if let Some(dir) = &args.out {
                output::write_all(dir, &results)?;
            }
            if args.json {
                print!("{}", output::json(&results));
            } else {
                println!("{}", output::table(&results));
            }
            Ok(())
        }
        Command::Syllables {
            action: SyllablesCmd::Build { cmudict, out },
        } => {
            let table = crate::text::syllables::build_table(&cmudict)?;
            let n = table.lines().filter(|l| !l.starts_with('#')).count();
            crate::io::write_atomic(&out, table.as_bytes())?;
            eprintln!("corplex: wrote {n} headwords to {}", out.display());
            Ok(())
        }
        Command::Bench(args) => crate::bench::run(&args),
        Command::Report(args) => crate::report::run(&args),
        Command::Compare(args) => crate::report::compare::run(&args),
        Command::Syntax { action } => crate::syntax::commands::run(&action),
        Command::Train(args) => crate::lm::commands::run_train(&args),
        Command::Plan(args) => crate::lm::commands::run_plan(&args),
        Command::Generate { action } => crate::generate::run(&action),
        Command::World { action } => crate::world::run(&action),
        Command::Evaluate(args) => crate::world::evaluate::run(&args),
        Command::Serve(args) => crate::serve::run(&args),
        Command::ServeBench(args) => crate::serve::run_bench(&args),
    }
}
