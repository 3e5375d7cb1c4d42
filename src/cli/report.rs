//! `corplex report` and `corplex compare`.

use std::path::PathBuf;

use clap::Args;

use crate::cli::analyze::ReadArgs;
use crate::error::Result;
use crate::report::compare::CompareConfig;
use crate::report::ReportConfig;

/// `corplex report`
#[derive(Debug, Args)]
pub struct ReportArgs {
    /// Data root (else $CORPLEX_DATA, else corpora/data).
    #[arg(long, value_name = "DIR")]
    pub data: Option<PathBuf>,
    /// Output folder.
    #[arg(long, default_value = "reports", value_name = "DIR")]
    pub out: PathBuf,
    /// Registry file.
    #[arg(long, value_name = "FILE")]
    pub registry: Option<PathBuf>,
    /// POS tagger: `perceptron` (built in) or `bert:DIR`.
    #[arg(long, default_value = "perceptron", value_name = "T")]
    pub tagger: String,
    /// Syntax pipeline.
    #[command(flatten)]
    pub syntax: super::accurate::SyntaxArgs,
    /// No progress bar.
    #[arg(long, short)]
    pub quiet: bool,
}

impl From<ReportArgs> for ReportConfig {
    fn from(a: ReportArgs) -> Self {
        ReportConfig {
            data: a.data,
            out: a.out,
            registry: a.registry,
            tagger: a.tagger,
            syntax: a.syntax.syntax,
            syntax_model: a.syntax.syntax_model,
            quiet: a.quiet,
        }
    }
}

/// Run `corplex report`.
pub fn run(args: ReportArgs) -> Result<()> {
    crate::report::run(&args.into())
}

/// `corplex compare`
#[derive(Debug, Args)]
pub struct CompareArgs {
    /// The new corpus: `[NAME=]PATH[,PATH...][#FIELD]`.
    pub spec: String,
    /// Reference ids (comma list; default: every registered corpus).
    #[arg(long, value_delimiter = ',')]
    pub against: Vec<String>,
    /// Data root of the references (else $CORPLEX_DATA, else corpora/data).
    #[arg(long, value_name = "DIR")]
    pub data: Option<PathBuf>,
    /// Profiles used when a reference's raw data is absent.
    #[arg(long, default_value = "reports/profiles", value_name = "DIR")]
    pub profiles: PathBuf,
    /// Output folder (CSV, JSON, plots).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Bootstrap resamples.
    #[arg(long, default_value_t = 200, value_parser = clap::value_parser!(u64).range(1..))]
    pub bootstrap: u64,
    /// Bootstrap seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Sample size N of `types_at_n`, the expected word types in N random
    /// word tokens (lowered to the smallest corpus's word tokens).
    #[arg(long, default_value_t = 1000, value_name = "N", value_parser = clap::value_parser!(u64).range(1..))]
    pub types_at: u64,
    /// Registry file.
    #[arg(long, value_name = "FILE")]
    pub registry: Option<PathBuf>,
    /// POS tagger: `perceptron` (built in) or `bert:DIR`.
    #[arg(long, default_value = "perceptron", value_name = "T")]
    pub tagger: String,
    /// Syntax pipeline.
    #[command(flatten)]
    pub syntax: super::accurate::SyntaxArgs,
    /// Reader options for the new corpus (references are read as `report`
    /// reads them).
    #[command(flatten)]
    pub read: ReadArgs,
}

impl CompareArgs {
    /// The comparison's configuration (the tagger and reader flags checked).
    pub fn to_config(&self) -> Result<CompareConfig> {
        if self.bootstrap == 0 {
            return Err(crate::error::Error::Usage(
                "--bootstrap must be at least 1".into(),
            ));
        }
        Ok(CompareConfig {
            spec: self.spec.clone(),
            against: self.against.clone(),
            data: self.data.clone(),
            profiles: self.profiles.clone(),
            out: self.out.clone(),
            bootstrap: self.bootstrap,
            seed: self.seed,
            types_at: self.types_at,
            registry: self.registry.clone(),
            pipeline: self.syntax.choice(&self.tagger)?,
            read: self.read.options()?,
        })
    }
}

/// Run `corplex compare`.
pub fn run_compare(args: &CompareArgs) -> Result<()> {
    crate::report::compare::run(&args.to_config()?)
}
