//! `corplex bench`.

use std::path::PathBuf;

use clap::Args;

use super::choice;
use crate::bench::{BenchConfig, Peer};
use crate::error::Result;

/// `corplex bench`
#[derive(Debug, Args)]
pub struct BenchArgs {
    /// Corpora to time (default: LIMA and Language-Table sim under --data).
    #[arg(value_name = "SPEC")]
    pub specs: Vec<String>,
    /// Data root for the default corpora (else $CORPLEX_DATA, else corpora/data).
    #[arg(long, value_name = "DIR")]
    pub data: Option<PathBuf>,
    /// Python with textstat installed (the peers' venv); without it, only corplex is timed.
    #[arg(long, value_name = "PY")]
    pub python: Option<PathBuf>,
    /// The peers folder holding reference.py (its reader is reused so both tools see the same items).
    #[arg(long, value_name = "DIR", default_value = "../shared/peers")]
    pub peers: PathBuf,
    /// Timed runs per tool; the best is kept.
    #[arg(long, default_value_t = 3)]
    pub repeat: usize,
    /// The peer: `textstat` (whole-text FK; corplex runs readability, types,
    /// lengths) or `spacy` (en_core_web_sm via the peers' script; corplex
    /// runs every metric: tagging, parsing, depth, entropy) or
    /// `readability_all` (textstat's fourteen formulas; corplex runs that group).
    #[arg(long, value_parser = choice::<Peer>(Peer::NAMES), default_value_t = Peer::Textstat)]
    pub peer: Peer,
    /// Write the results as JSON here.
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
    /// Time both tools as whole processes, start-up included: this binary's
    /// `analyze --metrics readability,types` and the textstat peer script
    /// spawned alternately (textstat only).
    #[arg(long)]
    pub whole_process: bool,
    /// The syntax pipeline corplex runs (`--peer spacy`).
    #[command(flatten)]
    pub syntax: super::accurate::SyntaxArgs,
}

impl BenchArgs {
    /// The library's configuration of these flags.
    pub fn config(self) -> Result<BenchConfig> {
        Ok(BenchConfig {
            pipeline: self.syntax.choice("perceptron")?,
            specs: self.specs,
            data: self.data,
            python: self.python,
            peers: self.peers,
            repeat: self.repeat,
            peer: self.peer,
            out: self.out,
            whole_process: self.whole_process,
        })
    }
}

/// Run `corplex bench`.
pub fn run(args: BenchArgs) -> Result<()> {
    crate::bench::run(&args.config()?)
}
