//! The `accurate` network: a BERT (MiniLM) encoder, WordPiece pieces pooled
//! to words, UPOS and XPOS linear heads, a biaffine arc scorer and a
//! bilinear label scorer (Dozat & Manning 2017, "Deep biaffine attention
//! for neural dependency parsing").
//!
//! Shapes: `B` sentences, `T` pieces (with `[CLS]` and `[SEP]`), `N = n+1`
//! word slots (slot 0 is the root, represented by `[CLS]`), `H` encoder
//! width, `A` arc width, `L` label width, `R` labels.
//!
//! Tensor names: the encoder's Hugging Face names under `bert.`, the heads
//! under `heads.` (see [`head_shapes`]).

use std::collections::HashMap;

use candle_core::{DType, Device, Tensor, D};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::nn::bert::{BertConfig, BertEncoder, Linear};

type CResult<T> = candle_core::Result<T>;

/// How the pieces of a word make its vector.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Pooling {
    /// The first piece's hidden state.
    First,
    /// The mean of the pieces' hidden states.
    Mean,
}

/// The encoder's shape (the fields of its Hugging Face `config.json` that
/// the model reads), stored in the model's own config.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EncoderShape {
    /// Vocabulary rows.
    pub vocab_size: usize,
    /// Width `H`.
    pub hidden_size: usize,
    /// Layers.
    pub num_hidden_layers: usize,
    /// Attention heads.
    pub num_attention_heads: usize,
    /// MLP width.
    pub intermediate_size: usize,
    /// Position rows (pieces per sentence, `[CLS]` and `[SEP]` included).
    pub max_position_embeddings: usize,
    /// Segment rows.
    pub type_vocab_size: usize,
    /// LayerNorm epsilon.
    pub layer_norm_eps: f64,
    /// `gelu` or `gelu_new`.
    pub hidden_act: String,
}

impl EncoderShape {
    /// The shape of a Hugging Face BERT config.
    pub fn of(c: &BertConfig) -> EncoderShape {
        EncoderShape {
            vocab_size: c.vocab_size,
            hidden_size: c.hidden_size,
            num_hidden_layers: c.num_hidden_layers,
            num_attention_heads: c.num_attention_heads,
            intermediate_size: c.intermediate_size,
            max_position_embeddings: c.max_position_embeddings,
            type_vocab_size: c.type_vocab_size,
            layer_norm_eps: c.layer_norm_eps,
            hidden_act: c.hidden_act.clone(),
        }
    }

    /// As the encoder's config.
    pub fn bert(&self) -> BertConfig {
        BertConfig {
            vocab_size: self.vocab_size,
            hidden_size: self.hidden_size,
            num_hidden_layers: self.num_hidden_layers,
            num_attention_heads: self.num_attention_heads,
            intermediate_size: self.intermediate_size,
            max_position_embeddings: self.max_position_embeddings,
            type_vocab_size: self.type_vocab_size,
            layer_norm_eps: self.layer_norm_eps,
            hidden_act: self.hidden_act.clone(),
            id2label: HashMap::new(),
        }
    }
}

/// Training hyperparameters, kept in the model's config for the record.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainSettings {
    /// Epochs.
    pub epochs: usize,
    /// Shuffling, dropout and head-initialisation seed.
    pub seed: u64,
    /// Sentences per optimizer step.
    pub batch_size: usize,
    /// Peak learning rate of the encoder.
    pub lr_encoder: f64,
    /// Peak learning rate of the heads.
    pub lr_heads: f64,
    /// Linear warmup, as a share of all steps; then linear decay to 0.
    pub warmup: f64,
    /// AdamW decoupled weight decay (2-D weights only).
    pub weight_decay: f64,
    /// AdamW β₁.
    pub beta1: f64,
    /// AdamW β₂.
    pub beta2: f64,
    /// AdamW ε.
    pub eps: f64,
    /// Gradient-norm clipping.
    pub clip: f64,
    /// Training sentences used (after `--max-sentences`).
    pub sentences: usize,
    /// Training files, as given.
    pub train: Vec<String>,
    /// Development files, as given.
    pub dev: Vec<String>,
    /// The accurate model training started from (`--init`), if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub init: Option<String>,
}

/// Everything that fixes the network's shape and its label sets; saved as
/// `config.json` beside `model.safetensors`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AccurateConfig {
    /// Always [`FORMAT`].
    pub format: String,
    /// The encoder.
    pub encoder: EncoderShape,
    /// Arc MLP width `A`.
    pub arc_dim: usize,
    /// Label MLP width `L`.
    pub label_dim: usize,
    /// Dropout on the word vectors and the MLP outputs (training only).
    pub dropout: f32,
    /// Piece pooling.
    pub pooling: Pooling,
    /// UPOS tags by id.
    pub upos: Vec<String>,
    /// XPOS tags by id.
    pub xpos: Vec<String>,
    /// Dependency labels by id (`root` among them).
    pub labels: Vec<String>,
    /// How the weights were trained.
    pub train: TrainSettings,
    /// The encoder's WordPiece `tokenizer.json`, relative to the model
    /// folder (or absolute); the model folder's own `tokenizer.json` when
    /// absent. Training records the encoder's file instead of copying it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tokenizer: Option<String>,
    /// Where a learned vector for each word's letter case ([`word_shapes`],
    /// tensor `heads.shape.weight`) is added: the encoder is uncased, so
    /// without it `Paris` and `paris` look the same.
    #[serde(default, skip_serializing_if = "WordShape::is_none")]
    pub word_shape: WordShape,
    /// How the arc scores become a tree; configs that name none decode
    /// with [`Decoder::ChuLiuEdmonds`], as they did when they were made.
    #[serde(default)]
    pub decoder: Decoder,
    /// The (UPOS, XPOS) pairs of the training words that have both. When
    /// present, each word gets
    /// the pair of these with the highest summed log-probability instead
    /// of the best UPOS and the best XPOS apart (the two heads then cannot
    /// disagree, as `NOUN` with `VB` would).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub tag_pairs: Vec<[String; 2]>,
    /// Reparsing with the fast pipeline's output (Sagae & Lavie 2006):
    /// weights added to the model's log-probabilities of what the fast
    /// tagger and parser chose. All zero (or absent): the model alone.
    #[serde(default, skip_serializing_if = "FastGuide::is_none")]
    pub fast_guide: FastGuide,
}

/// [`AccurateConfig::fast_guide`]: log-probability bonuses (nats) for the
/// fast pipeline's choices, set after training on the dev set (a grid
/// search with `syntax eval`, see `models/README.md`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FastGuide {
    /// Added to each word's arc from the fast parser's head, before the
    /// tree is decoded.
    #[serde(default)]
    pub arc: f64,
    /// Added to the (UPOS, XPOS) pair, or to the UPOS and to the XPOS,
    /// that the fast tagger gave the word.
    #[serde(default)]
    pub tag: f64,
    /// Added to the fast parser's label of a word whose head the two
    /// agree on.
    #[serde(default)]
    pub label: f64,
}

impl FastGuide {
    /// No guidance (every weight 0).
    pub fn is_none(&self) -> bool {
        self.arc == 0.0 && self.tag == 0.0 && self.label == 0.0
    }
}

/// [`AccurateConfig::tag_pairs`] of training words given as (UPOS, XPOS):
/// the pairs whose tags are both in `upos` and `xpos` (words without an
/// XPOS, `_`, give none), in the order of the tag lists.
pub fn tag_pairs<'a>(
    words: impl Iterator<Item = (&'a str, &'a str)>,
    upos: &[String],
    xpos: &[String],
) -> Vec<[String; 2]> {
    let mut seen = std::collections::BTreeSet::new();
    for (u, x) in words {
        if let (Some(i), Some(j)) = (
            upos.iter().position(|t| t == u),
            xpos.iter().position(|t| t == x),
        ) {
            seen.insert((i, j));
        }
    }
    seen.into_iter()
        .map(|(i, j)| [upos[i].clone(), xpos[j].clone()])
        .collect()
}

/// How an accurate model turns its arc scores into a tree (both give one
/// root and a well-formed tree; [`super::mst`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Decoder {
    /// The best tree of any shape: maximum spanning arborescence
    /// (Chu–Liu/Edmonds).
    #[default]
    ChuLiuEdmonds,
    /// The best projective tree, no arc crossing another (Eisner 1996):
    /// English treebanks are 98 % projective sentences, and the arc
    /// scorer alone crosses arcs far more often.
    Eisner,
}

/// Where an accurate model adds its word-shape vectors.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum WordShape {
    /// No shape vectors.
    #[default]
    None,
    /// To the pooled word vectors, after the encoder (the heads see case).
    Words,
    /// To every piece's input embedding, before the encoder (its layers
    /// see case in context).
    Pieces,
}

impl WordShape {
    /// No shape vectors.
    pub fn is_none(&self) -> bool {
        *self == WordShape::None
    }
}

/// Word-shape classes of [`word_shapes`] (0 is the root slot).
pub const SHAPES: usize = 7;

/// The letter-case class of each word of a sentence, from 1:
/// 1 every word of a sentence without any uppercase letter (a caseless
/// sentence: command form, transcribed speech; case tells nothing there);
/// otherwise 2 starts lowercase, 3 capitalised (not the first word),
/// 4 capitalised first word, 5 all capitals (two letters or more), 6 no
/// letter first (numbers, punctuation, symbols).
pub fn word_shapes(words: &[&str]) -> Vec<u32> {
    if !words.iter().any(|w| w.chars().any(char::is_uppercase)) {
        return vec![1; words.len()];
    }
    words
        .iter()
        .enumerate()
        .map(|(i, w)| {
            let first = w.chars().next().unwrap_or(' ');
            let letters = w.chars().filter(|c| c.is_alphabetic()).count();
            if first.is_lowercase() {
                2
            } else if letters >= 2 && !w.chars().any(char::is_lowercase) {
                5
            } else if first.is_uppercase() {
                if i == 0 {
                    4
                } else {
                    3
                }
            } else {
                6
            }
        })
        .collect()
}

/// The `format` of an accurate model's `config.json`.
pub const FORMAT: &str = "corplex-accurate-1";

/// Leaky ReLU slope of the MLPs (Dozat & Manning's 0.1).
const LEAK: f64 = 0.1;

/// Names and shapes of the head tensors for a config.
pub fn head_shapes(c: &AccurateConfig) -> Vec<(String, Vec<usize>)> {
    let (h, a, l) = (c.encoder.hidden_size, c.arc_dim, c.label_dim);
    let r = c.labels.len();
    [
        ("upos.weight", vec![c.upos.len(), h]),
        ("upos.bias", vec![c.upos.len()]),
        ("xpos.weight", vec![c.xpos.len(), h]),
        ("xpos.bias", vec![c.xpos.len()]),
        ("arc_dep.weight", vec![a, h]),
        ("arc_dep.bias", vec![a]),
        ("arc_head.weight", vec![a, h]),
        ("arc_head.bias", vec![a]),
        ("arc.weight", vec![a, a]),
        ("arc.head_bias", vec![a, 1]),
        ("lab_dep.weight", vec![l, h]),
        ("lab_dep.bias", vec![l]),
        ("lab_head.weight", vec![l, h]),
        ("lab_head.bias", vec![l]),
        ("lab.bilinear", vec![r, l, l]),
        ("lab.linear", vec![r, 2 * l]),
        ("lab.bias", vec![r]),
    ]
    .into_iter()
    .chain((!c.word_shape.is_none()).then(|| ("shape.weight", vec![SHAPES, h])))
    .map(|(n, s)| (format!("heads.{n}"), s))
    .collect()
}

/// Names and shapes of every tensor of the model (encoder, then heads).
pub fn tensor_shapes(c: &AccurateConfig) -> Vec<(String, Vec<usize>)> {
    let e = &c.encoder;
    let h = e.hidden_size;
    let mut out: Vec<(String, Vec<usize>)> = BertEncoder::tensor_names(&e.bert())
        .into_iter()
        .map(|n| {
            let weight = n.ends_with(".weight");
            let shape = if n.ends_with("word_embeddings.weight") {
                vec![e.vocab_size, h]
            } else if n.ends_with("position_embeddings.weight") {
                vec![e.max_position_embeddings, h]
            } else if n.ends_with("token_type_embeddings.weight") {
                vec![e.type_vocab_size, h]
            } else if n.contains("LayerNorm") {
                vec![h]
            } else if n.contains("intermediate.dense") {
                if weight {
                    vec![e.intermediate_size, h]
                } else {
                    vec![e.intermediate_size]
                }
            } else if n.contains(".output.dense") && !n.contains("attention") {
                if weight {
                    vec![h, e.intermediate_size]
                } else {
                    vec![h]
                }
            } else if weight {
                vec![h, h]
            } else {
                vec![h]
            };
            (format!("bert.{n}"), shape)
        })
        .collect();
    out.extend(head_shapes(c));
    out
}

/// Freshly initialised head tensors (Xavier-uniform weights, zero biases),
/// from `seed`.
pub fn init_heads(c: &AccurateConfig, seed: u64, dev: &Device) -> CResult<HashMap<String, Tensor>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x6865_6164);
    let mut out = HashMap::new();
    for (name, shape) in head_shapes(c) {
        let n: usize = shape.iter().product();
        let zero = name.ends_with("bias")
            || name == "heads.lab.bilinear"
            || name == "heads.arc.weight"
            || name == "heads.shape.weight";
        let data: Vec<f32> = if zero {
            // Dozat & Manning start the biaffine matrices at zero; the
            // shape vectors start at zero so that `--init` from a model
            // without them starts from that model's outputs
            vec![0.0; n]
        } else {
            let fan: usize = shape.iter().rev().take(2).sum();
            let bound = (6.0 / fan.max(1) as f64).sqrt() as f32;
            (0..n).map(|_| rng.random_range(-bound..bound)).collect()
        };
        out.insert(name, Tensor::from_vec(data, shape, dev)?);
    }
    Ok(out)
}

/// One batch, ready for the network.
pub struct Batch {
    /// Piece ids `[B, T]` (u32).
    pub ids: Tensor,
    /// 1 for real pieces, 0 for padding `[B, T]` (u32).
    pub mask: Tensor,
    /// Pooling weights `[B, N, T]` (f32): row 0 takes `[CLS]`, row `i` the
    /// pieces of word `i`.
    pub pool: Tensor,
    /// The piece of each slot `[B·N]` that [`Pooling::First`] reads, as a
    /// row of the flattened `[B·T]` batch: `[CLS]` for the root, the first
    /// piece of each word, `u32::MAX` for padding slots.
    pub first: Vec<u32>,
    /// Additive bias `[B, 1, N]` (f32): 0 for candidate heads (the root and
    /// the sentence's words), a large negative number for padding slots.
    pub head_bias: Tensor,
    /// Word-shape classes (u32) where the model has shape vectors: of each
    /// slot `[B, N]` for [`WordShape::Words`] (0 for the root and padding),
    /// of each piece `[B, T]` for [`WordShape::Pieces`] (its word's; 0 for
    /// `[CLS]`, `[SEP]` and padding).
    pub shapes: Option<Tensor>,
    /// Words per sentence.
    pub lens: Vec<usize>,
}

/// The network's outputs for a batch.
pub struct Scores {
    /// UPOS logits `[B, N, U]`.
    pub upos: Tensor,
    /// XPOS logits `[B, N, X]`.
    pub xpos: Tensor,
    /// Arc scores `[B, N, N]`: `[b, d, h]` scores head `h` for dependent `d`,
    /// padding heads already masked.
    pub arcs: Tensor,
    /// Label MLP of each slot as a dependent `[B, N, L]`.
    lab_dep: Tensor,
    /// Label MLP of each slot as a head `[B, N, L]`.
    lab_head: Tensor,
}

/// The network: encoder and heads.
pub struct Biaffine {
    /// The hyperparameters and label sets.
    pub config: AccurateConfig,
    encoder: BertEncoder,
    upos: Linear,
    xpos: Linear,
    arc_dep: Linear,
    arc_head: Linear,
    arc_w: Tensor,
    arc_u: Tensor,
    lab_dep: Linear,
    lab_head: Linear,
    lab_u: Tensor,
    lab_w: Tensor,
    lab_b: Tensor,
    /// Shape vectors `[SHAPES, H]` (`word_shape` models).
    shape: Option<Tensor>,
}

/// Dropout masks drawn from a seeded generator (candle's CPU generator
/// cannot be seeded), scaled by `1/(1-p)`.
pub struct Dropout {
    rng: ChaCha8Rng,
    p: f32,
}

impl Dropout {
    /// A mask generator with rate `p`, seeded.
    pub fn new(p: f32, seed: u64) -> Dropout {
        Dropout {
            rng: ChaCha8Rng::seed_from_u64(seed),
            p,
        }
    }

    fn apply(&mut self, x: &Tensor) -> CResult<Tensor> {
        if self.p <= 0.0 {
            return Ok(x.clone());
        }
        let keep = 1.0 / (1.0 - self.p);
        let n = x.elem_count();
        let m: Vec<f32> = (0..n)
            .map(|_| {
                if self.rng.random::<f32>() < self.p {
                    0.0
                } else {
                    keep
                }
            })
            .collect();
        x.mul(&Tensor::from_vec(m, x.shape(), x.device())?)
    }
}

impl Biaffine {
    /// Build from named tensors ([`tensor_shapes`]); shapes must already be
    /// checked.
    pub fn from_tensors(config: AccurateConfig, t: &HashMap<String, Tensor>) -> CResult<Biaffine> {
        let get = |n: &str| -> CResult<Tensor> {
            t.get(&format!("heads.{n}"))
                .cloned()
                .ok_or_else(|| candle_core::Error::Msg(format!("missing tensor `heads.{n}`")))
        };
        let lin = |p: &str| -> CResult<Linear> {
            Ok(Linear {
                w: get(&format!("{p}.weight"))?,
                b: get(&format!("{p}.bias"))?,
            })
        };
        Ok(Biaffine {
            encoder: BertEncoder::from_tensors(config.encoder.bert(), t)?,
            upos: lin("upos")?,
            xpos: lin("xpos")?,
            arc_dep: lin("arc_dep")?,
            arc_head: lin("arc_head")?,
            arc_w: get("arc.weight")?,
            arc_u: get("arc.head_bias")?,
            lab_dep: lin("lab_dep")?,
            lab_head: lin("lab_head")?,
            lab_u: get("lab.bilinear")?,
            lab_w: get("lab.linear")?,
            lab_b: get("lab.bias")?,
            shape: if config.word_shape.is_none() {
                None
            } else {
                Some(get("shape.weight")?)
            },
            config,
        })
    }

    /// Tags and arc scores; `drop` applies dropout (training).
    pub fn forward(&self, b: &Batch, mut drop: Option<&mut Dropout>) -> CResult<Scores> {
        // the shape vector of each piece [B, T, H] (`pieces`) or of each
        // slot [B, N, H] (`words`)
        let shapes = match (&self.shape, &b.shapes) {
            (Some(sh), Some(ids)) => {
                let (bsz, n) = ids.dims2()?;
                let v = sh.index_select(&ids.flatten_all()?, 0)?; // [B·n, H]
                Some(v.reshape((bsz, n, sh.dim(1)?))?)
            }
            _ => None,
        };
        let at = self.config.word_shape;
        let extra = shapes.as_ref().filter(|_| at == WordShape::Pieces);
        let mut words = if at_first_piece(&self.config, drop.is_none()) {
            // inference reads one piece per slot: the encoder's last layer
            // computes only those
            let (bsz, n, _) = b.pool.dims3()?;
            let h = self.config.encoder.hidden_size;
            self.encoder
                .forward_rows(&b.ids, &b.mask, extra, &b.first)? // [B·N, H]
                .reshape((bsz, n, h))?
        } else {
            let hidden = self.encoder.forward_with(&b.ids, &b.mask, extra)?; // [B, T, H]
            b.pool.matmul(&hidden)? // [B, N, H]
        };
        if let Some(v) = shapes.as_ref().filter(|_| at == WordShape::Words) {
            words = (words + v)?;
        }
        let mut dropped = |x: Tensor| -> CResult<Tensor> {
            match drop.as_deref_mut() {
                Some(d) => d.apply(&x),
                None => Ok(x),
            }
        };
        words = dropped(words)?;
        let leaky = |x: Tensor| candle_nn::ops::leaky_relu(&x, LEAK);
        let ad = dropped(leaky(self.arc_dep.forward(&words)?)?)?; // [B, N, A]
        let ah = dropped(leaky(self.arc_head.forward(&words)?)?)?; // [B, N, A]
                                                                   // s[b, d, h] = ad_d · W · ah_h + ah_h · u
        let bil = ad
            .broadcast_matmul(&self.arc_w)?
            .matmul(&ah.transpose(1, 2)?.contiguous()?)?; // [B, N, N]
        let hb = ah.broadcast_matmul(&self.arc_u)?.transpose(1, 2)?; // [B, 1, N]
        let arcs = bil.broadcast_add(&hb)?.broadcast_add(&b.head_bias)?;
        Ok(Scores {
            upos: self.upos.forward(&words)?,
            xpos: self.xpos.forward(&words)?,
            arcs,
            lab_dep: dropped(leaky(self.lab_dep.forward(&words)?)?)?,
            lab_head: dropped(leaky(self.lab_head.forward(&words)?)?)?,
        })
    }

    /// Label logits `[B, N, R]` with each slot's head given by `heads`
    /// `[B, N]` (u32 slot indices).
    pub fn labels(&self, s: &Scores, heads: &Tensor) -> CResult<Tensor> {
        let (bsz, n, l) = s.lab_dep.dims3()?;
        let r = self.config.labels.len();
        // the head's label vector of every slot: rows b·N + heads[b, i]
        let offs: Vec<u32> = (0..bsz).flat_map(|b| vec![(b * n) as u32; n]).collect();
        let offs = Tensor::from_vec(offs, (bsz, n), heads.device())?;
        let rows = (heads + offs)?.flatten_all()?;
        let dep = s.lab_dep.reshape((bsz * n, l))?; // [M, L]
        let head = s.lab_head.reshape((bsz * n, l))?.index_select(&rows, 0)?; // [M, L]
                                                                              // dep · U_r · head for every r: [M, L] × [L, R·L] → [M, R, L], · head, Σ
        let u = self.lab_u.permute((1, 0, 2))?.reshape((l, r * l))?;
        let bil = dep
            .matmul(&u)?
            .reshape((bsz * n, r, l))?
            .broadcast_mul(&head.unsqueeze(1)?)?
            .sum(D::Minus1)?; // [M, R]
        let lin = Tensor::cat(&[&dep, &head], 1)?.matmul(&self.lab_w.t()?)?; // [M, R]
        (bil + lin)?
            .broadcast_add(&self.lab_b)?
            .reshape((bsz, n, r))
    }
}

/// Whether the words are read from their first pieces' rows
/// ([`Batch::first`]) rather than by the pooling matrix: with
/// [`Pooling::First`] outside training (`inference`), where the two agree.
fn at_first_piece(c: &AccurateConfig, inference: bool) -> bool {
    inference && c.pooling == Pooling::First
}

/// The large negative score of impossible heads.
pub const NEG: f32 = -1e9;

/// Build a [`Batch`] for a model of config `c` from each sentence's pieces:
/// `pieces[s][w]` the piece ids of word `w`, already cut to fit the
/// position table, and `shapes[s][w]` its [`word_shapes`] class (read only
/// when `c` has shape vectors, so it may be empty otherwise); `[cls, sep,
/// pad]` the special pieces.
pub fn make_batch(
    pieces: &[&[Vec<u32>]],
    shapes: &[&[u32]],
    [cls, sep, pad]: [u32; 3],
    c: &AccurateConfig,
    dev: &Device,
) -> CResult<Batch> {
    let bsz = pieces.len();
    let lens: Vec<usize> = pieces.iter().map(|s| s.len()).collect();
    let n = lens.iter().copied().max().unwrap_or(0) + 1;
    let t = pieces
        .iter()
        .map(|s| s.iter().map(Vec::len).sum::<usize>() + 2)
        .max()
        .unwrap_or(2);
    let mut ids = vec![pad; bsz * t];
    let mut mask = vec![0u32; bsz * t];
    let mut pool = vec![0f32; bsz * n * t];
    let mut first = vec![u32::MAX; bsz * n];
    let mut head_bias = vec![NEG; bsz * n];
    let mut shape = vec![0u32; bsz * n];
    let mut piece_shape = vec![0u32; bsz * t];
    for (b, words) in pieces.iter().enumerate() {
        let sh = shapes.get(b).copied().unwrap_or_default();
        if c.word_shape == WordShape::Words {
            shape[b * n + 1..b * n + 1 + sh.len()].copy_from_slice(sh);
        }
        let row = &mut ids[b * t..(b + 1) * t];
        let mut at = 0;
        row[at] = cls;
        at += 1;
        pool[b * n * t] = 1.0;
        first[b * n] = (b * t) as u32;
        for (w, p) in words.iter().enumerate() {
            let slot = (b * n + w + 1) * t;
            first[b * n + w + 1] = (b * t + at) as u32;
            match c.pooling {
                Pooling::First => pool[slot + at] = 1.0,
                Pooling::Mean => {
                    for k in 0..p.len() {
                        pool[slot + at + k] = 1.0 / p.len() as f32;
                    }
                }
            }
            row[at..at + p.len()].copy_from_slice(p);
            if c.word_shape == WordShape::Pieces {
                piece_shape[b * t + at..b * t + at + p.len()].fill(sh.get(w).copied().unwrap_or(0));
            }
            at += p.len();
        }
        row[at] = sep;
        at += 1;
        mask[b * t..b * t + at].fill(1);
        head_bias[b * n..b * n + words.len() + 1].fill(0.0);
    }
    Ok(Batch {
        ids: Tensor::from_vec(ids, (bsz, t), dev)?,
        mask: Tensor::from_vec(mask, (bsz, t), dev)?,
        pool: Tensor::from_vec(pool, (bsz, n, t), dev)?,
        first,
        head_bias: Tensor::from_vec(head_bias, (bsz, 1, n), dev)?,
        shapes: match c.word_shape {
            WordShape::None => None,
            WordShape::Words => Some(Tensor::from_vec(shape, (bsz, n), dev)?),
            WordShape::Pieces => Some(Tensor::from_vec(piece_shape, (bsz, t), dev)?),
        },
        lens,
    })
}

/// Mean negative log-likelihood of `gold` `[B, N]` (u32) under `logits`
/// `[B, N, K]`, over the positions where `weight` `[B, N]` (f32) is 1.
pub fn nll(logits: &Tensor, gold: &Tensor, weight: &Tensor) -> CResult<Tensor> {
    let lp = candle_nn::ops::log_softmax(logits, D::Minus1)?;
    let picked = lp
        .gather(&gold.unsqueeze(D::Minus1)?, D::Minus1)?
        .squeeze(D::Minus1)?;
    let count = weight.sum_all()?.to_scalar::<f32>()?.max(1.0);
    ((picked * weight)?.sum_all()? * (-1.0 / count as f64))?.to_dtype(DType::F32)
}

#[cfg(test)]
mod tests {
    use super::word_shapes;

    #[test]
    fn word_shapes_mark_case_and_caseless_sentences() {
        assert_eq!(word_shapes(&["pick", "up", "the", "can"]), [1, 1, 1, 1]);
        assert_eq!(word_shapes(&["i", "fly", "to", "boston", "."]), [1; 5]);
        assert_eq!(
            word_shapes(&["Paris", "is", "in", "France", ",", "USA", "3", "I"]),
            [4, 2, 2, 3, 6, 5, 6, 3]
        );
        assert!(word_shapes(&[]).is_empty());
    }
}
