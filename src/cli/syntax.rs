//! `corplex syntax train|eval|parse|clusters`.

use std::path::PathBuf;

use clap::{Args, Subcommand};

use super::choice;
use crate::error::Result;
use crate::syntax::commands::{self, ClustersConfig, EvalConfig, ParseConfig, TrainConfig, Which};

/// `corplex syntax ...`
// parsed once per process: the size of the `Train` variant does not matter
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Subcommand)]
pub enum SyntaxCmd {
    /// Train the tagger or the parser on CoNLL-U.
    Train(TrainArgs),
    /// Tag and parse gold-tokenized CoNLL-U and score it.
    Eval(EvalArgs),
    /// Tag and parse text (a corpus spec, or lines on stdin) into CoNLL-U.
    Parse(ParseArgs),
    /// Induce word classes from raw text for the tagger's cluster features.
    Clusters(ClustersArgs),
}

/// `corplex syntax clusters`
#[derive(Debug, Args)]
pub struct ClustersArgs {
    /// Corpora (`[NAME=]PATH[#FIELD]`), tokenized and sentence-split by corplex.
    pub specs: Vec<String>,
    /// CoNLL-U files whose word forms are used as they are (repeatable).
    #[arg(long)]
    pub conllu: Vec<PathBuf>,
    /// Output TSV (`word, coarse, fine`).
    #[arg(long)]
    pub out: PathBuf,
    /// Coarse class count.
    #[arg(long, default_value_t = 64)]
    pub coarse: usize,
    /// Fine class count.
    #[arg(long, default_value_t = 256)]
    pub fine: usize,
    /// Words seen fewer times get no class.
    #[arg(long, default_value_t = 3)]
    pub min_count: u32,
    /// Most passes of the exchange algorithm per clustering.
    #[arg(long, default_value_t = 15)]
    pub iterations: usize,
    /// Ambiguity classes instead of induced ones: each word's coarse class
    /// is the set of UPOS tags the --conllu files give it, its fine class
    /// the set of XPOS tags, a tag kept when it has at least SHARE of the
    /// word's occurrences (--coarse, --fine and --iterations are unused)
    #[arg(long, value_name = "SHARE")]
    pub from_tags: Option<f64>,
}

impl From<&ClustersArgs> for ClustersConfig {
    fn from(a: &ClustersArgs) -> Self {
        ClustersConfig {
            specs: a.specs.clone(),
            conllu: a.conllu.clone(),
            out: a.out.clone(),
            coarse: a.coarse,
            fine: a.fine,
            min_count: a.min_count,
            iterations: a.iterations,
            from_tags: a.from_tags,
        }
    }
}

/// `corplex syntax train`
#[derive(Debug, Args)]
pub struct TrainArgs {
    /// tagger or parser.
    #[arg(value_parser = choice::<Which>(Which::NAMES))]
    pub which: Which,
    /// Training CoNLL-U (repeatable, or a comma list): the files make one
    /// training set. A file with no XPOS at all (UD English-Atis) gets
    /// PTB tags derived from UPOS, FEATS, form and relation as the other
    /// training files use them; words where that is ambiguous keep `_`
    /// and teach the tagger their UPOS only.
    #[arg(long, required = true, value_delimiter = ',')]
    pub train: Vec<PathBuf>,
    /// Development CoNLL-U (repeatable, or a comma list), one dev set
    /// scored after every epoch; the best epoch is kept.
    #[arg(long, required = true, value_delimiter = ',')]
    pub dev: Vec<PathBuf>,
    /// Also train on a command-form copy of every training sentence that
    /// has an uppercase letter or sentence-final punctuation: all forms
    /// lowercased, and the trailing PUNCT words that head no word removed
    /// (the transform of `syntax eval --command-form`). Parser: a copy is
    /// jackknife-tagged by the fold that never saw its original.
    #[arg(long)]
    pub command_form_copies: bool,
    /// Output model file.
    #[arg(long)]
    pub out: PathBuf,
    /// Epochs.
    #[arg(long, default_value_t = 12)]
    pub epochs: usize,
    /// Shuffling seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Parser only: the tagger whose predicted tags the parser trains on
    /// (jackknifed over `--folds` folds of the training set).
    #[arg(long)]
    pub tagger: Option<PathBuf>,
    /// Parser only: folds for jackknifed training tags (0 = gold tags).
    #[arg(long, default_value_t = 5)]
    pub folds: usize,
    /// Tagger epochs for each jackknife fold.
    #[arg(long, default_value_t = 8)]
    pub fold_epochs: usize,
    /// Drop averaged weights smaller than this (model size).
    #[arg(long, default_value_t = 0.01)]
    pub prune: f32,
    /// Word classes (`syntax clusters`) for the cluster features; the model
    /// stores them. Parser: also used by the jackknife taggers.
    #[arg(long, value_name = "TSV")]
    pub clusters: Option<PathBuf>,
    /// Parser only: give the parser cluster features too (by default only
    /// the jackknife taggers use `--clusters`; with classes induced from
    /// EWT alone they cost 0.08 dev UAS).
    #[arg(long)]
    pub parser_clusters: bool,
    /// The accurate model's settings.
    #[command(flatten)]
    pub accurate: super::accurate::AccurateTrainArgs,
}

impl From<&TrainArgs> for TrainConfig {
    fn from(a: &TrainArgs) -> Self {
        TrainConfig {
            which: a.which,
            train: a.train.clone(),
            dev: a.dev.clone(),
            command_form_copies: a.command_form_copies,
            out: a.out.clone(),
            epochs: a.epochs,
            seed: a.seed,
            tagger: a.tagger.clone(),
            folds: a.folds,
            fold_epochs: a.fold_epochs,
            prune: a.prune,
            clusters: a.clusters.clone(),
            parser_clusters: a.parser_clusters,
        }
    }
}

/// `corplex syntax eval`
#[derive(Debug, Args)]
pub struct EvalArgs {
    /// Gold CoNLL-U (its tokens are used; tags and trees are predicted).
    #[arg(long)]
    pub conllu: PathBuf,
    /// Models folder (default: $CORPLEX_MODELS, else the crate's models/).
    #[arg(long)]
    pub models: Option<PathBuf>,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
    /// Also write the predictions as CoNLL-U: the gold file with UPOS,
    /// XPOS, HEAD and DEPREL predicted (DEPS cleared), for error analysis.
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
    /// Score the sentences in command form, as robot commands are written:
    /// every FORM lowercased, and, from the end of each sentence, every
    /// word whose UPOS is PUNCT and that heads no word removed (the first
    /// word always stays). The other words keep their ids, tags and
    /// heads; `--out` writes the transformed sentences.
    #[arg(long)]
    pub command_form: bool,
    /// Syntax pipeline.
    #[command(flatten)]
    pub syntax: super::accurate::SyntaxArgs,
}

impl From<&EvalArgs> for EvalConfig {
    fn from(a: &EvalArgs) -> Self {
        EvalConfig {
            conllu: a.conllu.clone(),
            models: a.models.clone(),
            out: a.out.clone(),
            command_form: a.command_form,
            syntax: Default::default(),
        }
    }
}

/// `corplex syntax parse`
#[derive(Debug, Args)]
pub struct ParseArgs {
    /// Corpora (`[NAME=]PATH[#FIELD]`); without any, lines are read from stdin.
    pub specs: Vec<String>,
    /// Output file (default stdout).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Models folder.
    #[arg(long)]
    pub models: Option<PathBuf>,
    /// Syntax pipeline.
    #[command(flatten)]
    pub syntax: super::accurate::SyntaxArgs,
}

impl From<&ParseArgs> for ParseConfig {
    fn from(a: &ParseArgs) -> Self {
        ParseConfig {
            specs: a.specs.clone(),
            out: a.out.clone(),
            models: a.models.clone(),
            syntax: Default::default(),
        }
    }
}

/// Run a `syntax` subcommand.
pub fn run(cmd: &SyntaxCmd) -> Result<()> {
    match cmd {
        SyntaxCmd::Train(a) if a.which == Which::Accurate => super::accurate::train(a),
        SyntaxCmd::Train(a) => commands::train(&a.into()),
        SyntaxCmd::Eval(a) => {
            let mut c = EvalConfig::from(a);
            c.syntax = a.syntax.choice("perceptron")?;
            let s = commands::eval(&c)?;
            if a.json {
                println!(
                    "{}",
                    serde_json::to_string_pretty(&s).expect("serializable")
                );
            } else {
                let xpos = match s.xpos {
                    Some(x) => format!("{x:.2}"),
                    None => "- (no gold XPOS)".to_string(),
                };
                println!("UPOS {:.2}  XPOS {xpos}  UAS {:.2}  LAS {:.2}  tokens {}  tokens/s {:.0}  (models loaded in {:.0} ms)", s.upos, s.uas, s.las, s.tokens, s.tokens_per_sec, s.load_seconds * 1000.0);
                println!("depth (mean nodes per sentence): gold ud {:.3}  parsed ud {:.3}  gold spacy-style {:.3}  parsed spacy-style {:.3}  gold clearnlp-style {:.3}  parsed clearnlp-style {:.3}", s.depth_gold_ud, s.depth_parsed_ud, s.depth_gold_spacy, s.depth_parsed_spacy, s.depth_gold_clearnlp, s.depth_parsed_clearnlp);
            }
            Ok(())
        }
        SyntaxCmd::Parse(a) => {
            let mut c = ParseConfig::from(a);
            c.syntax = a.syntax.choice("perceptron")?;
            commands::parse(&c)
        }
        SyntaxCmd::Clusters(a) => commands::induce_clusters(&a.into()),
    }
}
