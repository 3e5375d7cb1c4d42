//! `corplex analyze`, the reader flags shared by commands that read
//! corpora, and `corplex syllables`.

use std::path::PathBuf;

use clap::{Args, Subcommand};

use super::{choice, set_threads};
use crate::analyze::shard::{analyze_shard, Shard};
use crate::analyze::{output, CorpusResult, Settings};
use crate::corpus::{CorpusSpec, Format, Per, ReadOptions, Role, StepsText};
use crate::error::{Error, Result};
use crate::metrics::entropy::{Base, Norm};
use crate::metrics::extended::ExtOptions;
use crate::metrics::Groups;
use crate::syntax::tree::TreeStyle;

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
    #[arg(long, value_parser = choice::<Role>(Role::NAMES), default_value_t = Role::All)]
    pub role: Role,
    /// COST steps: `plain` strips `Step N.` and `(ACTION: … | TARGET: …)`.
    #[arg(long, value_parser = choice::<StepsText>(StepsText::NAMES), default_value_t = StepsText::Plain)]
    pub steps_text: StepsText,
    /// Skip malformed records (reported with their location) instead of stopping.
    #[arg(long)]
    pub skip_bad: bool,
    /// Longest line or record accepted, in bytes.
    #[arg(long, default_value_t = 16 << 20, value_name = "N")]
    pub max_record_bytes: usize,
    /// TFRecord (RLDS) episodes: one item per `episode` or per `step`.
    #[arg(long, value_parser = choice::<Per>(Per::NAMES), default_value_t = Per::Episode)]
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
    /// Metric groups (comma list): readability, types, lengths, syntax,
    /// entropy, `all` (those five, the default); appended groups:
    /// readability_all, lexdiv, diversity, `extended` (those three).
    #[arg(long, default_value = "all", value_name = "LIST")]
    pub metrics: String,
    /// `types_at_n` (lexdiv): expected word types in a random sample of N tokens.
    #[arg(long, default_value_t = 1000, value_name = "N")]
    pub types_at: u64,
    /// Pairwise measures (diversity's homogenization) are exact up to N
    /// items and use a seeded sample of N items above (N at most 5,000).
    #[arg(long, default_value_t = 500, value_name = "N")]
    pub pairs_max: usize,
    /// Seed of the samples the appended groups draw.
    #[arg(long, default_value_t = 42, value_name = "S")]
    pub sample_seed: u64,
    /// Tree style for depth: `spacy` (adpositions head their objects; the default, comparable with published tables), `clearnlp` (also copulas, gerund prepositions and chained conjuncts, the scheme of spaCy's English models) or `ud` (as parsed).
    #[arg(long, value_parser = choice::<TreeStyle>(TreeStyle::NAMES), default_value_t = TreeStyle::Spacy)]
    pub tree_style: TreeStyle,
    /// Entropy log base.
    #[arg(long, value_parser = choice::<Base>(Base::NAMES), default_value_t = Base::Two)]
    pub entropy_base: Base,
    /// Entropy normalization: by the family's tokens or by all tokens.
    #[arg(long, value_parser = choice::<Norm>(Norm::NAMES), default_value_t = Norm::Family)]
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
    /// Syntax pipeline.
    #[command(flatten)]
    pub syntax: super::accurate::SyntaxArgs,
    /// No progress bar.
    #[arg(long, short)]
    pub quiet: bool,
    /// Analyse only shard I of N (0 <= I < N): item k of the reader is in shard k % N.
    #[arg(long, value_name = "I/N")]
    pub shard: Option<Shard>,
    /// Write the corpus's profile (for `corplex merge`) to FILE; one SPEC only.
    #[arg(long, value_name = "FILE")]
    pub profile_out: Option<PathBuf>,
    /// Reader options.
    #[command(flatten)]
    pub read: ReadArgs,
}

impl AnalyzeArgs {
    /// The analysis settings these flags give.
    pub fn settings(&self) -> Result<Settings> {
        let limit = crate::metrics::diversity::homogenization::PAIRS_MAX_LIMIT;
        if self.pairs_max > limit {
            return Err(Error::Usage(format!(
                "--pairs-max {}: at most {limit} (the pairs' F1 are held in memory)",
                self.pairs_max
            )));
        }
        Ok(Settings {
            groups: self.metrics.parse::<Groups>()?,
            tree_style: self.tree_style,
            entropy_base: self.entropy_base,
            entropy_norm: self.entropy_norm,
            vocabulary: self.profile_out.is_some(),
            pipeline: self.syntax.choice(&self.tagger)?,
            extended: ExtOptions {
                types_at: self.types_at,
                pairs_max: self.pairs_max,
                seed: self.sample_seed,
            },
        })
    }
}

/// Analyze the corpora of `analyze` (the `--shard` of each) and return the
/// per-corpus results; with `--profile-out` and one SPEC, also write its
/// profile.
pub fn analyze(args: &AnalyzeArgs) -> Result<Vec<CorpusResult>> {
    if args.profile_out.is_some() && args.specs.len() != 1 {
        return Err(Error::Usage(format!(
            "--profile-out writes one corpus's profile: give one SPEC, not {}",
            args.specs.len()
        )));
    }
    let settings = args.settings()?;
    let opts = args.read.options()?;
    let specs: Vec<CorpusSpec> = args
        .specs
        .iter()
        .map(|s| s.parse())
        .collect::<Result<_>>()?;
    let results = specs
        .iter()
        .map(|s| analyze_shard(s, &opts, &settings, args.shard, args.quiet))
        .collect::<Result<Vec<_>>>()?;
    if let (Some(path), [spec], [result]) = (&args.profile_out, &specs[..], &results[..]) {
        let p = crate::report::shards::profile_of(result, spec, &opts, &settings, args.shard)?;
        crate::io::write_atomic(path, p.to_json().as_bytes())?;
    }
    Ok(results)
}

/// Run `corplex analyze`: the table (or JSON) on stdout, the files in `--out`
/// (and the profile in `--profile-out`).
pub fn run(args: &AnalyzeArgs) -> Result<()> {
    set_threads(args.threads);
    let results = analyze(args)?;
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

/// Run `corplex syllables …`.
pub fn run_syllables(cmd: &SyllablesCmd) -> Result<()> {
    match cmd {
        SyllablesCmd::Build { cmudict, out } => {
            let table = crate::text::syllables::build_table(cmudict)?;
            let n = table.lines().filter(|l| !l.starts_with('#')).count();
            crate::io::write_atomic(out, table.as_bytes())?;
            eprintln!("corplex: wrote {n} headwords to {}", out.display());
            Ok(())
        }
    }
}
