//! GPT-2 in candle, in one file (nanoGPT-style).
//!
//! Learned position embeddings, pre-LayerNorm blocks (`ln_1` → causal
//! self-attention → residual, `ln_2` → MLP with GELU-tanh → residual), a
//! final `ln_f` and an LM head tied to the token embedding `wte`.
//! Parameters carry Hugging Face names (`wte.weight`, `h.0.attn.c_attn.weight`,
//! …) and HF's `Conv1D` layout (weights `[in, out]`, `y = x·W + b`), so a
//! Hugging Face checkpoint loads as is (with or without the `transformer.`
//! prefix) and a corplex checkpoint loads in `transformers`.

use std::collections::HashMap;

use candle_core::{Device, Tensor};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// candle's result type (model code speaks candle errors; callers map them).
pub type CResult<T> = candle_core::Result<T>;

/// The shape of a GPT-2 (the fields of Hugging Face's `config.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Config {
    /// Tokens in the vocabulary (embedding rows).
    pub vocab_size: usize,
    /// Longest sequence (position embedding rows; old configs call it `n_ctx`).
    pub n_positions: usize,
    /// Width of the residual stream.
    pub n_embd: usize,
    /// Transformer blocks.
    pub n_layer: usize,
    /// Attention heads per block.
    pub n_head: usize,
    /// LayerNorm epsilon.
    #[serde(default = "default_eps")]
    pub layer_norm_epsilon: f64,
    /// Width of the MLP (default 4 × `n_embd`).
    #[serde(default)]
    pub n_inner: Option<usize>,
}

fn default_eps() -> f64 {
    1e-5
}

impl Config {
    /// A named size: `tiny` (192 wide, 4 blocks, 6 heads, 384 positions:
    /// 1.8M parameters with a 640-token BPE, 11.5M with GPT-2's vocabulary;
    /// CPU training and tests), `small` (124M, `gpt2`), `medium` (355M,
    /// `gpt2-medium`).
    pub fn named(name: &str, vocab_size: usize) -> Option<Config> {
        let (n_embd, n_layer, n_head, n_positions) = match name {
            "tiny" => (192, 4, 6, 384),
            "small" => (768, 12, 12, 1024),
            "medium" => (1024, 24, 16, 1024),
            _ => return None,
        };
        Some(Config {
            vocab_size,
            n_positions,
            n_embd,
            n_layer,
            n_head,
            layer_norm_epsilon: 1e-5,
            n_inner: None,
        })
    }

    /// The first field that makes this shape unusable, with why: a zero
    /// size, or a width that the heads do not divide.
    pub fn problem(&self) -> Option<(&'static str, String)> {
        let sizes = [
            ("vocab_size", self.vocab_size),
            ("n_positions", self.n_positions),
            ("n_embd", self.n_embd),
            ("n_layer", self.n_layer),
            ("n_head", self.n_head),
            ("n_inner", self.n_inner.unwrap_or(1)),
        ];
        if let Some((name, _)) = sizes.iter().find(|(_, v)| *v == 0) {
            return Some((*name, "must be at least 1".into()));
        }
        if !self.n_embd.is_multiple_of(self.n_head) {
            return Some((
                "n_head",
                format!("{} heads do not divide n_embd {}", self.n_head, self.n_embd),
            ));
        }
        None
    }

    /// MLP width.
    pub fn inner(&self) -> usize {
        self.n_inner.unwrap_or(4 * self.n_embd)
    }

    /// Every parameter: HF name and shape, in a fixed order.
    pub fn params(&self) -> Vec<(String, Vec<usize>)> {
        let (e, i) = (self.n_embd, self.inner());
        let mut v = vec![
            ("wte.weight".to_string(), vec![self.vocab_size, e]),
            ("wpe.weight".to_string(), vec![self.n_positions, e]),
        ];
        for l in 0..self.n_layer {
            let p = |s: &str| format!("h.{l}.{s}");
            v.push((p("ln_1.weight"), vec![e]));
            v.push((p("ln_1.bias"), vec![e]));
            v.push((p("attn.c_attn.weight"), vec![e, 3 * e]));
            v.push((p("attn.c_attn.bias"), vec![3 * e]));
            v.push((p("attn.c_proj.weight"), vec![e, e]));
            v.push((p("attn.c_proj.bias"), vec![e]));
            v.push((p("ln_2.weight"), vec![e]));
            v.push((p("ln_2.bias"), vec![e]));
            v.push((p("mlp.c_fc.weight"), vec![e, i]));
            v.push((p("mlp.c_fc.bias"), vec![i]));
            v.push((p("mlp.c_proj.weight"), vec![i, e]));
            v.push((p("mlp.c_proj.bias"), vec![e]));
        }
        v.push(("ln_f.weight".to_string(), vec![e]));
        v.push(("ln_f.bias".to_string(), vec![e]));
        v
    }

    /// Parameter count (the LM head is tied, so not counted twice).
    pub fn n_params(&self) -> usize {
        self.params()
            .iter()
            .map(|(_, s)| s.iter().product::<usize>())
            .sum()
    }

    /// Fresh weights as Hugging Face initialises GPT-2: N(0, 0.02) for
    /// embeddings and projections, N(0, 0.02/√(2·n_layer)) for the residual
    /// projections (`c_proj`), zero biases, unit LayerNorm gains. Seeded.
    pub fn init(&self, seed: u64, device: &Device) -> CResult<HashMap<String, Tensor>> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut out = HashMap::new();
        let proj_std = 0.02 / (2.0 * self.n_layer as f64).sqrt();
        for (name, shape) in self.params() {
            let n: usize = shape.iter().product();
            let data: Vec<f32> = if name.ends_with(".bias") {
                vec![0.0; n]
            } else if name.contains("ln_") {
                vec![1.0; n]
            } else {
                let std = if name.ends_with("c_proj.weight") {
                    proj_std
                } else {
                    0.02
                };
                normal(&mut rng, n, std)
            };
            out.insert(name, Tensor::from_vec(data, shape, device)?);
        }
        Ok(out)
    }
}

/// `n` draws from N(0, std²) by Box–Muller (deterministic for a seed).
fn normal(rng: &mut ChaCha8Rng, n: usize, std: f64) -> Vec<f32> {
    use rand::RngExt;
    let mut v = Vec::with_capacity(n);
    while v.len() < n {
        let u1: f64 = rng.random_range(f64::EPSILON..1.0);
        let u2: f64 = rng.random_range(0.0..1.0);
        let r = (-2.0 * u1.ln()).sqrt() * std;
        let t = std::f64::consts::TAU * u2;
        v.push((r * t.cos()) as f32);
        if v.len() < n {
            v.push((r * t.sin()) as f32);
        }
    }
    v
}

/// HF `Conv1D`: `y = x·W + b` with `W` of shape `[in, out]`.
#[derive(Debug, Clone)]
struct Conv1D {
    w: Tensor,
    b: Tensor,
}

impl Conv1D {
    fn forward(&self, x: &Tensor) -> CResult<Tensor> {
        let (b, t, c) = x.dims3()?;
        let y = crate::lm::ops::linear(&x.reshape((b * t, c))?, &self.w, &self.b)?;
        y.reshape((b, t, ()))
    }
}

#[derive(Debug, Clone)]
struct LayerNorm {
    w: Tensor,
    b: Tensor,
    eps: f64,
}

impl LayerNorm {
    fn forward(&self, x: &Tensor) -> CResult<Tensor> {
        crate::nn::ops::layer_norm(x, &self.w, &self.b, self.eps)
    }
}

#[derive(Debug, Clone)]
struct Block {
    ln_1: LayerNorm,
    c_attn: Conv1D,
    attn_proj: Conv1D,
    ln_2: LayerNorm,
    c_fc: Conv1D,
    mlp_proj: Conv1D,
}

/// Keys and values of earlier positions, one pair per block, in buffers
/// that grow by doubling: a decoding step writes its key and value in
/// place instead of copying the whole cache.
#[derive(Debug, Clone, Default)]
pub struct KvCache {
    layers: Vec<Option<LayerCache>>,
}

/// One block's buffers `[B, H, capacity, head_dim]` and the positions used.
#[derive(Debug, Clone)]
struct LayerCache {
    k: Tensor,
    v: Tensor,
    len: usize,
}

impl LayerCache {
    fn new(k: &Tensor, v: &Tensor) -> CResult<LayerCache> {
        let (b, h, t, d) = k.dims4()?;
        let cap = (2 * t).max(64);
        let mut c = LayerCache {
            k: Tensor::zeros((b, h, cap, d), k.dtype(), k.device())?,
            v: Tensor::zeros((b, h, cap, d), v.dtype(), v.device())?,
            len: 0,
        };
        c.append(k, v)?;
        Ok(c)
    }

    /// Append `[B, H, T, D]` keys and values; the cached ones, views
    /// `[B, H, len, D]` of the buffers.
    fn append(&mut self, k: &Tensor, v: &Tensor) -> CResult<(Tensor, Tensor)> {
        let t = k.dim(2)?;
        let cap = self.k.dim(2)?;
        if self.len + t > cap {
            let (b, h, _, d) = self.k.dims4()?;
            let new_cap = (2 * cap).max(self.len + t);
            let grow = |old: &Tensor| -> CResult<Tensor> {
                let buf = Tensor::zeros((b, h, new_cap, d), old.dtype(), old.device())?;
                buf.slice_set(&old.narrow(2, 0, self.len)?.contiguous()?, 2, 0)?;
                Ok(buf)
            };
            self.k = grow(&self.k)?;
            self.v = grow(&self.v)?;
        }
        self.k.slice_set(&k.contiguous()?, 2, self.len)?;
        self.v.slice_set(&v.contiguous()?, 2, self.len)?;
        self.len += t;
        Ok((
            self.k.narrow(2, 0, self.len)?,
            self.v.narrow(2, 0, self.len)?,
        ))
    }
}

impl KvCache {
    /// Positions already cached.
    pub fn len(&self) -> usize {
        self.layers
            .first()
            .and_then(|l| l.as_ref())
            .map(|c| c.len)
            .unwrap_or(0)
    }

    /// Whether nothing is cached yet.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Keep only these batch rows (in this order): finished sequences
    /// leave the batch.
    pub fn keep_rows(&mut self, rows: &[u32]) -> CResult<()> {
        for c in self.layers.iter_mut().flatten() {
            let idx = Tensor::new(rows, c.k.device())?;
            c.k = c.k.index_select(&idx, 0)?;
            c.v = c.v.index_select(&idx, 0)?;
        }
        Ok(())
    }
}

/// A GPT-2 language model.
#[derive(Debug, Clone)]
pub struct Gpt2 {
    /// Its shape.
    pub config: Config,
    wte: Tensor,
    wpe: Tensor,
    blocks: Vec<Block>,
    ln_f: LayerNorm,
}

impl Gpt2 {
    /// Build from named tensors (HF names, `transformer.` prefix optional;
    /// `lm_head.weight`, the causal-mask buffers `attn.bias`/`attn.masked_bias`
    /// are ignored: the head is tied to `wte`).
    pub fn from_tensors(config: Config, tensors: &HashMap<String, Tensor>) -> CResult<Gpt2> {
        let get = |name: &str| -> CResult<Tensor> {
            let t = tensors
                .get(name)
                .or_else(|| tensors.get(&format!("transformer.{name}")))
                .ok_or_else(|| candle_core::Error::Msg(format!("missing tensor `{name}`")))?;
            Ok(t.clone())
        };
        let check = |name: &str, t: &Tensor, shape: &[usize]| -> CResult<()> {
            if t.dims() != shape {
                candle_core::bail!(
                    "tensor `{name}` has shape {:?}, the config needs {:?}",
                    t.dims(),
                    shape
                )
            }
            Ok(())
        };
        for (name, shape) in config.params() {
            check(&name, &get(&name)?, &shape)?;
        }
        let ln = |p: &str| -> CResult<LayerNorm> {
            Ok(LayerNorm {
                w: get(&format!("{p}.weight"))?,
                b: get(&format!("{p}.bias"))?,
                eps: config.layer_norm_epsilon,
            })
        };
        let conv = |p: &str| -> CResult<Conv1D> {
            Ok(Conv1D {
                w: get(&format!("{p}.weight"))?,
                b: get(&format!("{p}.bias"))?,
            })
        };
        let blocks = (0..config.n_layer)
            .map(|l| {
                Ok(Block {
                    ln_1: ln(&format!("h.{l}.ln_1"))?,
                    c_attn: conv(&format!("h.{l}.attn.c_attn"))?,
                    attn_proj: conv(&format!("h.{l}.attn.c_proj"))?,
                    ln_2: ln(&format!("h.{l}.ln_2"))?,
                    c_fc: conv(&format!("h.{l}.mlp.c_fc"))?,
                    mlp_proj: conv(&format!("h.{l}.mlp.c_proj"))?,
                })
            })
            .collect::<CResult<Vec<_>>>()?;
        Ok(Gpt2 {
            wte: get("wte.weight")?,
            wpe: get("wpe.weight")?,
            blocks,
            ln_f: ln("ln_f")?,
            config,
        })
    }

    /// Logits `[B, T, vocab]` for token ids `[B, T]` (u32).
    ///
    /// `positions` `[B, T]` (u32) gives each token's position (left-padded
    /// batches start later); `None` means `cache.len() .. cache.len()+T`.
    /// `attn_bias` `[B, 1, 1, T_total]` (0 or −∞) masks padding keys. With a
    /// cache, the new keys and values are appended to it.
    pub fn forward(
        &self,
        ids: &Tensor,
        positions: Option<&Tensor>,
        attn_bias: Option<&Tensor>,
        cache: Option<&mut KvCache>,
    ) -> CResult<Tensor> {
        self.head(&self.hidden(ids, positions, attn_bias, cache)?)
    }

    /// The token embedding `[vocab, n_embd]`, which is also the LM head.
    pub fn wte(&self) -> &Tensor {
        &self.wte
    }

    /// Logits `[B, T, vocab]` of final hidden states `[B, T, n_embd]` (the
    /// tied LM head). Generation applies it to the last position only.
    pub fn head(&self, x: &Tensor) -> CResult<Tensor> {
        let (b, t, e) = x.dims3()?;
        let logits = crate::lm::ops::matmul_nt(&x.reshape((b * t, e))?, &self.wte)?;
        logits.reshape((b, t, self.config.vocab_size))
    }

    /// Final hidden states `[B, T, n_embd]` (after `ln_f`); arguments as
    /// [`Gpt2::forward`].
    pub fn hidden(
        &self,
        ids: &Tensor,
        positions: Option<&Tensor>,
        attn_bias: Option<&Tensor>,
        mut cache: Option<&mut KvCache>,
    ) -> CResult<Tensor> {
        let (b, t) = ids.dims2()?;
        let past = cache.as_ref().map(|c| c.len()).unwrap_or(0);
        let dev = ids.device();
        let pos = match positions {
            Some(p) => p.clone(),
            None => Tensor::arange(past as u32, (past + t) as u32, dev)?
                .unsqueeze(0)?
                .broadcast_as((b, t))?
                .contiguous()?,
        };
        let e = self.config.n_embd;
        let tok = crate::lm::ops::embedding(&self.wte, &ids.flatten_all()?)?;
        let pe = crate::lm::ops::embedding(&self.wpe, &pos.flatten_all()?)?;
        let mut x = (tok + pe)?.reshape((b, t, e))?;
        // Causal mask over [t, past + t] (query i sees keys ≤ past + i), as
        // a tensor only where padding biases join it; otherwise the fused
        // causal softmax applies it.
        let causal = if t > 1 && attn_bias.is_some() {
            let m = crate::lm::ops::causal_mask(t, past + t, dev)?;
            Some(m.reshape((1, 1, t, past + t))?.to_dtype(x.dtype())?)
        } else {
            None
        };
        if let Some(c) = cache.as_mut() {
            if c.layers.len() != self.blocks.len() {
                c.layers = vec![None; self.blocks.len()];
            }
        }
        for (l, blk) in self.blocks.iter().enumerate() {
            let h = blk.ln_1.forward(&x)?;
            let slot = cache.as_mut().map(|c| &mut c.layers[l]);
            let a = self.attention(blk, &h, causal.as_ref(), attn_bias, slot)?;
            x = (x + a)?;
            let h = blk.ln_2.forward(&x)?;
            let m = blk
                .mlp_proj
                .forward(&crate::lm::ops::gelu_tanh(&blk.c_fc.forward(&h)?)?)?;
            x = (x + m)?;
        }
        self.ln_f.forward(&x)
    }

    fn attention(
        &self,
        blk: &Block,
        h: &Tensor,
        causal: Option<&Tensor>,
        attn_bias: Option<&Tensor>,
        slot: Option<&mut Option<LayerCache>>,
    ) -> CResult<Tensor> {
        let (b, t, e) = h.dims3()?;
        let nh = self.config.n_head;
        let hd = e / nh;
        let qkv = blk.c_attn.forward(h)?;
        let split = |i: usize| -> CResult<Tensor> {
            qkv.narrow(2, i * e, e)?
                .reshape((b, t, nh, hd))?
                .transpose(1, 2)?
                .contiguous()
        };
        let q = split(0)?;
        let (k, v) = (split(1)?, split(2)?);
        let (k, v) = match slot {
            Some(slot) => match slot {
                Some(c) => c.append(&k, &v)?,
                None => {
                    *slot = Some(LayerCache::new(&k, &v)?);
                    (k, v)
                }
            },
            None => (k, v),
        };
        let scale = 1.0 / (hd as f64).sqrt();
        let scores = q.matmul(&k.t()?)?;
        let att = match attn_bias {
            // Scale, causal mask and softmax in one differentiable kernel.
            None => crate::lm::ops::causal_softmax(&scores, scale)?,
            Some(bias) => {
                let mut att = (scores * scale)?;
                if let Some(c) = causal {
                    att = att.broadcast_add(c)?;
                }
                crate::lm::ops::softmax_last_dim(&att.broadcast_add(bias)?)?
            }
        };
        let y = att.matmul(&v)?.transpose(1, 2)?.reshape((b, t, e))?;
        blk.attn_proj.forward(&y)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cache_matches_full_forward() {
        let cfg = Config {
            vocab_size: 50,
            n_positions: 16,
            n_embd: 8,
            n_layer: 2,
            n_head: 2,
            layer_norm_epsilon: 1e-5,
            n_inner: None,
        };
        let dev = Device::Cpu;
        let m = Gpt2::from_tensors(cfg.clone(), &cfg.init(1, &dev).unwrap()).unwrap();
        let ids = Tensor::new(&[[3u32, 7, 9, 1, 4]], &dev).unwrap();
        let full = m.forward(&ids, None, None, None).unwrap();
        let mut cache = KvCache::default();
        let a = m
            .forward(&ids.narrow(1, 0, 3).unwrap(), None, None, Some(&mut cache))
            .unwrap();
        let b = m
            .forward(&ids.narrow(1, 3, 2).unwrap(), None, None, Some(&mut cache))
            .unwrap();
        let inc = Tensor::cat(&[a, b], 1).unwrap();
        let diff = crate::nn::ops::max_abs_diff(&full, &inc).unwrap();
        assert!(diff < 1e-5, "{diff}");
        assert_eq!(
            cfg.n_params(),
            cfg.params()
                .iter()
                .map(|(_, s)| s.iter().product::<usize>())
                .sum::<usize>()
        );
    }
}
