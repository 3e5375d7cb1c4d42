//! A BERT token classifier in candle (Hugging Face names and layout) and the
//! POS backend built on it: `--tagger bert:DIR` loads a local
//! `BertForTokenClassification` folder (`config.json` with `id2label` PTB
//! tags, `model.safetensors`, `vocab.txt` or `tokenizer.json`).
//!
//! Words are split into WordPiece pieces; each word takes the label of its
//! first piece (the usual token-classification convention). Sentences longer
//! than the position table are tagged in windows.

use std::collections::HashMap;
use std::path::Path;

use candle_core::{Device, Tensor, D};
use serde::Deserialize;
use tokenizers::models::wordpiece::WordPiece;
use tokenizers::Tokenizer;

use crate::error::{Error, Result};

type CResult<T> = candle_core::Result<T>;

/// The fields of a BERT `config.json` that the model needs.
#[derive(Debug, Clone, Deserialize)]
pub struct BertConfig {
    /// Vocabulary rows.
    pub vocab_size: usize,
    /// Width.
    pub hidden_size: usize,
    /// Layers.
    pub num_hidden_layers: usize,
    /// Heads.
    pub num_attention_heads: usize,
    /// MLP width.
    pub intermediate_size: usize,
    /// Position rows.
    pub max_position_embeddings: usize,
    /// Segment rows.
    #[serde(default = "two")]
    pub type_vocab_size: usize,
    /// LayerNorm epsilon.
    #[serde(default = "eps")]
    pub layer_norm_eps: f64,
    /// `gelu` (erf) or `gelu_new` (tanh).
    #[serde(default = "gelu")]
    pub hidden_act: String,
    /// Label names by id.
    #[serde(default)]
    pub id2label: HashMap<String, String>,
}

impl BertConfig {
    /// The first field that makes this shape unusable, with why.
    pub fn problem(&self) -> Option<(&'static str, String)> {
        let sizes = [
            ("vocab_size", self.vocab_size),
            ("hidden_size", self.hidden_size),
            ("num_hidden_layers", self.num_hidden_layers),
            ("num_attention_heads", self.num_attention_heads),
            ("intermediate_size", self.intermediate_size),
            ("type_vocab_size", self.type_vocab_size),
        ];
        if let Some((name, _)) = sizes.iter().find(|(_, v)| *v == 0) {
            return Some((*name, "must be at least 1".into()));
        }
        if self.max_position_embeddings < 2 {
            return Some((
                "max_position_embeddings",
                "must be at least 2 ([CLS] and [SEP])".into(),
            ));
        }
        if !self.hidden_size.is_multiple_of(self.num_attention_heads) {
            return Some((
                "num_attention_heads",
                format!(
                    "{} heads do not divide hidden_size {}",
                    self.num_attention_heads, self.hidden_size
                ),
            ));
        }
        None
    }
}

fn two() -> usize {
    2
}
fn eps() -> f64 {
    1e-12
}
fn gelu() -> String {
    "gelu".into()
}

/// PyTorch `nn.Linear`: weight `[out, in]`, bias `[out]`.
pub(crate) struct Linear {
    /// Weight `[out, in]`.
    pub(crate) w: Tensor,
    /// Bias `[out]`.
    pub(crate) b: Tensor,
}

impl Linear {
    /// `y = x·Wᵀ + b` on the last dimension of `x` `[…, in]` → `[…, out]`
    /// (candle stacks the batch rows into one matrix product).
    pub(crate) fn forward(&self, x: &Tensor) -> CResult<Tensor> {
        x.broadcast_matmul(&self.w.t()?)?.broadcast_add(&self.b)
    }
}

struct Norm {
    w: Tensor,
    b: Tensor,
    eps: f64,
}

impl Norm {
    fn forward(&self, x: &Tensor) -> CResult<Tensor> {
        crate::nn::ops::layer_norm(x, &self.w, &self.b, self.eps)
    }
}

struct Layer {
    q: Linear,
    k: Linear,
    v: Linear,
    attn_out: Linear,
    attn_norm: Norm,
    inter: Linear,
    out: Linear,
    out_norm: Norm,
}

/// A BERT encoder (embeddings and layers, no head): ids to hidden states.
pub struct BertEncoder {
    /// Its shape.
    pub config: BertConfig,
    word: Tensor,
    pos: Tensor,
    typ: Tensor,
    emb_norm: Norm,
    layers: Vec<Layer>,
}

impl BertEncoder {
    /// Build from HF tensors (`bert.` prefix optional).
    pub fn from_tensors(config: BertConfig, t: &HashMap<String, Tensor>) -> CResult<BertEncoder> {
        let get = |n: &str| -> CResult<Tensor> {
            t.get(n)
                .or_else(|| t.get(&format!("bert.{n}")))
                .cloned()
                .ok_or_else(|| candle_core::Error::Msg(format!("missing tensor `{n}`")))
        };
        let lin = |p: &str| -> CResult<Linear> {
            Ok(Linear {
                w: get(&format!("{p}.weight"))?,
                b: get(&format!("{p}.bias"))?,
            })
        };
        let norm = |p: &str| -> CResult<Norm> {
            Ok(Norm {
                w: get(&format!("{p}.weight"))?,
                b: get(&format!("{p}.bias"))?,
                eps: config.layer_norm_eps,
            })
        };
        let layers = (0..config.num_hidden_layers)
            .map(|l| {
                let p = format!("encoder.layer.{l}");
                Ok(Layer {
                    q: lin(&format!("{p}.attention.self.query"))?,
                    k: lin(&format!("{p}.attention.self.key"))?,
                    v: lin(&format!("{p}.attention.self.value"))?,
                    attn_out: lin(&format!("{p}.attention.output.dense"))?,
                    attn_norm: norm(&format!("{p}.attention.output.LayerNorm"))?,
                    inter: lin(&format!("{p}.intermediate.dense"))?,
                    out: lin(&format!("{p}.output.dense"))?,
                    out_norm: norm(&format!("{p}.output.LayerNorm"))?,
                })
            })
            .collect::<CResult<Vec<_>>>()?;
        Ok(BertEncoder {
            word: get("embeddings.word_embeddings.weight")?,
            pos: get("embeddings.position_embeddings.weight")?,
            typ: get("embeddings.token_type_embeddings.weight")?,
            emb_norm: norm("embeddings.LayerNorm")?,
            layers,
            config,
        })
    }

    /// The HF names of the tensors this encoder reads, without prefix.
    pub fn tensor_names(config: &BertConfig) -> Vec<String> {
        let mut names: Vec<String> = [
            "embeddings.word_embeddings.weight",
            "embeddings.position_embeddings.weight",
            "embeddings.token_type_embeddings.weight",
            "embeddings.LayerNorm.weight",
            "embeddings.LayerNorm.bias",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        for l in 0..config.num_hidden_layers {
            for m in [
                "attention.self.query",
                "attention.self.key",
                "attention.self.value",
                "attention.output.dense",
                "attention.output.LayerNorm",
                "intermediate.dense",
                "output.dense",
                "output.LayerNorm",
            ] {
                for wb in ["weight", "bias"] {
                    names.push(format!("encoder.layer.{l}.{m}.{wb}"));
                }
            }
        }
        names
    }

    fn act(&self, x: &Tensor) -> CResult<Tensor> {
        match self.config.hidden_act.as_str() {
            "gelu_new" | "gelu_pytorch_tanh" => x.gelu(),
            _ => crate::nn::ops::gelu_erf(x),
        }
    }

    /// Hidden states `[B, T, hidden]` for ids `[B, T]` and a 0/1 attention
    /// mask. Padding rows are zero in inference on CPU (only the real
    /// pieces are computed) and computed values elsewhere: read the real
    /// pieces only.
    pub fn forward(&self, ids: &Tensor, mask: &Tensor) -> CResult<Tensor> {
        self.forward_with(ids, mask, None)
    }

    /// [`BertEncoder::forward`] with `extra` `[B, T, hidden]` added to the
    /// input embeddings (before their LayerNorm), as the segment embeddings
    /// are.
    pub fn forward_with(
        &self,
        ids: &Tensor,
        mask: &Tensor,
        extra: Option<&Tensor>,
    ) -> CResult<Tensor> {
        let x = self.embed(ids, extra)?;
        // Inference on CPU runs the fused attention on the real pieces only
        // (no gradient; the same outputs to rounding, zero padding rows);
        // training the composed ops.
        if self.fused(&x) {
            self.layers_fused(x, mask, None)
        } else {
            self.layers_composed(x, mask)
        }
    }

    /// The final hidden states of some pieces only, `[R, hidden]`: row `r`
    /// is piece `rows[r]` of the flattened `[B·T]` batch (`b·T + t`), zeros
    /// where `rows[r]` is `u32::MAX`. In inference on CPU the layers run on
    /// the real pieces only (a padding piece's row is zero) and the last
    /// layer computes only the rows asked for after its attention (a
    /// word-level model reads one piece per word); otherwise all rows are
    /// computed, then those returned.
    pub fn forward_rows(
        &self,
        ids: &Tensor,
        mask: &Tensor,
        extra: Option<&Tensor>,
        rows: &[u32],
    ) -> CResult<Tensor> {
        let x = self.embed(ids, extra)?;
        if self.fused(&x) {
            return self.layers_fused(x, mask, Some(rows));
        }
        let h = self.layers_composed(x, mask)?;
        crate::nn::ops::gather_rows(&h.flatten_to(1)?, rows)
    }

    /// The normalized input embeddings `[B, T, H]` of ids `[B, T]`, with
    /// `extra` added before the LayerNorm.
    fn embed(&self, ids: &Tensor, extra: Option<&Tensor>) -> CResult<Tensor> {
        let (b, t) = ids.dims2()?;
        let h = self.config.hidden_size;
        let pos = Tensor::arange(0u32, t as u32, ids.device())?;
        let x = self
            .word
            .index_select(&ids.flatten_all()?, 0)?
            .reshape((b, t, h))?
            .broadcast_add(&self.pos.index_select(&pos, 0)?.unsqueeze(0)?)?
            .broadcast_add(&self.typ.get(0)?)?;
        let x = match extra {
            Some(e) => (x + e)?,
            None => x,
        };
        self.emb_norm.forward(&x)
    }

    /// Whether [`BertEncoder::layers_fused`] may run on `x`: CPU f32, and
    /// neither `x` nor any layer's weights track a gradient (inference).
    fn fused(&self, x: &Tensor) -> bool {
        let tracked = |l: &Layer| {
            [&l.q, &l.k, &l.v, &l.attn_out, &l.inter, &l.out]
                .iter()
                .any(|lin| lin.w.track_op() || lin.b.track_op())
        };
        x.device().is_cpu()
            && x.dtype() == candle_core::DType::F32
            && !x.track_op()
            && !self.layers.iter().any(tracked)
    }

    /// The layers as composed candle ops (differentiable; any device).
    fn layers_composed(&self, mut x: Tensor, mask: &Tensor) -> CResult<Tensor> {
        let bias = padding_bias(mask, x.dtype())?;
        for l in &self.layers {
            let (q, k, v) = (l.q.forward(&x)?, l.k.forward(&x)?, l.v.forward(&x)?);
            let y = composed_attention(&q, &k, &v, &bias, self.config.num_attention_heads)?;
            x = self.after_attention(l, &y, &x)?;
        }
        Ok(x)
    }

    /// The rest of layer `l` after its attention `y`, on input rows `x`:
    /// output projection, residual and LayerNorm, then the MLP, residual
    /// and LayerNorm.
    fn after_attention(&self, l: &Layer, y: &Tensor, x: &Tensor) -> CResult<Tensor> {
        let x = l.attn_norm.forward(&(l.attn_out.forward(y)? + x)?)?;
        let m = l.out.forward(&self.act(&l.inter.forward(&x)?)?)?;
        l.out_norm.forward(&(m + &x)?)
    }

    /// The layers with [`crate::nn::attention::self_attention`] (inference
    /// only) over the embeddings `x` `[B, T, H]`, on the real pieces alone
    /// (packed: no padding row is computed). Returns `[B, T, H]` with zero
    /// padding rows, or with `rows` those rows `[R, H]` (see
    /// [`BertEncoder::forward_rows`]), the last layer's output projection
    /// and MLP then running on those rows only.
    fn layers_fused(&self, x: Tensor, mask: &Tensor, rows: Option<&[u32]>) -> CResult<Tensor> {
        use crate::nn::ops::gather_rows;
        let (b, t, h) = x.dims3()?;
        if mask.dims() != [b, t] {
            candle_core::bail!("corplex encoder: mask {:?} for ids [{b}, {t}]", mask.dims())
        }
        let keep: Vec<u32> = mask
            .to_dtype(candle_core::DType::U32)?
            .flatten_all()?
            .to_vec1()?;
        // the real pieces packed: sentence s is rows spans[s]; packed[p] is
        // the packed row of batch piece p (u32::MAX for padding)
        let mut packed = vec![u32::MAX; b * t];
        let mut real: Vec<u32> = Vec::with_capacity(b * t);
        let mut spans = Vec::with_capacity(b);
        for s in 0..b {
            let start = real.len();
            for p in s * t..(s + 1) * t {
                if keep[p] != 0 {
                    packed[p] = real.len() as u32;
                    real.push(p as u32);
                }
            }
            spans.push((start, real.len() - start));
        }
        // the rows to return, as packed rows
        let mut out: Vec<u32> = match rows {
            None => packed,
            Some(r) => r
                .iter()
                .map(|&p| match p {
                    u32::MAX => Ok(p),
                    _ => packed.get(p as usize).copied().ok_or_else(|| {
                        candle_core::Error::Msg(format!("corplex encoder: row {p} of {}", b * t))
                    }),
                })
                .collect::<CResult<_>>()?,
        };
        let mut x = gather_rows(&x.flatten_to(1)?, &real)?; // [R, H]
        let heads = self.config.num_attention_heads;
        let last = self.layers.len().saturating_sub(1);
        for (i, l) in self.layers.iter().enumerate() {
            let (q, k, v) = (l.q.forward(&x)?, l.k.forward(&x)?, l.v.forward(&x)?);
            let mut y = crate::nn::attention::self_attention(&q, &k, &v, &spans, heads)?;
            if rows.is_some() && i == last {
                // the last layer's projection and MLP on the rows returned
                // only (zero rows where out is u32::MAX, so that they are
                // zeroed again below)
                y = gather_rows(&y, &out)?;
                x = gather_rows(&x, &out)?;
                out = (0..out.len() as u32)
                    .zip(&out)
                    .map(|(k, &p)| if p == u32::MAX { p } else { k })
                    .collect();
            }
            x = self.after_attention(l, &y, &x)?;
        }
        let x = gather_rows(&x, &out)?;
        match rows {
            Some(_) => Ok(x),
            None => x.reshape((b, t, h)),
        }
    }
}

/// The additive attention bias `[B, 1, 1, T]` of a 0/1 mask `[B, T]`:
/// padding keys get a large negative number, as transformers does.
pub(crate) fn padding_bias(mask: &Tensor, dtype: candle_core::DType) -> CResult<Tensor> {
    let (b, t) = mask.dims2()?;
    ((mask.to_dtype(dtype)? - 1.0)? * f32::MAX as f64)?.reshape((b, 1, 1, t))
}

/// Self-attention of `heads` heads over `q`, `k` and `v` `[B, T, H]` as
/// composed candle ops (differentiable; any device), with `bias`
/// ([`padding_bias`]) on the scores.
pub(crate) fn composed_attention(
    q: &Tensor,
    k: &Tensor,
    v: &Tensor,
    bias: &Tensor,
    heads: usize,
) -> CResult<Tensor> {
    let (b, t, h) = q.dims3()?;
    let hd = h / heads;
    let split = |y: &Tensor| -> CResult<Tensor> {
        y.reshape((b, t, heads, hd))?.transpose(1, 2)?.contiguous()
    };
    let (q, k, v) = (split(q)?, split(k)?, split(v)?);
    let att = (q.matmul(&k.t()?.contiguous()?)? / (hd as f64).sqrt())?;
    let att = candle_nn::ops::softmax_last_dim(&att.broadcast_add(bias)?)?;
    att.matmul(&v)?.transpose(1, 2)?.reshape((b, t, h))
}

/// `BertForTokenClassification`.
pub struct BertTagger {
    /// Its shape.
    pub config: BertConfig,
    encoder: BertEncoder,
    classifier: Linear,
    /// Label names by id.
    pub labels: Vec<String>,
}

impl BertTagger {
    /// Build from HF tensors (`bert.` prefix optional).
    pub fn from_tensors(config: BertConfig, t: &HashMap<String, Tensor>) -> CResult<BertTagger> {
        let get = |n: &str| -> CResult<Tensor> {
            t.get(n)
                .cloned()
                .ok_or_else(|| candle_core::Error::Msg(format!("missing tensor `{n}`")))
        };
        let classifier = Linear {
            w: get("classifier.weight")?,
            b: get("classifier.bias")?,
        };
        let n_labels = classifier.w.dim(0)?;
        let labels = (0..n_labels)
            .map(|i| {
                config
                    .id2label
                    .get(&i.to_string())
                    .cloned()
                    .unwrap_or_else(|| format!("LABEL_{i}"))
            })
            .collect();
        Ok(BertTagger {
            encoder: BertEncoder::from_tensors(config.clone(), t)?,
            classifier,
            labels,
            config,
        })
    }

    /// Logits `[B, T, labels]` for ids `[B, T]` and a 0/1 attention mask.
    pub fn forward(&self, ids: &Tensor, mask: &Tensor) -> CResult<Tensor> {
        self.classifier.forward(&self.encoder.forward(ids, mask)?)
    }
}

/// The BERT POS backend: tokenizer + model + device.
pub struct BertPos {
    model: BertTagger,
    tok: Tokenizer,
    cls: u32,
    sep: u32,
    pad: u32,
    device: Device,
}

impl BertPos {
    /// Load a Hugging Face token-classification folder.
    pub fn load(dir: &Path) -> Result<BertPos> {
        let dev = Device::Cpu;
        let cp = dir.join("config.json");
        let s = std::fs::read_to_string(&cp).map_err(|e| Error::io(&cp, e))?;
        let config: BertConfig = serde_json::from_str(&s).map_err(|e| {
            Error::input(
                crate::error::Location::file(&cp).at_line(e.line() as u64),
                format!("not a BERT config: {e}"),
            )
        })?;
        if let Some((field, why)) = config.problem() {
            return Err(Error::input(
                crate::error::Location::file(&cp).with_field(Some(field)),
                format!("not a usable BERT config: {field} {why}"),
            ));
        }
        let wp = dir.join("model.safetensors");
        let w = crate::nn::weights::load_f32(&wp, &dev)?;
        let model = BertTagger::from_tensors(config, &w)
            .map_err(|e| Error::Other(format!("{}: {e}", dir.display())))?;
        let tj = dir.join("tokenizer.json");
        let tok = if tj.exists() {
            Tokenizer::from_file(&tj).map_err(|e| Error::Other(format!("{}: {e}", tj.display())))?
        } else {
            let vp = dir.join("vocab.txt");
            let wpm = WordPiece::from_file(&vp.to_string_lossy())
                .unk_token("[UNK]".into())
                .build()
                .map_err(|e| Error::Other(format!("{}: {e}", vp.display())))?;
            Tokenizer::new(wpm)
        };
        let id = |s: &str| {
            tok.token_to_id(s)
                .ok_or_else(|| Error::Usage(format!("{}: vocabulary lacks {s}", dir.display())))
        };
        Ok(BertPos {
            cls: id("[CLS]")?,
            sep: id("[SEP]")?,
            pad: id("[PAD]").unwrap_or(0),
            model,
            tok,
            device: dev,
        })
    }

    /// The label names.
    pub fn labels(&self) -> &[String] {
        &self.model.labels
    }

    /// Lower-case input when the vocabulary is uncased (no upper-case pieces).
    fn piece_ids(&self, word: &str) -> Result<Vec<u32>> {
        let lower = self.tok.token_to_id("The").is_none() && self.tok.token_to_id("the").is_some();
        let w = if lower {
            word.to_lowercase()
        } else {
            word.to_string()
        };
        let enc = self
            .tok
            .encode(w.as_str(), false)
            .map_err(|e| Error::Other(format!("bert tokenizer: {e}")))?;
        let ids = enc.get_ids().to_vec();
        Ok(if ids.is_empty() {
            vec![self.tok.token_to_id("[UNK]").unwrap_or(0)]
        } else {
            ids
        })
    }

    /// Label ids (into [`BertPos::labels`]) of each word of each sentence.
    pub fn tag(&self, sents: &[Vec<&str>]) -> Result<Vec<Vec<usize>>> {
        let max = self.model.config.max_position_embeddings.min(512);
        // Pieces of each word; windows of words that fit with [CLS]/[SEP].
        let mut rows: Vec<(usize, usize, Vec<u32>, Vec<usize>)> = Vec::new(); // (sent, first word, ids, first-piece positions)
        for (si, words) in sents.iter().enumerate() {
            let mut cur: Vec<u32> = vec![self.cls];
            let mut firsts = Vec::new();
            let mut start = 0;
            for (wi, w) in words.iter().enumerate() {
                let mut p = self.piece_ids(w)?;
                p.truncate(max - 2);
                if cur.len() + p.len() + 1 > max {
                    cur.push(self.sep);
                    rows.push((
                        si,
                        start,
                        std::mem::replace(&mut cur, vec![self.cls]),
                        std::mem::take(&mut firsts),
                    ));
                    start = wi;
                }
                firsts.push(cur.len());
                cur.extend(p);
            }
            cur.push(self.sep);
            rows.push((si, start, cur, firsts));
        }
        let mut out: Vec<Vec<usize>> = sents.iter().map(|s| vec![0; s.len()]).collect();
        let cerr = |e: candle_core::Error| Error::Other(format!("bert: {e}"));
        for chunk in rows.chunks(32) {
            let t = chunk.iter().map(|r| r.2.len()).max().unwrap_or(2);
            let b = chunk.len();
            let mut ids = vec![self.pad; b * t];
            let mut mask = vec![0u32; b * t];
            for (r, row) in chunk.iter().enumerate() {
                for (i, &id) in row.2.iter().enumerate() {
                    ids[r * t + i] = id;
                    mask[r * t + i] = 1;
                }
            }
            let ids = Tensor::from_vec(ids, (b, t), &self.device).map_err(cerr)?;
            let mask = Tensor::from_vec(mask, (b, t), &self.device).map_err(cerr)?;
            let best: Vec<Vec<u32>> = self
                .model
                .forward(&ids, &mask)
                .and_then(|l| l.argmax(D::Minus1))
                .and_then(|a| a.to_vec2())
                .map_err(cerr)?;
            for (r, row) in chunk.iter().enumerate() {
                for (k, &p) in row.3.iter().enumerate() {
                    out[row.0][row.1 + k] = best[r][p] as usize;
                }
            }
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Var;

    /// A random tiny encoder (width 24, 3 heads, 2 layers): its tensors
    /// plain (inference) or as variables (training's composed ops).
    fn tiny(vars: bool) -> BertEncoder {
        let config = BertConfig {
            vocab_size: 50,
            hidden_size: 24,
            num_hidden_layers: 2,
            num_attention_heads: 3,
            intermediate_size: 48,
            max_position_embeddings: 40,
            type_vocab_size: 2,
            layer_norm_eps: 1e-12,
            hidden_act: "gelu".into(),
            id2label: HashMap::new(),
        };
        let mut seed = 7u64;
        let mut next = move || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((seed >> 40) as f32 / (1u64 << 24) as f32 - 0.5) * 0.8
        };
        let h = config.hidden_size;
        let shape = |n: &str| -> Vec<usize> {
            let lin = |o: usize, i: usize| {
                if n.ends_with("weight") {
                    vec![o, i]
                } else {
                    vec![o]
                }
            };
            match n {
                _ if n.contains("word_embeddings") => vec![config.vocab_size, h],
                _ if n.contains("position_embeddings") => vec![config.max_position_embeddings, h],
                _ if n.contains("token_type") => vec![config.type_vocab_size, h],
                _ if n.contains("LayerNorm") => vec![h],
                _ if n.contains("intermediate") => lin(config.intermediate_size, h),
                _ if n.contains("output.dense") && !n.contains("attention") => {
                    lin(h, config.intermediate_size)
                }
                _ => lin(h, h),
            }
        };
        let t: HashMap<String, Tensor> = BertEncoder::tensor_names(&config)
            .into_iter()
            .map(|n| {
                let dims = shape(&n);
                let v: Vec<f32> = (0..dims.iter().product()).map(|_| next()).collect();
                let x = Tensor::from_vec(v, dims, &Device::Cpu).unwrap();
                let x = if vars {
                    Var::from_tensor(&x).unwrap().as_tensor().clone()
                } else {
                    x
                };
                (n, x)
            })
            .collect();
        BertEncoder::from_tensors(config, &t).unwrap()
    }

    #[test]
    fn fused_inference_matches_the_composed_layers_on_real_pieces() {
        let (fast, composed) = (tiny(false), tiny(true));
        let (b, t) = (3, 21);
        let lens = [21usize, 9, 2];
        let ids: Vec<u32> = (0..b * t).map(|i| (i * 7 % 50) as u32).collect();
        let keep: Vec<u32> = (0..b * t).map(|i| (i % t < lens[i / t]) as u32).collect();
        let ids = Tensor::from_vec(ids, (b, t), &Device::Cpu).unwrap();
        let mask = Tensor::from_vec(keep, (b, t), &Device::Cpu).unwrap();
        let want = composed.forward(&ids, &mask).unwrap();
        assert!(want.track_op(), "the variables take the composed path");
        let got = fast.forward(&ids, &mask).unwrap();
        let (w, g) = (
            want.to_vec3::<f32>().unwrap(),
            got.to_vec3::<f32>().unwrap(),
        );
        let mut worst = 0f32;
        for (bi, &len) in lens.iter().enumerate() {
            for i in 0..len {
                for (x, y) in w[bi][i].iter().zip(&g[bi][i]) {
                    worst = worst.max((x - y).abs());
                }
            }
        }
        assert!(worst < 1e-4, "largest difference {worst}");
        // some rows only: the last layer computes those (zeros for MAX)
        // (30 is a padding piece: a zero row, as u32::MAX)
        let rows = [0u32, 5, 20, u32::MAX, 21, 29, 30, 42, 43];
        let part = fast.forward_rows(&ids, &mask, None, &rows).unwrap();
        let part = part.to_vec2::<f32>().unwrap();
        let flat = |r: u32| &g[r as usize / t][r as usize % t];
        for (k, &r) in rows.iter().enumerate() {
            if r == u32::MAX || r == 30 {
                assert!(part[k].iter().all(|&x| x == 0.0), "row {r}");
            } else {
                let d = part[k].iter().zip(flat(r)).map(|(x, y)| (x - y).abs());
                assert!(d.fold(0f32, f32::max) < 1e-5, "row {r}");
            }
        }
        // the composed path's rows agree too, and a row past the batch is
        // an error
        let cpart = composed.forward_rows(&ids, &mask, None, &rows).unwrap();
        let cpart = cpart.detach().to_vec2::<f32>().unwrap();
        for (k, &r) in rows.iter().enumerate().filter(|&(_, &r)| r != 30) {
            let d = part[k].iter().zip(&cpart[k]).map(|(x, y)| (x - y).abs());
            assert!(d.fold(0f32, f32::max) < 1e-4, "composed row {r}");
        }
        assert!(fast.forward_rows(&ids, &mask, None, &[63]).is_err());
        // a mask of the wrong shape is an error, not a panic
        let short = mask.narrow(1, 0, t - 1).unwrap();
        assert!(fast.forward(&ids, &short).is_err());
    }
}
