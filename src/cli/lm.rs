//! `corplex train` and `corplex plan`.

use std::path::PathBuf;

use clap::Args;

use super::{choice, set_threads};
use crate::cost::Dataset;
use crate::error::{Error, Result};
use crate::lm::commands::{plan_many, read_inputs, split_objects};
use crate::lm::data::LossOn;
use crate::lm::train::{train, TrainConfig};
use crate::lm::Sampling;

/// `corplex train`
#[derive(Debug, Args)]
pub struct TrainArgs {
    /// COST `Dataset.json`, or the JSONL that `corplex generate` / `world generate` write.
    #[arg(long, value_name = "FILE")]
    pub data: PathBuf,
    /// Train from scratch at a named size: tiny (tests, CPU demos), small (124M), medium (355M).
    #[arg(long, conflicts_with = "init", value_name = "SIZE")]
    pub size: Option<String>,
    /// Fine-tune a Hugging Face GPT-2 folder (config.json, model.safetensors, vocab.json, merges.txt).
    #[arg(long, value_name = "DIR")]
    pub init: Option<PathBuf>,
    /// The run folder (model, tokenizer, checkpoints, metrics.csv).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Epochs.
    #[arg(long, default_value_t = 3)]
    pub epochs: usize,
    /// Stop after this many optimizer steps.
    #[arg(long, value_name = "N")]
    pub max_steps: Option<usize>,
    /// Examples per micro-batch.
    #[arg(long, default_value_t = 8)]
    pub batch_size: usize,
    /// Micro-batches per optimizer step.
    #[arg(long, default_value_t = 1)]
    pub grad_accum: usize,
    /// Peak learning rate (AdamW).
    #[arg(long, default_value_t = 5e-4)]
    pub lr: f64,
    /// AdamW epsilon.
    #[arg(long, default_value_t = 1e-8)]
    pub eps: f64,
    /// Decoupled weight decay on 2-D weights.
    #[arg(long, default_value_t = 0.0)]
    pub weight_decay: f64,
    /// Linear warmup as a share of the run's optimizer steps, rounded up.
    #[arg(long, default_value_t = 0.1, value_name = "R", value_parser = unit_ratio)]
    pub warmup_ratio: f64,
    /// Linear warmup steps (overrides --warmup-ratio).
    #[arg(long, value_name = "N")]
    pub warmup_steps: Option<usize>,
    /// Gradient-norm clip (0 = off).
    #[arg(long, default_value_t = 1.0)]
    pub clip: f64,
    /// Longest example in tokens.
    #[arg(long, default_value_t = 256)]
    pub max_len: usize,
    /// Loss on all tokens (the study) or on the steps only.
    #[arg(long, value_parser = choice::<LossOn>(LossOn::NAMES), default_value_t = LossOn::All)]
    pub loss: LossOn,
    /// Seed of the split, epoch order and fresh weights.
    #[arg(long, default_value_t = 42)]
    pub seed: u64,
    /// Checkpoint every N optimizer steps.
    #[arg(long, default_value_t = 500)]
    pub checkpoint_every: usize,
    /// Train a byte-level BPE on the dataset instead of GPT-2's vocabulary.
    #[arg(long)]
    pub train_tokenizer: bool,
    /// Vocabulary size of the trained BPE.
    #[arg(long, default_value_t = 2048)]
    pub vocab_size: usize,
    /// Override the width of a fresh model.
    #[arg(long)]
    pub n_embd: Option<usize>,
    /// Override the blocks of a fresh model.
    #[arg(long)]
    pub n_layer: Option<usize>,
    /// Override the heads of a fresh model.
    #[arg(long)]
    pub n_head: Option<usize>,
    /// Override the context length of a fresh model.
    #[arg(long)]
    pub n_positions: Option<usize>,
    /// Continue the run in --out from its last checkpoint.
    #[arg(long)]
    pub resume: bool,
    /// Data-parallel shards per micro-batch (0: one per core for models
    /// up to 32 M parameters, else 1; a resumed run keeps its own).
    #[arg(long, default_value_t = 0, value_name = "N")]
    pub shards: usize,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// No progress bar.
    #[arg(long, short)]
    pub quiet: bool,
}

/// A number in [0, 1].
fn unit_ratio(s: &str) -> std::result::Result<f64, String> {
    let r: f64 = s.parse().map_err(|e| format!("`{s}`: {e}"))?;
    if (0.0..=1.0).contains(&r) {
        Ok(r)
    } else {
        Err(format!("`{s}` is not between 0 and 1"))
    }
}

impl From<&TrainArgs> for TrainConfig {
    /// The run's hyperparameters.
    fn from(a: &TrainArgs) -> Self {
        TrainConfig {
            size: if a.init.is_none() {
                Some(a.size.clone().unwrap_or_else(|| "tiny".into()))
            } else {
                None
            },
            init: a.init.clone(),
            n_embd: a.n_embd,
            n_layer: a.n_layer,
            n_head: a.n_head,
            n_positions: a.n_positions,
            train_tokenizer: a.train_tokenizer,
            vocab_size: a.vocab_size,
            epochs: a.epochs,
            max_steps: a.max_steps,
            batch_size: a.batch_size.max(1),
            grad_accum: a.grad_accum.max(1),
            lr: a.lr,
            eps: a.eps,
            weight_decay: a.weight_decay,
            warmup_ratio: a.warmup_ratio,
            warmup_steps: a.warmup_steps,
            clip: a.clip,
            max_len: a.max_len,
            loss: a.loss,
            seed: a.seed,
            checkpoint_every: a.checkpoint_every,
            shards: a.shards,
            ..TrainConfig::default()
        }
    }
}

/// Sampling flags shared by `plan`, `evaluate --model` and `serve`.
#[derive(Debug, Clone, Args)]
pub struct SamplingArgs {
    /// Most new tokens.
    #[arg(long, default_value_t = 256)]
    pub max_new_tokens: usize,
    /// Temperature (0 = greedy).
    #[arg(long, default_value_t = 0.0)]
    pub temperature: f32,
    /// Top-k filter.
    #[arg(long)]
    pub top_k: Option<usize>,
    /// Top-p (nucleus) filter.
    #[arg(long)]
    pub top_p: Option<f32>,
    /// Sampling seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Grounded decoding: the plan may only name objects on the table.
    #[arg(long)]
    pub grounded: bool,
}

impl From<&SamplingArgs> for Sampling {
    fn from(a: &SamplingArgs) -> Self {
        Sampling {
            max_new_tokens: a.max_new_tokens,
            temperature: a.temperature,
            top_k: a.top_k,
            top_p: a.top_p,
            seed: a.seed,
            grounded: a.grounded,
        }
    }
}

/// `corplex plan`
#[derive(Debug, Args)]
pub struct PlanArgs {
    /// The trained model folder.
    #[arg(long, value_name = "DIR")]
    pub model: PathBuf,
    /// Objects in front of the robot, comma-separated.
    #[arg(long, required_unless_present = "batch")]
    pub objects: Option<String>,
    /// The command.
    #[arg(long, required_unless_present = "batch")]
    pub command: Option<String>,
    /// Many inputs: JSONL lines `{"objects": [...] or "A, B", "command": "..."}`,
    /// or a COST dataset; writes one JSON line per input.
    #[arg(long, value_name = "FILE", conflicts_with_all = ["objects", "command"])]
    pub batch: Option<PathBuf>,
    /// Print JSON (`{objects, command, output, steps, finish_reason, ...}`).
    #[arg(long)]
    pub json: bool,
    /// Sampling.
    #[command(flatten)]
    pub sampling: SamplingArgs,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
}

/// Run `corplex train`.
pub fn run_train(args: &TrainArgs) -> Result<()> {
    if args.size.is_some() && args.init.is_some() {
        return Err(Error::Usage("--size and --init exclude each other".into()));
    }
    let mut cfg: crate::lm::train::TrainConfig = args.into();
    // The shard count decides the kernels' threading, which is set in the
    // environment before any thread exists (`parallel::start_pool`).
    let threads = args
        .threads
        .unwrap_or_else(crate::lm::parallel::default_pool_threads);
    if cfg.init.is_none() {
        crate::lm::train::fresh_shape(&cfg, cfg.vocab_size.max(1))?;
    }
    cfg.shards = crate::lm::train::resolve_shards(&cfg, &args.out, args.resume, threads)?;
    crate::lm::parallel::start_pool(threads, cfg.shards);
    let ds = Dataset::read(&args.data)?;
    let v = train(&ds, &cfg, &args.out, args.resume, args.quiet)?;
    println!("val_loss {v:.6}");
    Ok(())
}

/// Run `corplex plan`: the tabletop world's planner
/// ([`crate::world::load_planner`]) on one input or a batch.
pub fn run_plan(args: &PlanArgs) -> Result<()> {
    set_threads(args.threads);
    let planner = crate::world::load_planner(&args.model)?;
    let inputs: Vec<(Vec<String>, String)> = match &args.batch {
        Some(path) => read_inputs(path)?,
        None => vec![(
            split_objects(args.objects.as_deref().unwrap_or_default()),
            args.command.clone().unwrap_or_default(),
        )],
    };
    let outs = plan_many(planner.as_ref(), &inputs, &(&args.sampling).into())?;
    for o in &outs {
        if args.json || args.batch.is_some() {
            println!("{}", serde_json::to_string(o).expect("json"));
        } else {
            println!("{}", o.output);
            for (l, why) in &o.malformed {
                eprintln!("corplex: output line {l}: {why}");
            }
        }
    }
    Ok(())
}
