//! Fine-tuning the `accurate` tagger and parser (`corplex syntax train
//! accurate`): the MiniLM encoder and fresh heads trained together with
//! AdamW (decoupled weight decay on 2-D weights, separate encoder and head
//! learning rates, linear warmup then linear decay to zero, gradient-norm
//! clipping), seeded shuffles and dropout masks, dev scoring after every
//! epoch with the best epoch kept, and a checkpoint every
//! `checkpoint_every` steps so a crash loses at most that many steps
//! (`--resume` continues from it exactly: the batches of an epoch and the
//! dropout masks of a step are functions of the seed).
//!
//! The loss is the sum of four mean negative log-likelihoods: UPOS, XPOS,
//! the head of each word (softmax over the root and the sentence's words)
//! and its label given the gold head. Words without an XPOS (`_`, as in
//! UD English-Atis) add nothing to the XPOS loss: the XPOS head learns from
//! EWT alone.

use std::collections::{BTreeSet, HashMap};
use std::path::{Path, PathBuf};
use std::time::Instant;

use candle_core::{DType, Device, Tensor, Var};
use rand::seq::SliceRandom;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::load::{check_tensors, read_weights, save_f16, save_raw, tokenizer};
use super::model::{
    self, AccurateConfig, Biaffine, Decoder, Dropout, EncoderShape, Pooling, TrainSettings,
    WordShape,
};
use super::Accurate;
use crate::error::{Error, Location, Result};
use crate::syntax::conllu::{self, Sentence};

/// What `corplex syntax train accurate` trains on and how.
#[derive(Debug, Clone)]
pub struct AccurateTrainConfig {
    /// Training CoNLL-U files.
    pub train: Vec<PathBuf>,
    /// Development CoNLL-U files (scored together after every epoch).
    pub dev: Vec<PathBuf>,
    /// The pretrained encoder folder (Hugging Face layout).
    pub encoder: PathBuf,
    /// Output folder.
    pub out: PathBuf,
    /// Epochs.
    pub epochs: usize,
    /// Seed.
    pub seed: u64,
    /// Use only this many training sentences (a seeded sample).
    pub max_sentences: Option<usize>,
    /// Use only this many dev sentences (the first ones).
    pub max_dev_sentences: Option<usize>,
    /// Sentences per step.
    pub batch_size: usize,
    /// Training sentences with more WordPiece pieces are left out (memory).
    pub max_pieces: usize,
    /// Encoder peak learning rate.
    pub lr_encoder: f64,
    /// Heads peak learning rate.
    pub lr_heads: f64,
    /// Arc MLP width.
    pub arc_dim: usize,
    /// Label MLP width.
    pub label_dim: usize,
    /// Dropout.
    pub dropout: f32,
    /// Piece pooling.
    pub pooling: Pooling,
    /// Learn a vector per word shape ([`model::word_shapes`]), added here.
    pub word_shape: WordShape,
    /// How the model's arc scores become trees (dev scores included).
    pub decoder: Decoder,
    /// Record the training words' (UPOS, XPOS) pairs
    /// ([`AccurateConfig::tag_pairs`]; dev scores use them too).
    pub tag_pairs: bool,
    /// Steps between checkpoints.
    pub checkpoint_every: usize,
    /// Continue from `OUT/checkpoint/`.
    pub resume: bool,
    /// Train on the first CUDA GPU (a `cuda` build).
    pub cuda: bool,
    /// Start from this accurate model folder's weights (its shape and label
    /// sets must be the ones this run's settings and data give) instead of
    /// the encoder's weights and fresh heads.
    pub init: Option<PathBuf>,
    /// Stop after this many steps (throughput measurements); the model is
    /// still scored and saved.
    pub max_steps: Option<usize>,
}

/// One sentence, ready for batching.
struct Example {
    pieces: Vec<Vec<u32>>,
    /// [`model::word_shapes`] of the words.
    shapes: Vec<u32>,
    upos: Vec<u32>,
    /// `u32::MAX` where the treebank has no XPOS.
    xpos: Vec<u32>,
    /// 0 = root, else the 1-based head.
    heads: Vec<u32>,
    labels: Vec<u32>,
}

/// Dev scores after an epoch (percent, punctuation included).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct EpochScores {
    /// 1-based epoch.
    pub epoch: usize,
    /// Mean training loss of the epoch.
    pub loss: f64,
    /// Dev UPOS.
    pub upos: f64,
    /// Dev XPOS (over words that have one).
    pub xpos: f64,
    /// Dev UAS.
    pub uas: f64,
    /// Dev LAS (universal part of the label).
    pub las: f64,
    /// Training sentences per second (forward and backward).
    pub sentences_per_sec: f64,
    /// Training sentences per CPU-second of this process (all threads;
    /// the machine-independent rate when the cores are shared).
    pub sentences_per_cpu_sec: f64,
}

/// CPU seconds this process has used (user + system, all threads).
fn cpu_seconds() -> f64 {
    // SAFETY: getrusage writes into the struct it is given.
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    if unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut u) } != 0 {
        return 0.0;
    }
    let t = |v: libc::timeval| v.tv_sec as f64 + v.tv_usec as f64 * 1e-6;
    t(u.ru_utime) + t(u.ru_stime)
}

/// Where training stands, saved with the checkpoint.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
struct State {
    /// Epoch being trained (0-based).
    epoch: usize,
    /// Batches of that epoch already done.
    batch: usize,
    /// Optimizer steps done.
    step: usize,
    /// Sum of the epoch's losses so far.
    loss_sum: f64,
    /// Best dev score so far (UPOS + LAS) and its epoch.
    best: Option<(f64, usize)>,
    /// Scores of finished epochs.
    history: Vec<EpochScores>,
}

fn read_all(paths: &[PathBuf]) -> Result<Vec<Sentence>> {
    let mut out = Vec::new();
    for p in paths {
        out.extend(conllu::read_file(p)?);
    }
    Ok(out)
}

/// Sorted distinct values (deterministic ids).
fn vocab<'a>(it: impl Iterator<Item = &'a str>) -> Vec<String> {
    it.filter(|s| *s != "_")
        .collect::<BTreeSet<_>>()
        .into_iter()
        .map(str::to_string)
        .collect()
}

fn index(v: &[String]) -> HashMap<&str, u32> {
    v.iter()
        .enumerate()
        .map(|(i, s)| (s.as_str(), i as u32))
        .collect()
}

/// The device for `cuda`.
fn device(cuda: bool) -> Result<Device> {
    if !cuda {
        return Ok(Device::Cpu);
    }
    #[cfg(feature = "cuda")]
    {
        Device::new_cuda(0).map_err(crate::nn::cerr)
    }
    #[cfg(not(feature = "cuda"))]
    Err(Error::Usage(
        "--cuda: this build has no `cuda` feature".into(),
    ))
}

/// Batches of an epoch: a seeded shuffle, then groups of 50 batches sorted
/// by length (less padding) and cut into batches, the batches shuffled.
fn epoch_batches(ex: &[Example], batch: usize, seed: u64, epoch: usize) -> Vec<Vec<usize>> {
    let mut rng =
        ChaCha8Rng::seed_from_u64(seed.wrapping_mul(1_000_003).wrapping_add(epoch as u64));
    let mut idx: Vec<usize> = (0..ex.len()).collect();
    idx.shuffle(&mut rng);
    let len = |i: usize| ex[i].pieces.iter().map(Vec::len).sum::<usize>();
    let mut out = Vec::new();
    for group in idx.chunks(batch * 50) {
        let mut g = group.to_vec();
        g.sort_by_key(|&i| (len(i), i));
        out.extend(g.chunks(batch).map(<[usize]>::to_vec));
    }
    out.shuffle(&mut rng);
    out
}

/// The parameters being trained, with AdamW moments.
struct Params {
    names: Vec<String>,
    vars: Vec<Var>,
    m: Vec<Tensor>,
    v: Vec<Tensor>,
}

impl Params {
    fn tensors(&self) -> HashMap<String, Tensor> {
        self.names
            .iter()
            .zip(&self.vars)
            .map(|(n, v)| (n.clone(), v.as_tensor().detach()))
            .collect()
    }
}

/// The weights of the accurate model in `dir` as f32, for `--init`: its
/// config must have this run's encoder shape, head widths, pooling and
/// label sets (the network is the same, only its starting point differs).
/// A model without shape vectors may start a `--word-shape` run: they
/// start at zero, so the network starts from that model's outputs.
fn init_weights(dir: &Path, config: &AccurateConfig) -> Result<HashMap<String, Tensor>> {
    let cp = dir.join("config.json");
    let c = super::load::read_config(&cp)?;
    let field = |f: &str, what: &str| {
        Error::input(
            Location::file(&cp).with_field(Some(f)),
            format!("--init: {what} differs from this run's (same training data, --arc-dim, --label-dim and --pooling expected)"),
        )
    };
    if c.encoder != config.encoder {
        return Err(field("encoder", "the encoder shape"));
    }
    for (f, a, b) in [
        ("upos", &c.upos, &config.upos),
        ("xpos", &c.xpos, &config.xpos),
        ("labels", &c.labels, &config.labels),
    ] {
        if a != b {
            return Err(field(f, "the tag or label set"));
        }
    }
    if (c.arc_dim, c.label_dim, c.pooling) != (config.arc_dim, config.label_dim, config.pooling) {
        return Err(field("arc_dim", "the head widths or pooling"));
    }
    if !c.word_shape.is_none() && c.word_shape != config.word_shape {
        return Err(field(
            "word_shape",
            "the word-shape vectors' place differs from this run's (--word-shape)",
        ));
    }
    let mut w = read_weights(&dir.join("model.safetensors"), &c)?;
    if c.word_shape.is_none() && !config.word_shape.is_none() {
        let h = config.encoder.hidden_size;
        let zero =
            Tensor::zeros((model::SHAPES, h), DType::F32, &Device::Cpu).map_err(crate::nn::cerr)?;
        w.insert("heads.shape.weight".to_string(), zero);
    }
    Ok(w)
}

/// Fine-tune and save the best epoch into `out` (config.json,
/// model.safetensors in f16; the config names the encoder's tokenizer).
pub fn train(a: &AccurateTrainConfig) -> Result<Vec<EpochScores>> {
    if a.epochs == 0 || a.batch_size == 0 || a.checkpoint_every == 0 {
        return Err(Error::Usage(
            "--epochs, --batch-size and --checkpoint-every must be at least 1".into(),
        ));
    }
    if a.train.is_empty() || a.dev.is_empty() {
        return Err(Error::Usage("give --train and --dev CoNLL-U files".into()));
    }
    let dev_device = device(a.cuda)?;
    // the encoder
    let ecp = a.encoder.join("config.json");
    if !ecp.is_file() {
        return Err(Error::input(
            Location::file(&ecp),
            "missing: expected the encoder's Hugging Face config.json",
        ));
    }
    let bert: crate::nn::bert::BertConfig = crate::io::read_json(&ecp)?;
    if let Some((f, why)) = bert.problem() {
        return Err(Error::input(
            Location::file(&ecp).with_field(Some(f)),
            format!("not a usable BERT config: {f} {why}"),
        ));
    }
    let tok_path = a.encoder.join("tokenizer.json");
    let (tok, special) = tokenizer(&tok_path)?;
    let train_s = read_all(&a.train)?;
    let mut dev_s = read_all(&a.dev)?;
    if let Some(n) = a.max_dev_sentences {
        dev_s.truncate(n);
    }
    let config = AccurateConfig {
        format: model::FORMAT.to_string(),
        encoder: EncoderShape::of(&bert),
        arc_dim: a.arc_dim,
        label_dim: a.label_dim,
        dropout: a.dropout,
        pooling: a.pooling,
        upos: vocab(
            train_s
                .iter()
                .flat_map(|s| s.words.iter().map(|w| w.upos.as_str())),
        ),
        xpos: vocab(
            train_s
                .iter()
                .flat_map(|s| s.words.iter().map(|w| w.xpos.as_str())),
        ),
        labels: vocab(train_s.iter().flat_map(|s| {
            s.words.iter().map(|w| {
                if w.head == 0 {
                    "root"
                } else {
                    w.deprel.as_str()
                }
            })
        })),
        train: TrainSettings {
            epochs: a.epochs,
            seed: a.seed,
            batch_size: a.batch_size,
            lr_encoder: a.lr_encoder,
            lr_heads: a.lr_heads,
            warmup: 0.1,
            weight_decay: 0.01,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            clip: 5.0,
            sentences: 0,
            train: a.train.iter().map(|p| p.display().to_string()).collect(),
            dev: a.dev.iter().map(|p| p.display().to_string()).collect(),
            init: a.init.as_ref().map(|p| p.display().to_string()),
        },
        tokenizer: Some(relative_to(&a.out, &tok_path)?),
        word_shape: a.word_shape,
        decoder: a.decoder,
        tag_pairs: Vec::new(),
        fast_guide: Default::default(),
    };
    let mut config = config;
    if a.tag_pairs {
        config.tag_pairs = model::tag_pairs(
            train_s
                .iter()
                .flat_map(|s| s.words.iter().map(|w| (w.upos.as_str(), w.xpos.as_str()))),
            &config.upos,
            &config.xpos,
        );
    }
    if config.xpos.is_empty() || config.labels.is_empty() {
        return Err(Error::Usage(
            "the training files have no XPOS or no relations".into(),
        ));
    }
    let shapes = model::tensor_shapes(&config);
    // the starting point: an accurate model's weights (`--init`), else the
    // encoder's weights under `bert.` and fresh heads
    let mut weights = match &a.init {
        Some(dir) => init_weights(dir, &config)?,
        None => {
            let ewp = a.encoder.join("model.safetensors");
            if !ewp.is_file() {
                return Err(Error::input(
                    Location::file(&ewp),
                    "missing: expected the encoder's weights",
                ));
            }
            let raw = crate::nn::weights::load_f32(&ewp, &Device::Cpu)?;
            let mut w: HashMap<String, Tensor> = HashMap::new();
            for (name, _) in shapes.iter().filter(|(n, _)| n.starts_with("bert.")) {
                let bare = &name["bert.".len()..];
                if let Some(t) = raw.get(name).or_else(|| raw.get(bare)) {
                    w.insert(name.clone(), t.clone());
                }
            }
            w.extend(model::init_heads(&config, a.seed, &Device::Cpu).map_err(crate::nn::cerr)?);
            check_tensors(&ewp, &config, &w, DType::F32)?;
            w
        }
    };

    // examples
    let net0 = Biaffine::from_tensors(config.clone(), &weights).map_err(crate::nn::cerr)?;
    let helper = Accurate::new(net0, tok.clone(), special, Device::Cpu);
    let max = helper.max_pieces().min(a.max_pieces);
    let (ui, xi, li) = (
        index(&config.upos),
        index(&config.xpos),
        index(&config.labels),
    );
    let mut examples = Vec::new();
    let mut too_long = 0usize;
    for s in &train_s {
        let words: Vec<&str> = s.words.iter().map(|w| w.form.as_str()).collect();
        let pieces = helper.pieces(&words)?;
        if pieces.iter().map(Vec::len).sum::<usize>() > max {
            too_long += 1;
            continue;
        }
        examples.push(Example {
            pieces,
            shapes: model::word_shapes(&words),
            upos: s.words.iter().map(|w| ui[w.upos.as_str()]).collect(),
            xpos: s
                .words
                .iter()
                .map(|w| xi.get(w.xpos.as_str()).copied().unwrap_or(u32::MAX))
                .collect(),
            heads: s.words.iter().map(|w| w.head as u32).collect(),
            labels: s
                .words
                .iter()
                .map(|w| {
                    li[if w.head == 0 {
                        "root"
                    } else {
                        w.deprel.as_str()
                    }]
                })
                .collect(),
        });
    }
    if let Some(n) = a.max_sentences {
        let mut rng = ChaCha8Rng::seed_from_u64(a.seed ^ 0x5eed);
        examples.shuffle(&mut rng);
        examples.truncate(n);
    }
    config.train.sentences = examples.len();
    eprintln!(
        "corplex: {} training sentences ({too_long} over {max} pieces left out), {} dev; {} UPOS, {} XPOS, {} labels",
        examples.len(),
        dev_s.len(),
        config.upos.len(),
        config.xpos.len(),
        config.labels.len()
    );
    if examples.is_empty() {
        return Err(Error::Usage("no training sentences".into()));
    }

    std::fs::create_dir_all(&a.out).map_err(|e| Error::io(&a.out, e))?;
    let ck_dir = a.out.join("checkpoint");
    let mut state = State {
        epoch: 0,
        batch: 0,
        step: 0,
        loss_sum: 0.0,
        best: None,
        history: Vec::new(),
    };
    let mut names: Vec<String> = shapes.iter().map(|(n, _)| n.clone()).collect();
    names.sort();
    let mut m_init: HashMap<String, Tensor> = HashMap::new();
    let mut v_init: HashMap<String, Tensor> = HashMap::new();
    if a.resume {
        let sp = ck_dir.join("state.json");
        state = crate::io::read_json(&sp)?;
        let cp = ck_dir.join("checkpoint.safetensors");
        let t = candle_core::safetensors::load(&cp, &Device::Cpu).map_err(|e| {
            Error::input(Location::file(&cp), format!("not a safetensors file: {e}"))
        })?;
        for n in &names {
            let get = |k: String| {
                t.get(&k).cloned().ok_or_else(|| {
                    Error::input(Location::file(&cp), format!("tensor `{k}` missing"))
                })
            };
            weights.insert(n.clone(), get(format!("param/{n}"))?);
            m_init.insert(n.clone(), get(format!("m/{n}"))?);
            v_init.insert(n.clone(), get(format!("v/{n}"))?);
        }
        check_tensors(&cp, &config, &weights, DType::F32)?;
        eprintln!(
            "corplex: resuming at epoch {} batch {} (step {})",
            state.epoch + 1,
            state.batch,
            state.step
        );
    }
    let cerr = crate::nn::cerr;
    let mut p = Params {
        names: names.clone(),
        vars: Vec::new(),
        m: Vec::new(),
        v: Vec::new(),
    };
    for n in &names {
        let t = weights[n].to_device(&dev_device).map_err(cerr)?;
        p.m.push(match m_init.remove(n) {
            Some(m) => m.to_device(&dev_device).map_err(cerr)?,
            None => t.zeros_like().map_err(cerr)?,
        });
        p.v.push(match v_init.remove(n) {
            Some(v) => v.to_device(&dev_device).map_err(cerr)?,
            None => t.zeros_like().map_err(cerr)?,
        });
        p.vars.push(Var::from_tensor(&t).map_err(cerr)?);
    }
    drop(weights);

    let steps_per_epoch = examples.len().div_ceil(a.batch_size);
    let total = a
        .max_steps
        .unwrap_or(usize::MAX)
        .min(steps_per_epoch * a.epochs);
    let warm = ((total as f64 * config.train.warmup) as usize).max(1);
    let [cls, sep, pad, _] = special;
    let ts = &config.train;
    let t_run = Instant::now();
    while state.epoch < a.epochs && state.step < total {
        let batches = epoch_batches(&examples, a.batch_size, a.seed, state.epoch);
        let t_epoch = Instant::now();
        let cpu0 = cpu_seconds();
        let mut sents_done = 0usize;
        for (bi, ids) in batches.iter().enumerate().skip(state.batch) {
            if state.step >= total {
                break;
            }
            let exs: Vec<&Example> = ids.iter().map(|&i| &examples[i]).collect();
            let net = Biaffine::from_tensors(
                config.clone(),
                &p.names
                    .iter()
                    .cloned()
                    .zip(p.vars.iter().map(|v| v.as_tensor().clone()))
                    .collect(),
            )
            .map_err(cerr)?;
            let loss = step_loss(&net, &exs, [cls, sep, pad], a.seed, state.step, &dev_device)
                .map_err(cerr)?;
            let lv = loss.to_scalar::<f32>().map_err(cerr)? as f64;
            let grads = loss.backward().map_err(cerr)?;
            // schedule
            let s = state.step + 1;
            let f = if s <= warm {
                s as f64 / warm as f64
            } else {
                ((total - s) as f64 / (total - warm).max(1) as f64).max(0.0)
            };
            // clipping
            let mut sq = 0f64;
            for v in &p.vars {
                if let Some(g) = grads.get(v.as_tensor()) {
                    sq += g
                        .sqr()
                        .and_then(|x| x.sum_all())
                        .and_then(|x| x.to_scalar::<f32>())
                        .map_err(cerr)? as f64;
                }
            }
            let norm = sq.sqrt();
            let scale = if norm > ts.clip { ts.clip / norm } else { 1.0 };
            let (bc1, bc2) = (1.0 - ts.beta1.powi(s as i32), 1.0 - ts.beta2.powi(s as i32));
            for k in 0..p.vars.len() {
                let Some(g) = grads.get(p.vars[k].as_tensor()) else {
                    continue;
                };
                let name = &p.names[k];
                let lr = f * if name.starts_with("bert.") {
                    ts.lr_encoder
                } else {
                    ts.lr_heads
                };
                let decay = if p.vars[k].as_tensor().rank() >= 2 {
                    ts.weight_decay
                } else {
                    0.0
                };
                let upd = (|| -> candle_core::Result<()> {
                    let g = (g * scale)?;
                    let m = ((&p.m[k] * ts.beta1)? + (&g * (1.0 - ts.beta1))?)?;
                    let v = ((&p.v[k] * ts.beta2)? + (g.sqr()? * (1.0 - ts.beta2))?)?;
                    let denom = ((&v / bc2)?.sqrt()? + ts.eps)?;
                    let stepv = ((&m / bc1)? / denom)?;
                    let w = p.vars[k].as_tensor();
                    let new = ((w * (1.0 - lr * decay))? - (stepv * lr)?)?;
                    p.vars[k].set(&new.detach())?;
                    p.m[k] = m.detach();
                    p.v[k] = v.detach();
                    Ok(())
                })();
                upd.map_err(cerr)?;
            }
            state.step = s;
            state.batch = bi + 1;
            state.loss_sum += lv;
            sents_done += exs.len();
            if s.is_multiple_of(20) || s == 1 {
                let el = t_epoch.elapsed().as_secs_f64();
                eprintln!(
                    "step {s:>6}/{total}  epoch {}  loss {lv:.4}  lr× {f:.3}  {:.2} sentences/s",
                    state.epoch + 1,
                    sents_done as f64 / el
                );
            }
            if s.is_multiple_of(a.checkpoint_every) {
                checkpoint(&ck_dir, &p, &state)?;
            }
        }
        let secs = t_epoch.elapsed().as_secs_f64();
        let cpu = cpu_seconds() - cpu0;
        let done_batches = state.batch;
        // score the epoch on dev
        let net = Biaffine::from_tensors(config.clone(), &p.tensors()).map_err(cerr)?;
        let acc = Accurate::new(net, tok.clone(), special, dev_device.clone());
        let (upos, xpos, uas, las) = dev_scores(&acc, &dev_s)?;
        let sc = EpochScores {
            epoch: state.epoch + 1,
            loss: state.loss_sum / done_batches.max(1) as f64,
            upos,
            xpos,
            uas,
            las,
            sentences_per_sec: sents_done as f64 / secs.max(1e-9),
            sentences_per_cpu_sec: sents_done as f64 / cpu.max(1e-9),
        };
        eprintln!(
            "epoch {:>2}  loss {:.4}  dev UPOS {:.2}  XPOS {:.2}  UAS {:.2}  LAS {:.2}  ({:.0}s; training {:.2} sentences/s, {:.2} per CPU-second)",
            sc.epoch, sc.loss, sc.upos, sc.xpos, sc.uas, sc.las, secs, sc.sentences_per_sec, sc.sentences_per_cpu_sec
        );
        let score = upos + las;
        if state.best.is_none_or(|(b, _)| score > b) {
            state.best = Some((score, sc.epoch));
            save_model(&a.out, &config, &p.tensors())?;
            eprintln!("corplex: saved {} (epoch {})", a.out.display(), sc.epoch);
        }
        state.history.push(sc);
        state.epoch += 1;
        state.batch = 0;
        state.loss_sum = 0.0;
        checkpoint(&ck_dir, &p, &state)?;
    }
    eprintln!("corplex: trained in {:.0}s", t_run.elapsed().as_secs_f64());
    Ok(state.history)
}

/// Share of training sentences shown caseless in each step (`word_shape`
/// models).
const CASELESS_SHARE: f64 = 0.15;

/// The loss of one batch (dropout masks and caseless sentences from the
/// seed and the step).
fn step_loss(
    net: &Biaffine,
    exs: &[&Example],
    [cls, sep, pad]: [u32; 3],
    seed: u64,
    step: usize,
    dev: &Device,
) -> candle_core::Result<Tensor> {
    let pieces: Vec<&[Vec<u32>]> = exs.iter().map(|e| e.pieces.as_slice()).collect();
    // a seeded share of the sentences is shown caseless (shape 1 on every
    // word), as command-form text is: the shape vectors then never teach
    // that a lowercase word is no proper noun
    let caseless: Vec<Vec<u32>> = if net.config.word_shape.is_none() {
        Vec::new()
    } else {
        let mut rng =
            ChaCha8Rng::seed_from_u64(seed.wrapping_mul(0x5ca1_ab1e).wrapping_add(step as u64));
        exs.iter()
            .map(|e| {
                if rng.random::<f64>() < CASELESS_SHARE {
                    vec![1; e.shapes.len()]
                } else {
                    e.shapes.clone()
                }
            })
            .collect()
    };
    let shapes: Vec<&[u32]> = caseless.iter().map(Vec::as_slice).collect();
    let b = model::make_batch(&pieces, &shapes, [cls, sep, pad], &net.config, dev)?;
    let mut drop = Dropout::new(
        net.config.dropout,
        seed.wrapping_mul(0x9e37_79b9).wrapping_add(step as u64),
    );
    let s = net.forward(&b, Some(&mut drop))?;
    let bsz = exs.len();
    let n = b.lens.iter().copied().max().unwrap_or(0) + 1;
    let mut gu = vec![0u32; bsz * n];
    let mut gx = vec![0u32; bsz * n];
    let mut gh = vec![0u32; bsz * n];
    let mut gl = vec![0u32; bsz * n];
    let mut wt = vec![0f32; bsz * n];
    let mut wx = vec![0f32; bsz * n];
    for (k, e) in exs.iter().enumerate() {
        for i in 0..e.upos.len() {
            let at = k * n + i + 1;
            gu[at] = e.upos[i];
            if e.xpos[i] != u32::MAX {
                gx[at] = e.xpos[i];
                wx[at] = 1.0;
            }
            gh[at] = e.heads[i];
            gl[at] = e.labels[i];
            wt[at] = 1.0;
        }
    }
    let t = |v: Vec<u32>| Tensor::from_vec(v, (bsz, n), dev);
    let (gu, gx, gh, gl) = (t(gu)?, t(gx)?, t(gh)?, t(gl)?);
    let wt = Tensor::from_vec(wt, (bsz, n), dev)?;
    let wx = Tensor::from_vec(wx, (bsz, n), dev)?;
    let lu = model::nll(&s.upos, &gu, &wt)?;
    let lx = model::nll(&s.xpos, &gx, &wx)?;
    let la = model::nll(&s.arcs, &gh, &wt)?;
    let ll = model::nll(&net.labels(&s, &gh)?, &gl, &wt)?;
    (lu + lx)? + (la + ll)?
}

/// Save weights, moments and state into `dir` (atomically per file).
fn checkpoint(dir: &Path, p: &Params, state: &State) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    let mut t = HashMap::new();
    for (k, n) in p.names.iter().enumerate() {
        let cpu = |x: &Tensor| x.to_device(&Device::Cpu).map_err(crate::nn::cerr);
        t.insert(format!("param/{n}"), cpu(p.vars[k].as_tensor())?);
        t.insert(format!("m/{n}"), cpu(&p.m[k])?);
        t.insert(format!("v/{n}"), cpu(&p.v[k])?);
    }
    save_raw(&dir.join("checkpoint.safetensors"), &t)?;
    crate::io::write_json(&dir.join("state.json"), state)
}

/// Write the model folder: config.json and the f16 weights (the config
/// names the encoder's tokenizer).
fn save_model(out: &Path, config: &AccurateConfig, t: &HashMap<String, Tensor>) -> Result<()> {
    let cpu: HashMap<String, Tensor> = t
        .iter()
        .map(|(k, v)| Ok((k.clone(), v.to_device(&Device::Cpu)?)))
        .collect::<candle_core::Result<_>>()
        .map_err(crate::nn::cerr)?;
    save_f16(&out.join("model.safetensors"), &cpu)?;
    crate::io::write_json(&out.join("config.json"), config)
}

/// `target` as a path relative to folder `base` (created if missing), both
/// resolved first, so that the model folder finds the file wherever the
/// two sit together (`models/accurate` and `../shared` beside a clone).
fn relative_to(base: &Path, target: &Path) -> Result<String> {
    std::fs::create_dir_all(base).map_err(|e| Error::io(base, e))?;
    let b = base.canonicalize().map_err(|e| Error::io(base, e))?;
    let t = target.canonicalize().map_err(|e| Error::io(target, e))?;
    let (b, t): (Vec<_>, Vec<_>) = (b.components().collect(), t.components().collect());
    let common = b.iter().zip(&t).take_while(|(x, y)| x == y).count();
    let mut rel = PathBuf::new();
    for _ in common..b.len() {
        rel.push("..");
    }
    rel.extend(&t[common..]);
    Ok(rel.display().to_string())
}

/// UPOS, XPOS, UAS and LAS (percent) of a pipeline on gold-tokenized
/// sentences; XPOS over the words that have one.
pub fn dev_scores(acc: &Accurate, sents: &[Sentence]) -> Result<(f64, f64, f64, f64)> {
    let c = acc.config();
    let words: Vec<Vec<&str>> = sents
        .iter()
        .map(|s| s.words.iter().map(|w| w.form.as_str()).collect())
        .collect();
    let pred = acc.analyze(&words)?;
    let (mut n, mut nx, mut u, mut x, mut ua, mut la) =
        (0usize, 0usize, 0usize, 0usize, 0usize, 0usize);
    for (s, p) in sents.iter().zip(&pred) {
        let gold = s.head_indices();
        for (i, w) in s.words.iter().enumerate() {
            n += 1;
            u += (c.upos[p.upos[i]] == w.upos) as usize;
            if w.xpos != "_" {
                nx += 1;
                x += (c.xpos[p.xpos[i]] == w.xpos) as usize;
            }
            if p.heads[i] == gold[i] {
                ua += 1;
                let pl = if p.heads[i] == i {
                    "root"
                } else {
                    c.labels[p.labels[i]].as_str()
                };
                la += (pl.split(':').next() == w.deprel.split(':').next()) as usize;
            }
        }
    }
    let pct = |a: usize, b: usize| 100.0 * a as f64 / b.max(1) as f64;
    Ok((pct(u, n), pct(x, nx), pct(ua, n), pct(la, n)))
}
