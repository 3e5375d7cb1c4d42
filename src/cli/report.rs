//! `corplex report` and `corplex compare`.

use std::path::PathBuf;

use clap::Args;

use crate::error::Result;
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
            quiet: a.quiet,
        }
    }
}

/// Run `corplex report`.
pub fn run(args: ReportArgs) -> Result<()> {
    crate::report::run(&args.into())
}

// `corplex compare`: its flags still live beside the comparison
// (`report::compare::CompareArgs`); they move here, as `CompareArgs` with a
// `From<CompareArgs>` for the comparison's config, once that module settles.
pub use crate::report::compare::CompareArgs;

/// Run `corplex compare`.
pub fn run_compare(args: &CompareArgs) -> Result<()> {
    crate::report::compare::run(args)
}
