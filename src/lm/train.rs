//! The GPT-2 training loop (nanoGPT-style: one plain config struct, one loop).
//!
//! AdamW (PyTorch's decoupled form; weight decay on 2-D weights only, as
//! Hugging Face's Trainer does), linear warmup then linear decay to zero,
//! gradient accumulation, global-norm clipping, a seeded 98/2 split with
//! validation loss each epoch, checkpoints (model + optimizer state +
//! position) every N steps written atomically, `--resume` that continues the
//! same loss curve, `metrics.csv`, and a stop on a non-finite loss that keeps
//! the last good checkpoint. No dropout: a run is a deterministic function of
//! the data, the config and the seed.

use std::collections::HashMap;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use candle_core::{Device, Tensor, Var};
use serde::{Deserialize, Serialize};

use crate::cost::Dataset;
use crate::error::{Error, Result};
use crate::lm::data::{self, Batch, Example, LossOn};
use crate::lm::gpt2::{Config, Gpt2};
use crate::lm::model_dir;
use crate::lm::parallel::Shards;
use crate::lm::tokenizer::Bpe;
use crate::nn::cerr;

/// Every hyperparameter of a run (saved as `train_config.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainConfig {
    /// Named size (`tiny`, `small`, `medium`) when training from scratch.
    pub size: Option<String>,
    /// Hugging Face GPT-2 folder to fine-tune.
    pub init: Option<PathBuf>,
    /// Overrides of the named size: width, blocks, heads, context.
    pub n_embd: Option<usize>,
    /// Blocks.
    pub n_layer: Option<usize>,
    /// Heads.
    pub n_head: Option<usize>,
    /// Context length of a fresh model.
    pub n_positions: Option<usize>,
    /// Train a BPE on the dataset instead of GPT-2's vocabulary.
    pub train_tokenizer: bool,
    /// Vocabulary size of a trained BPE.
    pub vocab_size: usize,
    /// Epochs.
    pub epochs: usize,
    /// Stop after this many optimizer steps.
    pub max_steps: Option<usize>,
    /// Examples per micro-batch.
    pub batch_size: usize,
    /// Micro-batches per optimizer step.
    pub grad_accum: usize,
    /// Peak learning rate.
    pub lr: f64,
    /// AdamW β₁.
    pub beta1: f64,
    /// AdamW β₂.
    pub beta2: f64,
    /// AdamW ε.
    pub eps: f64,
    /// Decoupled weight decay (2-D weights only).
    pub weight_decay: f64,
    /// Linear warmup as a share of the run's optimizer steps (used unless
    /// `warmup_steps` is given).
    #[serde(default = "default_warmup_ratio")]
    pub warmup_ratio: f64,
    /// Linear warmup steps; overrides `warmup_ratio` when given.
    pub warmup_steps: Option<usize>,
    /// The warmup the schedule uses, resolved by [`train`] once the run's
    /// total is known ([`resolve_warmup`]) and saved; a resumed run keeps
    /// the saved one. Ignored as an input.
    #[serde(default)]
    pub warmup_resolved: Option<usize>,
    /// Global gradient-norm clip (0 = off).
    pub clip: f64,
    /// Longest example in tokens (truncated beyond).
    pub max_len: usize,
    /// Loss on all tokens or on the steps only.
    pub loss: LossOn,
    /// Share of examples held out for validation.
    pub val_frac: f64,
    /// Seed of the split, the epoch order and fresh weights.
    pub seed: u64,
    /// Checkpoint every N optimizer steps (0 = only at the end).
    pub checkpoint_every: usize,
    /// Data-parallel shards per micro-batch (see [`crate::lm::parallel`]);
    /// 0 = one per core, at most one per example. The resolved number is
    /// saved, and a resumed run keeps it (it changes the float sums).
    #[serde(default = "one")]
    pub shards: usize,
}

fn one() -> usize {
    1
}

fn default_warmup_ratio() -> f64 {
    0.1
}

/// Warmup steps of a run of `total` optimizer steps: `steps` when given,
/// else ⌈`ratio` × `total`⌉ (Hugging Face's `warmup_ratio` rounding), at
/// most `total`.
pub fn resolve_warmup(steps: Option<usize>, ratio: f64, total: usize) -> usize {
    steps
        .unwrap_or_else(|| (ratio.clamp(0.0, 1.0) * total as f64).ceil() as usize)
        .min(total)
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            size: None,
            init: None,
            n_embd: None,
            n_layer: None,
            n_head: None,
            n_positions: None,
            train_tokenizer: false,
            vocab_size: 2048,
            epochs: 3,
            max_steps: None,
            batch_size: 8,
            grad_accum: 1,
            lr: 5e-4,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            weight_decay: 0.0,
            warmup_ratio: 0.1,
            warmup_steps: None,
            warmup_resolved: None,
            clip: 1.0,
            max_len: 256,
            loss: LossOn::All,
            val_frac: 0.02,
            seed: 42,
            checkpoint_every: 500,
            shards: 0,
        }
    }
}

/// Learning rate at optimizer step `step` (0-based): linear warmup to `lr`
/// over `warmup` steps, then linear decay to 0 at `total`.
pub fn lr_at(step: usize, lr: f64, warmup: usize, total: usize) -> f64 {
    if step < warmup {
        lr * (step + 1) as f64 / warmup as f64
    } else if total <= warmup {
        lr
    } else {
        lr * (total.saturating_sub(step)) as f64 / (total - warmup) as f64
    }
}

/// AdamW with its state kept by parameter name (so it can be saved).
pub struct AdamW {
    /// Steps taken.
    pub t: usize,
    m: HashMap<String, Tensor>,
    v: HashMap<String, Tensor>,
    beta1: f64,
    beta2: f64,
    eps: f64,
    weight_decay: f64,
}

impl AdamW {
    /// Zero state for these parameters.
    pub fn new(params: &[(String, Var)], cfg: &TrainConfig) -> candle_core::Result<AdamW> {
        let mut m = HashMap::new();
        let mut v = HashMap::new();
        for (n, p) in params {
            m.insert(n.clone(), p.zeros_like()?);
            v.insert(n.clone(), p.zeros_like()?);
        }
        Ok(AdamW {
            t: 0,
            m,
            v,
            beta1: cfg.beta1,
            beta2: cfg.beta2,
            eps: cfg.eps,
            weight_decay: cfg.weight_decay,
        })
    }

    /// One update with learning rate `lr` (PyTorch's `torch.optim.AdamW`).
    pub fn step(
        &mut self,
        params: &[(String, Var)],
        grads: &HashMap<String, Tensor>,
        lr: f64,
    ) -> candle_core::Result<()> {
        self.step_scaled(params, grads, lr, 1.0)
    }

    /// [`AdamW::step`] with every gradient multiplied by `grad_scale` first
    /// (gradient clipping, see [`clip_scale`]). On CPU the moments and the
    /// parameters are updated in place ([`crate::lm::ops::adamw_update`]);
    /// elsewhere with tensor ops.
    pub fn step_scaled(
        &mut self,
        params: &[(String, Var)],
        grads: &HashMap<String, Tensor>,
        lr: f64,
        grad_scale: f64,
    ) -> candle_core::Result<()> {
        self.t += 1;
        let bc1 = 1.0 - self.beta1.powi(self.t as i32);
        let bc2 = 1.0 - self.beta2.powi(self.t as i32);
        for (n, p) in params {
            let Some(g) = grads.get(n) else { continue };
            let decay = if p.rank() >= 2 {
                self.weight_decay
            } else {
                0.0
            };
            if p.device().is_cpu() {
                let h = crate::lm::ops::AdamHyper {
                    beta1: self.beta1,
                    beta2: self.beta2,
                    eps: self.eps,
                    lr,
                    decay,
                    bc1,
                    bc2,
                    grad_scale,
                };
                crate::lm::ops::adamw_update(p.as_tensor(), &self.m[n], &self.v[n], g, &h)?;
                continue;
            }
            let g = (g.detach() * grad_scale)?;
            let g = &g;
            let m = ((&self.m[n] * self.beta1)? + (g * (1.0 - self.beta1))?)?;
            let v = ((&self.v[n] * self.beta2)? + (g.sqr()? * (1.0 - self.beta2))?)?;
            let theta = (p.as_tensor() * (1.0 - lr * decay))?;
            let denom = ((v.sqrt()? / bc2.sqrt())? + self.eps)?;
            let theta = (theta - ((m.clone() / denom)? * (lr / bc1))?)?;
            p.set(&theta)?;
            self.m.insert(n.clone(), m.detach());
            self.v.insert(n.clone(), v.detach());
        }
        Ok(())
    }

    /// State as named tensors (`m.<name>`, `v.<name>`).
    pub fn state(&self) -> HashMap<String, Tensor> {
        let mut out = HashMap::new();
        for (n, t) in &self.m {
            out.insert(format!("m.{n}"), t.clone());
        }
        for (n, t) in &self.v {
            out.insert(format!("v.{n}"), t.clone());
        }
        out
    }

    /// Restore state saved by [`AdamW::state`].
    pub fn load_state(&mut self, st: &HashMap<String, Tensor>, t: usize) -> Result<()> {
        for (n, slot) in self.m.iter_mut() {
            *slot = st
                .get(&format!("m.{n}"))
                .ok_or_else(|| Error::Other(format!("optimizer state lacks m.{n}")))?
                .clone();
        }
        for (n, slot) in self.v.iter_mut() {
            *slot = st
                .get(&format!("v.{n}"))
                .ok_or_else(|| Error::Other(format!("optimizer state lacks v.{n}")))?
                .clone();
        }
        self.t = t;
        Ok(())
    }
}

/// Where a run stands (saved in each checkpoint).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunState {
    /// Optimizer steps done.
    pub step: usize,
    /// Epoch in progress (0-based).
    pub epoch: usize,
    /// Micro-batches of this epoch already consumed.
    pub batch_in_epoch: usize,
    /// Checkpoint folder name (relative to the run folder).
    pub dir: String,
    /// Tokens fed to the model so far (padding included).
    #[serde(default)]
    pub tokens: usize,
}

/// Masked mean cross-entropy of a batch (the LM head and the loss are one
/// op: on CPU the logits never enter the autograd graph, see
/// `ops::head_cross_entropy`).
pub fn batch_loss(model: &Gpt2, b: &Batch, dev: &Device) -> candle_core::Result<Tensor> {
    crate::lm::parallel::summed_loss(model, b, b.n_targets().max(1) as f64, dev)
}

/// Train; returns the final validation loss.
pub fn train(
    ds: &Dataset,
    cfg: &TrainConfig,
    out: &Path,
    resume: bool,
    quiet: bool,
) -> Result<f64> {
    let dev = Device::Cpu;
    if cfg.init.is_none() {
        // a bad shape fails before the run folder is made
        fresh_shape(cfg, cfg.vocab_size.max(1))?;
    }
    std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
    let pointer = out.join("checkpoint.json");
    let mut cfg = cfg.clone();
    let resuming = resume && pointer.exists();
    if resume && !resuming {
        eprintln!(
            "corplex: no checkpoint in {}, starting fresh",
            out.display()
        );
    }
    if !resume && pointer.exists() {
        return Err(Error::Usage(format!(
            "{} already holds a run (checkpoint.json); pass --resume to continue it or choose another --out",
            out.display()
        )));
    }
    // Shards: the saved number on resume, else one per core.
    cfg.shards = resolve_shards(&cfg, out, resume, rayon::current_num_threads())?;
    let shards = Shards::new(cfg.shards).map_err(cerr)?;
    cfg.warmup_resolved = None;
    // Tokenizer and model shape: fixed at the start of a run, reread on resume.
    let (tok, config, mut weights) = if resuming {
        let saved: TrainConfig = crate::io::read_json(&out.join("train_config.json"))?;
        // the resolved warmup is the saved run's
        cfg.warmup_resolved = saved.warmup_resolved;
        if saved != cfg {
            return Err(Error::Usage(format!(
                "--resume with different settings than the run in {} (see its train_config.json)",
                out.display()
            )));
        }
        let tok = Bpe::load(&out.join("tokenizer.json"))?;
        let config: Config = model_dir::load_config(out)?;
        (tok, config, None)
    } else {
        let (tok, config, weights) = fresh_model(ds, &cfg, &dev)?;
        tok.save(&out.join("tokenizer.json"))?;
        model_dir::write_config(&out.join("config.json"), &config)?;
        crate::io::write_json(
            &out.join(crate::lm::sample::OBJECTS_FILE),
            &object_vocabulary(ds),
        )?;
        (tok, config, Some(weights))
    };
    let max_len = cfg.max_len.min(config.n_positions);
    let examples = data::examples(ds, &tok, max_len, cfg.loss)?;
    let (train_idx, val_idx) = data::split(examples.len(), cfg.val_frac, cfg.seed);
    let lens: Vec<usize> = examples.iter().map(|e| e.ids.len()).collect();
    let micro_per_epoch = train_idx.len().div_ceil(cfg.batch_size);
    let steps_per_epoch = micro_per_epoch.div_ceil(cfg.grad_accum.max(1));
    let mut total = steps_per_epoch * cfg.epochs;
    if let Some(m) = cfg.max_steps {
        total = total.min(m);
    }
    let warmup = match cfg.warmup_resolved {
        Some(w) => w,
        None => {
            let w = resolve_warmup(cfg.warmup_steps, cfg.warmup_ratio, total);
            cfg.warmup_resolved = Some(w);
            // a fresh run's config, with its resolved warmup (a resumed
            // run of an older version gets it added)
            crate::io::write_json(&out.join("train_config.json"), &cfg)?;
            w
        }
    };

    // Parameters as Vars, in the config's fixed order.
    let mut state = RunState {
        step: 0,
        epoch: 0,
        batch_in_epoch: 0,
        dir: String::new(),
        tokens: 0,
    };
    let mut opt_state = None;
    if resuming {
        state = crate::io::read_json(&pointer)?;
        let ck = out.join(&state.dir);
        weights =
            Some(candle_core::safetensors::load(ck.join("model.safetensors"), &dev).map_err(cerr)?);
        opt_state = Some(
            candle_core::safetensors::load(ck.join("optimizer.safetensors"), &dev).map_err(cerr)?,
        );
    }
    let weights = weights.expect("weights set");
    let params: Vec<(String, Var)> = config
        .params()
        .into_iter()
        .map(|(n, _)| {
            let t = weights
                .get(&n)
                .ok_or_else(|| Error::Other(format!("checkpoint lacks `{n}`")))?;
            Ok((n, Var::from_tensor(t).map_err(cerr)?))
        })
        .collect::<Result<_>>()?;
    let tensors: HashMap<String, Tensor> = params
        .iter()
        .map(|(n, v)| (n.clone(), v.as_tensor().clone()))
        .collect();
    let model = Gpt2::from_tensors(config.clone(), &tensors).map_err(cerr)?;
    let mut opt = AdamW::new(&params, &cfg).map_err(cerr)?;
    if let Some(st) = &opt_state {
        opt.load_state(st, state.step)?;
    }

    let metrics_path = out.join("metrics.csv");
    let mut metrics = open_metrics(
        &metrics_path,
        if resuming { Some(state.step) } else { None },
    )?;
    if !quiet {
        eprintln!(
            "corplex: {} parameters, vocab {}, {} train / {} validation examples, {} steps ({} warmup)",
            config.n_params(),
            config.vocab_size,
            train_idx.len(),
            val_idx.len(),
            total,
            warmup
        );
    }
    let bar = crate::lm::progress(total as u64, quiet);
    bar.set_position(state.step as u64);
    let started = Instant::now();
    let mut tokens_seen = state.tokens;
    let tokens_at_start = tokens_seen;
    let mut last_val = f64::NAN;
    let mut epoch = state.epoch;
    while state.step < total && epoch < cfg.epochs {
        let batches = data::epoch_batches(&train_idx, &lens, cfg.batch_size, cfg.seed, epoch);
        let mut bi = if epoch == state.epoch {
            state.batch_in_epoch
        } else {
            0
        };
        while bi < batches.len() && state.step < total {
            let group_end = (bi + cfg.grad_accum.max(1)).min(batches.len());
            let n_micro = group_end - bi;
            let mut grads: HashMap<String, Tensor> = HashMap::new();
            let mut loss_sum = 0.0;
            for mb in &batches[bi..group_end] {
                let ex: Vec<&Example> = mb.iter().map(|&i| &examples[i]).collect();
                tokens_seen += ex.len() * data::batch_width(&ex);
                let (lv, g) = shards
                    .loss_and_grads(&model, &params, &ex, tok.pad, 1.0 / n_micro as f64, &dev)
                    .map_err(cerr)?;
                if !lv.is_finite() {
                    bar.abandon();
                    return Err(Error::Other(format!(
                        "non-finite training loss ({lv}) at step {}; stopped. The last good checkpoint is {}",
                        state.step + 1,
                        if state.dir.is_empty() { "none (no checkpoint written yet)".to_string() } else { out.join(&state.dir).display().to_string() }
                    )));
                }
                loss_sum += lv;
                for ((n, _), gt) in params.iter().zip(g) {
                    if let Some(gt) = gt {
                        let acc = match grads.remove(n) {
                            Some(a) => (a + gt).map_err(cerr)?,
                            None => gt,
                        };
                        grads.insert(n.clone(), acc);
                    }
                }
            }
            let scale = if cfg.clip > 0.0 {
                clip_scale(&grads, cfg.clip).map_err(cerr)?
            } else {
                1.0
            };
            let lr = lr_at(state.step, cfg.lr, warmup, total);
            opt.step_scaled(&params, &grads, lr, scale).map_err(cerr)?;
            state.step += 1;
            bi = group_end;
            let train_loss = loss_sum / n_micro as f64;
            let epoch_done = bi >= batches.len();
            let end = state.step >= total;
            let val = if epoch_done || end {
                let v = eval_loss(
                    &model,
                    &shards,
                    &examples,
                    &val_idx,
                    cfg.batch_size,
                    tok.pad,
                    &dev,
                )?;
                last_val = v;
                Some(v)
            } else {
                None
            };
            let secs = started.elapsed().as_secs_f64();
            writeln!(
                metrics,
                "{},{},{:.6},{},{:.3e},{},{:.1}",
                state.step,
                epoch + 1,
                train_loss,
                val.map(|v| format!("{v:.6}")).unwrap_or_default(),
                lr,
                tokens_seen,
                secs
            )
            .and_then(|_| metrics.flush())
            .map_err(|e| Error::io(&metrics_path, e))?;
            bar.set_position(state.step as u64);
            bar.set_message(format!(
                "loss {train_loss:.3}{} · {:.0} tok/s",
                val.map(|v| format!(" val {v:.3}")).unwrap_or_default(),
                (tokens_seen - tokens_at_start) as f64 / secs.max(1e-9)
            ));
            let (next_epoch, next_bi) = if epoch_done {
                (epoch + 1, 0)
            } else {
                (epoch, bi)
            };
            if (cfg.checkpoint_every > 0 && state.step.is_multiple_of(cfg.checkpoint_every))
                || end
                || epoch_done
            {
                state.epoch = next_epoch;
                state.batch_in_epoch = next_bi;
                state.tokens = tokens_seen;
                checkpoint(out, &mut state, &params, &opt)?;
            }
        }
        epoch += 1;
        state.epoch = epoch;
        state.batch_in_epoch = 0;
    }
    bar.finish_and_clear();
    // The final model, loadable by `plan` and by `transformers`.
    let final_w: HashMap<String, Tensor> = params
        .iter()
        .map(|(n, v)| (n.clone(), v.as_tensor().clone()))
        .collect();
    model_dir::write_weights(&out.join("model.safetensors"), &final_w)?;
    if !quiet {
        eprintln!(
            "corplex: {} steps, validation loss {last_val:.4}, {:.0} s; model in {}",
            state.step,
            started.elapsed().as_secs_f64(),
            out.display()
        );
    }
    Ok(last_val)
}

/// Tokenizer, shape and first weights of a new run.
/// Every object name of a dataset (its `objects` list and every table),
/// sorted: what grounded decoding treats as object words.
pub fn object_vocabulary(ds: &Dataset) -> Vec<String> {
    let mut set: std::collections::BTreeSet<String> = ds.objects.iter().cloned().collect();
    for r in &ds.records {
        set.extend(r.objects_on_table.iter().cloned());
    }
    set.into_iter().collect()
}

/// The shard count of a run: `cfg.shards` when set, else the saved one
/// when resuming a run in `out`, else one per thread of a pool of
/// `threads` ([`crate::lm::parallel::auto_shards_for`]). Starts no thread.
pub fn resolve_shards(
    cfg: &TrainConfig,
    out: &Path,
    resume: bool,
    threads: usize,
) -> Result<usize> {
    if cfg.shards > 0 {
        return Ok(cfg.shards);
    }
    let saved = out.join("train_config.json");
    if resume && out.join("checkpoint.json").exists() {
        return Ok(crate::io::read_json::<TrainConfig>(&saved)?.shards);
    }
    Ok(crate::lm::parallel::auto_shards_for(
        planned_params(cfg)?,
        cfg.batch_size,
        threads,
    ))
}

/// The parameter count of the model a fresh run will build, from the
/// settings alone (the vocabulary of a BPE still to be trained taken at its
/// asked size): enough to choose the shard count before any tensor exists.
fn planned_params(cfg: &TrainConfig) -> Result<usize> {
    if let Some(init) = &cfg.init {
        return Ok(model_dir::load_config(init)?.n_params());
    }
    let vocab = if cfg.train_tokenizer {
        cfg.vocab_size
    } else {
        50_260
    };
    Ok(fresh_shape(cfg, vocab)?.n_params())
}

/// The shape of a fresh model: the named size with the overrides, checked
/// (a zero size or heads that do not divide the width are usage errors).
pub fn fresh_shape(cfg: &TrainConfig, vocab: usize) -> Result<Config> {
    let size = cfg.size.as_deref().unwrap_or("tiny");
    let mut c = Config::named(size, vocab)
        .ok_or_else(|| Error::Usage(format!("unknown --size `{size}` (tiny, small, medium)")))?;
    c.n_embd = cfg.n_embd.unwrap_or(c.n_embd);
    c.n_layer = cfg.n_layer.unwrap_or(c.n_layer);
    c.n_head = cfg.n_head.unwrap_or(c.n_head);
    c.n_positions = cfg.n_positions.unwrap_or(c.n_positions);
    if let Some((field, why)) = c.problem() {
        return Err(Error::Usage(format!("--{} {why}", field.replace('_', "-"))));
    }
    Ok(c)
}

fn fresh_model(
    ds: &Dataset,
    cfg: &TrainConfig,
    dev: &Device,
) -> Result<(Bpe, Config, HashMap<String, Tensor>)> {
    if let Some(init) = &cfg.init {
        let (tok, mut config, mut w) = model_dir::load_hf(init, dev)?;
        // Add rows for the special tokens when the checkpoint lacks them.
        if tok.vocab_size() > config.vocab_size {
            let extra = tok.vocab_size() - config.vocab_size;
            let wte = w
                .get("wte.weight")
                .or_else(|| w.get("transformer.wte.weight"))
                .ok_or_else(|| Error::Other(format!("{}: no wte.weight", init.display())))?
                .clone();
            let mut c2 = config.clone();
            c2.vocab_size = extra;
            let fresh = c2
                .init(cfg.seed, dev)
                .map_err(cerr)?
                .remove("wte.weight")
                .expect("wte");
            let wte = Tensor::cat(&[&wte, &fresh], 0).map_err(cerr)?;
            w.retain(|k, _| k != "transformer.wte.weight");
            w.insert("wte.weight".into(), wte);
            config.vocab_size = tok.vocab_size();
        }
        let w = w
            .into_iter()
            .map(|(k, v)| (k.strip_prefix("transformer.").unwrap_or(&k).to_string(), v))
            .collect();
        return Ok((tok, config, w));
    }
    let tok = if cfg.train_tokenizer {
        Bpe::train(data::texts(ds).into_iter(), cfg.vocab_size)?
    } else {
        Bpe::gpt2()?
    };
    let config = fresh_shape(cfg, tok.vocab_size())?;
    let w = config.init(cfg.seed, dev).map_err(cerr)?;
    Ok((tok, config, w))
}

/// Gradient clipping by global L2 norm: the factor (≤ 1) that brings the
/// norm to at most `max`; pass it to [`AdamW::step_scaled`] (the gradients
/// are not rewritten).
pub fn clip_scale(grads: &HashMap<String, Tensor>, max: f64) -> candle_core::Result<f64> {
    // summed in name order, so the norm does not depend on hash order
    let mut names: Vec<&String> = grads.keys().collect();
    names.sort();
    let mut sq = 0f64;
    for n in names {
        sq += crate::lm::ops::sum_squares(&grads[n])?;
    }
    let norm = sq.sqrt();
    Ok(if norm > max { max / (norm + 1e-6) } else { 1.0 })
}

/// Mean validation loss (token-weighted).
fn eval_loss(
    model: &Gpt2,
    shards: &Shards,
    examples: &[Example],
    idx: &[usize],
    bs: usize,
    pad: u32,
    dev: &Device,
) -> Result<f64> {
    if idx.is_empty() {
        return Ok(f64::NAN);
    }
    let (mut sum, mut n) = (0.0, 0usize);
    for chunk in idx.chunks(bs.max(1)) {
        let ex: Vec<&Example> = chunk.iter().map(|&i| &examples[i]).collect();
        let (l, k) = shards.loss_sum(model, &ex, pad, dev).map_err(cerr)?;
        sum += l;
        n += k;
    }
    Ok(sum / n.max(1) as f64)
}

/// Write `ckpt-<step>/` (model + optimizer), then point `checkpoint.json` at
/// it, then remove the previous one. A crash at any point leaves the old
/// pointer and its folder intact.
fn checkpoint(
    out: &Path,
    state: &mut RunState,
    params: &[(String, Var)],
    opt: &AdamW,
) -> Result<()> {
    let name = format!("ckpt-{:07}", state.step);
    let tmp = out.join(format!(".{name}.tmp"));
    let _ = std::fs::remove_dir_all(&tmp);
    std::fs::create_dir_all(&tmp).map_err(|e| Error::io(&tmp, e))?;
    let w: HashMap<String, Tensor> = params
        .iter()
        .map(|(n, v)| (n.clone(), v.as_tensor().clone()))
        .collect();
    model_dir::write_weights(&tmp.join("model.safetensors"), &w)?;
    model_dir::write_weights(&tmp.join("optimizer.safetensors"), &opt.state())?;
    let dest = out.join(&name);
    let _ = std::fs::remove_dir_all(&dest);
    std::fs::rename(&tmp, &dest).map_err(|e| Error::io(&dest, e))?;
    let previous = std::mem::replace(&mut state.dir, name);
    crate::io::write_json(&out.join("checkpoint.json"), state)?;
    if !previous.is_empty() && previous != state.dir {
        let _ = std::fs::remove_dir_all(out.join(previous));
    }
    Ok(())
}

const METRICS_HEADER: &str = "step,epoch,train_loss,val_loss,lr,tokens,seconds";

/// Open `metrics.csv` for appending; on resume keep only the rows up to the
/// checkpoint's step so the curve continues without repeats.
fn open_metrics(path: &Path, keep_upto: Option<usize>) -> Result<std::fs::File> {
    let mut body = String::from(METRICS_HEADER);
    body.push('\n');
    if let Some(k) = keep_upto {
        if let Ok(old) = std::fs::read_to_string(path) {
            for line in old.lines().skip(1) {
                let step: Option<usize> = line.split(',').next().and_then(|s| s.parse().ok());
                if step.is_some_and(|s| s <= k) {
                    body.push_str(line);
                    body.push('\n');
                }
            }
        }
    }
    crate::io::write_atomic(path, body.as_bytes())?;
    std::fs::OpenOptions::new()
        .append(true)
        .open(path)
        .map_err(|e| Error::io(path, e))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schedule_warms_up_and_decays() {
        assert!((lr_at(0, 1.0, 10, 100) - 0.1).abs() < 1e-12);
        assert!((lr_at(9, 1.0, 10, 100) - 1.0).abs() < 1e-12);
        assert!((lr_at(55, 1.0, 10, 100) - 0.5).abs() < 1e-12);
        assert_eq!(lr_at(100, 1.0, 10, 100), 0.0);
    }
}
