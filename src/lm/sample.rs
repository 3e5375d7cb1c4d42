//! Sampling with a KV cache: greedy, temperature, top-k, top-p (seeded),
//! batched over left-padded prompts; and [`Planner`], the [`Generator`] over a
//! trained model folder.

use std::path::Path;

use candle_core::{Device, Tensor};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::error::{Error, Result};
use crate::lm::api::{FinishReason, Generation, Generator, Sampling};
use crate::lm::gpt2::{Gpt2, KvCache};
use crate::lm::grounding::{Affordance, Grounding, TokenWords};
use crate::lm::model_dir;
use crate::lm::tokenizer::Bpe;
use crate::nn::cerr;

/// Pick the next token from one row of logits.
pub fn pick(logits: &[f32], s: &Sampling, rng: &mut ChaCha8Rng) -> u32 {
    if s.temperature <= 0.0 {
        let mut best = 0;
        for (i, &v) in logits.iter().enumerate() {
            if v > logits[best] {
                best = i;
            }
        }
        return best as u32;
    }
    let mut idx: Vec<usize> = (0..logits.len()).collect();
    idx.sort_unstable_by(|&a, &b| logits[b].total_cmp(&logits[a]).then(a.cmp(&b)));
    if let Some(k) = s.top_k {
        idx.truncate(k.max(1));
    }
    let max = logits[idx[0]];
    let mut probs: Vec<f64> = idx
        .iter()
        .map(|&i| (((logits[i] - max) / s.temperature) as f64).exp())
        .collect();
    let z: f64 = probs.iter().sum();
    probs.iter_mut().for_each(|p| *p /= z);
    if let Some(p) = s.top_p {
        let mut acc = 0.0;
        let mut keep = probs.len();
        for (i, q) in probs.iter().enumerate() {
            acc += q;
            if acc >= p as f64 {
                keep = i + 1;
                break;
            }
        }
        probs.truncate(keep);
        let z: f64 = probs.iter().sum();
        probs.iter_mut().for_each(|p| *p /= z);
    }
    let u: f64 = rng.random_range(0.0..1.0);
    let mut acc = 0.0;
    for (i, q) in probs.iter().enumerate() {
        acc += q;
        if u < acc {
            return idx[i] as u32;
        }
    }
    idx[probs.len() - 1] as u32
}

/// Attention bias of a padding key. Finite on purpose: a padding query sees
/// only padding keys, and an all −∞ row would give NaN values that leak into
/// real rows through zero attention weights (0 · NaN = NaN).
const PAD_BIAS: f32 = -1e9;

/// Complete tokenized prompts together (left-padded, one KV cache).
/// Returns per prompt the new ids (without the end token) and the reason.
/// With `grounding`, each prompt's constraint masks its logits.
pub fn generate_ids(
    model: &Gpt2,
    prompts: &[Vec<u32>],
    eos: &[u32],
    pad: u32,
    s: &Sampling,
    dev: &Device,
    grounding: Option<(&TokenWords, &[Grounding])>,
) -> Result<Vec<(Vec<u32>, FinishReason)>> {
    let b = prompts.len();
    if b == 0 {
        return Ok(vec![]);
    }
    let ctx = model.config.n_positions;
    let l = prompts.iter().map(Vec::len).max().unwrap_or(0);
    if l == 0 {
        return Err(Error::Usage("empty prompt".into()));
    }
    if l >= ctx {
        return Err(Error::Usage(format!(
            "prompt of {l} tokens does not fit the model's context of {ctx}"
        )));
    }
    let mut ids = vec![pad; b * l];
    let mut pos = vec![0u32; b * l];
    let mut keymask: Vec<Vec<f32>> = vec![Vec::new(); b];
    for (r, p) in prompts.iter().enumerate() {
        let off = l - p.len();
        for (i, &t) in p.iter().enumerate() {
            ids[r * l + off + i] = t;
            pos[r * l + off + i] = i as u32;
        }
        keymask[r] = (0..l)
            .map(|i| if i < off { PAD_BIAS } else { 0.0 })
            .collect();
    }
    let padded = prompts.iter().any(|p| p.len() != l);
    let mut next_pos: Vec<u32> = prompts.iter().map(|p| p.len() as u32).collect();
    let mut rngs: Vec<ChaCha8Rng> = (0..b)
        .map(|r| {
            ChaCha8Rng::seed_from_u64(
                s.seed
                    .wrapping_add(r as u64)
                    .wrapping_mul(0x9E37_79B9_7F4A_7C15),
            )
        })
        .collect();
    let mut out: Vec<Vec<u32>> = vec![Vec::new(); b];
    let mut done: Vec<Option<FinishReason>> = vec![None; b];
    let mut cache = KvCache::default();
    // Rows still generating (indices into the prompts), in batch order;
    // a finished row leaves the batch and its cache rows are dropped.
    let mut active: Vec<usize> = (0..b).collect();
    let bias = |km: &[Vec<f32>]| -> candle_core::Result<Tensor> {
        let t = km[0].len();
        let flat: Vec<f32> = km.iter().flatten().copied().collect();
        Tensor::from_vec(flat, (km.len(), 1, 1, t), dev)
    };
    let input = Tensor::from_vec(ids, (b, l), dev).map_err(cerr)?;
    let post = Tensor::from_vec(pos, (b, l), dev).map_err(cerr)?;
    let ab = if padded {
        Some(bias(&keymask).map_err(cerr)?)
    } else {
        None
    };
    // Prefill: the LM head on the last prompt position only.
    let hidden = model
        .hidden(&input, Some(&post), ab.as_ref(), Some(&mut cache))
        .map_err(cerr)?;
    let mut logits = model
        .head(&hidden.narrow(1, l - 1, 1).map_err(cerr)?)
        .map_err(cerr)?;
    let mut texts: Vec<String> = vec![String::new(); b];
    for step in 0..s.max_new_tokens {
        let mut rows: Vec<Vec<f32>> = logits
            .squeeze(1)
            .and_then(|t| t.to_vec2::<f32>())
            .map_err(cerr)?;
        let mut keep: Vec<u32> = Vec::with_capacity(active.len());
        let mut next: Vec<u32> = Vec::with_capacity(active.len());
        for (slot, &r) in active.iter().enumerate() {
            if let Some((words, g)) = grounding {
                g[r].mask(&texts[r], words, &mut rows[slot]);
            }
            let t = pick(&rows[slot], s, &mut rngs[r]);
            if eos.contains(&t) {
                done[r] = Some(FinishReason::Stop);
                continue;
            }
            out[r].push(t);
            if let Some((words, _)) = grounding {
                texts[r].push_str(words.text(t));
            }
            if out[r].len() >= s.max_new_tokens || next_pos[r] as usize + 1 >= ctx {
                done[r] = Some(FinishReason::Length);
                continue;
            }
            keep.push(slot as u32);
            next.push(t);
        }
        if keep.is_empty() || step + 1 == s.max_new_tokens {
            break;
        }
        if keep.len() < active.len() {
            cache.keep_rows(&keep).map_err(cerr)?;
            active = keep.iter().map(|&k| active[k as usize]).collect();
        }
        let input = Tensor::from_vec(next, (active.len(), 1), dev).map_err(cerr)?;
        let p: Vec<u32> = active
            .iter()
            .map(|&r| next_pos[r].min(ctx as u32 - 1))
            .collect();
        let post = Tensor::from_vec(p, (active.len(), 1), dev).map_err(cerr)?;
        for &r in &active {
            next_pos[r] += 1;
        }
        let ab = if padded {
            let km: Vec<Vec<f32>> = active
                .iter()
                .map(|&r| {
                    keymask[r].push(0.0);
                    keymask[r].clone()
                })
                .collect();
            Some(bias(&km).map_err(cerr)?)
        } else {
            None
        };
        logits = model
            .forward(&input, Some(&post), ab.as_ref(), Some(&mut cache))
            .map_err(cerr)?;
    }
    Ok(out
        .into_iter()
        .zip(done)
        .map(|(o, d)| (o, d.unwrap_or(FinishReason::Length)))
        .collect())
}

/// A trained planner folder as a [`Generator`].
pub struct Planner {
    /// The tokenizer.
    pub tok: Bpe,
    /// The model.
    pub model: Gpt2,
    device: Device,
    /// Largest batch generated at once (bigger requests are split).
    pub max_batch: usize,
    /// Every object name of the training data (`objects.json`, when the
    /// folder has one): what grounded decoding knows to be an object.
    pub universe: Vec<String>,
    /// A domain's affordances for grounded decoding, made per prompt table
    /// (the tabletop world's: `world::load_planner`).
    pub affordances: Option<AffordanceFn>,
    /// A domain's canonical order of a prompt's objects list: a prompt in
    /// the standard format ([`crate::cost::prompt_text`]) is rewritten with
    /// its objects in this order before it is encoded, so a model trained on
    /// canonically ordered tables sees every table that way (the tabletop
    /// world's: `world::canonical_table`).
    pub table_order: Option<TableOrderFn>,
    words: std::sync::OnceLock<TokenWords>,
}

/// Builds the affordances of a prompt's table (`None`: not this domain).
pub type AffordanceFn = fn(&[String]) -> Option<std::sync::Arc<dyn Affordance>>;

/// Reorders a prompt's objects list (`None`: not this domain, keep it).
pub type TableOrderFn = fn(&[String]) -> Option<Vec<String>>;

/// The prompt the model is given: `prompt` with its objects list put in
/// `order` when it is in the standard format ([`crate::cost::prompt_text`]),
/// else `prompt` unchanged.
pub fn reorder_prompt(prompt: &str, order: Option<TableOrderFn>) -> String {
    let Some(order) = order else {
        return prompt.to_string();
    };
    let Some((objects, command)) = crate::cost::parse_prompt(prompt) else {
        return prompt.to_string();
    };
    if crate::cost::prompt_text(&objects, &command) != prompt {
        return prompt.to_string();
    }
    match order(&objects) {
        Some(o) => crate::cost::prompt_text(&o, &command),
        None => prompt.to_string(),
    }
}

impl Planner {
    /// Load `config.json`, `model.safetensors`, the tokenizer and (if
    /// present) `objects.json` from `dir`.
    pub fn load(dir: &Path) -> Result<Planner> {
        let device = Device::Cpu;
        let (tok, model) = model_dir::load_model(dir, &device)?;
        let objects = dir.join(OBJECTS_FILE);
        let universe = if objects.exists() {
            crate::io::read_json(&objects)?
        } else {
            Vec::new()
        };
        Ok(Planner {
            tok,
            model,
            device,
            max_batch: 16,
            universe,
            affordances: None,
            table_order: None,
            words: std::sync::OnceLock::new(),
        })
    }

    fn words(&self) -> Result<&TokenWords> {
        if let Some(w) = self.words.get() {
            return Ok(w);
        }
        let w = TokenWords::new(&self.tok)?;
        Ok(self.words.get_or_init(|| w))
    }
}

/// The object vocabulary a run folder keeps for grounded decoding.
pub const OBJECTS_FILE: &str = "objects.json";

impl Generator for Planner {
    fn generate(&self, prompts: &[String], s: &Sampling) -> Result<Vec<Generation>> {
        let mut out = Vec::with_capacity(prompts.len());
        let prompts: Vec<String> = prompts
            .iter()
            .map(|p| reorder_prompt(p, self.table_order))
            .collect();
        for (ci, chunk) in prompts.chunks(self.max_batch.max(1)).enumerate() {
            let ids: Vec<Vec<u32>> = chunk
                .iter()
                .map(|p| self.tok.encode(p))
                .collect::<Result<_>>()?;
            let mut sc = s.clone();
            sc.seed = s.seed.wrapping_add((ci * self.max_batch) as u64);
            let words = if s.grounded {
                Some(self.words()?)
            } else {
                None
            };
            // Each prompt's table constraint.
            let grounding: Option<Vec<Grounding>> = words.map(|words| {
                chunk
                    .iter()
                    .map(|p| {
                        let objects = crate::cost::parse_prompt(p)
                            .map(|(o, _)| o)
                            .unwrap_or_default();
                        let a = self.affordances.and_then(|f| f(&objects));
                        Grounding::new(&objects, &self.universe, words).with_affordance(a)
                    })
                    .collect()
            });
            let gens = generate_ids(
                &self.model,
                &ids,
                &[self.tok.eos, self.tok.sos, self.tok.pad],
                self.tok.pad,
                &sc,
                &self.device,
                words.zip(grounding.as_deref()),
            )?;
            for (p, (g, fin)) in ids.iter().zip(gens) {
                out.push(Generation {
                    text: self.tok.decode(&g)?,
                    prompt_tokens: p.len(),
                    completion_tokens: g.len() + usize::from(fin == FinishReason::Stop),
                    finish_reason: fin,
                });
            }
        }
        Ok(out)
    }

    fn count_tokens(&self, text: &str) -> Result<usize> {
        Ok(self.tok.encode(text)?.len())
    }

    fn context_len(&self) -> usize {
        self.model.config.n_positions
    }
}
