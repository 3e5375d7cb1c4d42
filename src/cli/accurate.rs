//! `--syntax fast|accurate` and `--syntax-model DIR` (every command that
//! runs syntax flattens [`SyntaxArgs`]), and the flags of `corplex syntax
//! train accurate` ([`AccurateTrainArgs`]).

use std::path::PathBuf;

use clap::Args;

use super::choice;
use crate::error::Result;
use crate::syntax::accurate::SyntaxMode;
use crate::syntax::PipelineChoice;

/// Which syntax pipeline runs.
#[derive(Debug, Clone, Args)]
pub struct SyntaxArgs {
    /// Syntax pipeline: `fast` (perceptrons) or `accurate` (MiniLM tagger
    /// and biaffine parser, `models/accurate/`).
    #[arg(long, value_parser = choice::<SyntaxMode>(SyntaxMode::NAMES), default_value_t = SyntaxMode::Fast)]
    pub syntax: SyntaxMode,
    /// The accurate model's folder (default: `accurate/` in the models folder).
    #[arg(long, value_name = "DIR")]
    pub syntax_model: Option<PathBuf>,
}

impl SyntaxArgs {
    /// The pipeline these flags and `--tagger` give.
    pub fn choice(&self, tagger: &str) -> Result<PipelineChoice> {
        crate::syntax::accurate::choose(tagger, self.syntax, self.syntax_model.as_deref())
    }
}

/// The flags of `corplex syntax train accurate` (ignored by `tagger` and
/// `parser`). `--train` and `--dev` take several files joined by commas.
#[derive(Debug, Clone, Args)]
pub struct AccurateTrainArgs {
    /// Accurate only: the pretrained encoder (Hugging Face folder).
    #[arg(long, value_name = "DIR")]
    pub encoder: Option<PathBuf>,
    /// Accurate only: use this many training sentences (a seeded sample).
    #[arg(long, value_name = "N")]
    pub max_sentences: Option<usize>,
    /// Accurate only: score on the first N dev sentences.
    #[arg(long, value_name = "N")]
    pub max_dev_sentences: Option<usize>,
    /// Accurate only: stop after N optimizer steps (throughput runs).
    #[arg(long, value_name = "N")]
    pub max_steps: Option<usize>,
    /// Accurate only: sentences per optimizer step.
    #[arg(long, default_value_t = 32)]
    pub batch_size: usize,
    /// Accurate only: training sentences with more pieces are left out.
    #[arg(long, default_value_t = 256)]
    pub max_pieces: usize,
    /// Accurate only: peak learning rate of the encoder.
    #[arg(long, default_value_t = 5e-5)]
    pub lr_encoder: f64,
    /// Accurate only: peak learning rate of the heads.
    #[arg(long, default_value_t = 2e-3)]
    pub lr_heads: f64,
    /// Accurate only: arc MLP width.
    #[arg(long, default_value_t = 256)]
    pub arc_dim: usize,
    /// Accurate only: label MLP width.
    #[arg(long, default_value_t = 64)]
    pub label_dim: usize,
    /// Accurate only: dropout on word vectors and MLP outputs.
    #[arg(long, default_value_t = 0.2)]
    pub dropout: f32,
    /// Accurate only: piece pooling, `first` or `mean`.
    #[arg(long, default_value = "first", value_parser = ["first", "mean"])]
    pub pooling: String,
    /// Accurate only: add a learned vector for each word's letter case
    /// (the encoder is uncased) to the word vectors after the encoder
    /// (`words`) or to every piece's input embedding (`pieces`); 15 % of
    /// the training sentences are shown caseless each step.
    #[arg(long, default_value = "none", value_parser = ["none", "words", "pieces"])]
    pub word_shape: String,
    /// Accurate only: how arc scores become trees, here and when the model
    /// is used (recorded in config.json): `eisner`, the best projective
    /// tree, or `chu-liu-edmonds`, the best tree of any shape.
    #[arg(long, default_value = "eisner", value_parser = ["eisner", "chu-liu-edmonds"])]
    pub decoder: String,
    /// Accurate only: do not record the training words' (UPOS, XPOS) pairs
    /// in config.json (`tag_pairs`), so each word's UPOS and XPOS are
    /// chosen apart, here and when the model is used.
    #[arg(long)]
    pub no_tag_pairs: bool,
    /// Accurate only: optimizer steps between checkpoints (OUT/checkpoint/).
    #[arg(long, default_value_t = 200)]
    pub checkpoint_every: usize,
    /// Accurate only: continue from OUT/checkpoint/.
    #[arg(long)]
    pub resume: bool,
    /// Accurate only: train on the first CUDA GPU (a `cuda` build).
    #[arg(long)]
    pub cuda: bool,
    /// Accurate only: start from this accurate model folder's weights
    /// instead of the encoder's and fresh heads (further fine-tuning; its
    /// shape and label sets must be the ones the training data give).
    #[arg(long, value_name = "DIR")]
    pub init: Option<PathBuf>,
}

/// Run `corplex syntax train accurate`.
pub fn train(t: &super::syntax::TrainArgs) -> Result<()> {
    #[cfg(feature = "transformer")]
    {
        use crate::syntax::accurate::model::{Decoder, Pooling, WordShape};
        use crate::syntax::accurate::train::{train, AccurateTrainConfig};
        let a = &t.accurate;
        let encoder = a.encoder.clone().ok_or_else(|| {
            crate::error::Error::Usage("syntax train accurate: give --encoder DIR".into())
        })?;
        train(&AccurateTrainConfig {
            train: t.train.clone(),
            dev: t.dev.clone(),
            encoder,
            out: t.out.clone(),
            epochs: t.epochs,
            seed: t.seed,
            max_sentences: a.max_sentences,
            max_dev_sentences: a.max_dev_sentences,
            batch_size: a.batch_size,
            max_pieces: a.max_pieces,
            lr_encoder: a.lr_encoder,
            lr_heads: a.lr_heads,
            arc_dim: a.arc_dim,
            label_dim: a.label_dim,
            dropout: a.dropout,
            pooling: if a.pooling == "mean" {
                Pooling::Mean
            } else {
                Pooling::First
            },
            word_shape: match a.word_shape.as_str() {
                "words" => WordShape::Words,
                "pieces" => WordShape::Pieces,
                _ => WordShape::None,
            },
            tag_pairs: !a.no_tag_pairs,
            decoder: if a.decoder == "chu-liu-edmonds" {
                Decoder::ChuLiuEdmonds
            } else {
                Decoder::Eisner
            },
            checkpoint_every: a.checkpoint_every,
            resume: a.resume,
            init: a.init.clone(),
            cuda: a.cuda,
            max_steps: a.max_steps,
        })?;
        Ok(())
    }
    #[cfg(not(feature = "transformer"))]
    {
        let _ = t;
        Err(crate::error::Error::Usage(
            "syntax train accurate: this build has no `transformer` feature".into(),
        ))
    }
}
