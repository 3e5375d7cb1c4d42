//! `corplex train` and `corplex plan`.

use std::io::BufRead as _;
use std::path::PathBuf;

use clap::Args;
use serde::{Deserialize, Serialize};

use crate::cost::{parse_plan, prompt_text, Dataset, Step};
use crate::error::{Error, Location, Result};
use crate::lm::data::LossOn;
use crate::lm::train::{train, TrainConfig};
use crate::lm::{Generator, Sampling};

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
    /// Linear warmup steps.
    #[arg(long, default_value_t = 100)]
    pub warmup_steps: usize,
    /// Gradient-norm clip (0 = off).
    #[arg(long, default_value_t = 1.0)]
    pub clip: f64,
    /// Longest example in tokens.
    #[arg(long, default_value_t = 256)]
    pub max_len: usize,
    /// Loss on all tokens (the study) or on the steps only.
    #[arg(long, value_enum, default_value_t = LossOn::All)]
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

impl TrainArgs {
    /// The run's hyperparameters.
    pub fn config(&self) -> TrainConfig {
        TrainConfig {
            size: if self.init.is_none() {
                Some(self.size.clone().unwrap_or_else(|| "tiny".into()))
            } else {
                None
            },
            init: self.init.clone(),
            n_embd: self.n_embd,
            n_layer: self.n_layer,
            n_head: self.n_head,
            n_positions: self.n_positions,
            train_tokenizer: self.train_tokenizer,
            vocab_size: self.vocab_size,
            epochs: self.epochs,
            max_steps: self.max_steps,
            batch_size: self.batch_size.max(1),
            grad_accum: self.grad_accum.max(1),
            lr: self.lr,
            eps: self.eps,
            weight_decay: self.weight_decay,
            warmup_steps: self.warmup_steps,
            clip: self.clip,
            max_len: self.max_len,
            loss: self.loss,
            seed: self.seed,
            checkpoint_every: self.checkpoint_every,
            shards: self.shards,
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

impl SamplingArgs {
    /// As a [`Sampling`].
    pub fn sampling(&self) -> Sampling {
        Sampling {
            max_new_tokens: self.max_new_tokens,
            temperature: self.temperature,
            top_k: self.top_k,
            top_p: self.top_p,
            seed: self.seed,
            grounded: self.grounded,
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

/// One planning input.
#[derive(Debug, Clone, Deserialize)]
struct PlanInput {
    objects: ObjectList,
    command: String,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(untagged)]
enum ObjectList {
    List(Vec<String>),
    Text(String),
}

impl ObjectList {
    fn items(&self) -> Vec<String> {
        match self {
            ObjectList::List(v) => v.clone(),
            ObjectList::Text(s) => split_objects(s),
        }
    }
}

/// `"A, B, C"` → `["A", "B", "C"]` (also accepts `['A', 'B']`).
pub fn split_objects(s: &str) -> Vec<String> {
    let s = s.trim().trim_start_matches('[').trim_end_matches(']');
    s.split(',')
        .map(|x| {
            x.trim()
                .trim_matches(|c| c == '\'' || c == '"')
                .trim()
                .to_string()
        })
        .filter(|x| !x.is_empty())
        .collect()
}

/// A plan, parsed.
#[derive(Debug, Clone, Serialize)]
pub struct PlanOutput {
    /// Objects given.
    pub objects: Vec<String>,
    /// Command given.
    pub command: String,
    /// Raw model output.
    pub output: String,
    /// Parsed steps.
    pub steps: Vec<Step>,
    /// Lines that looked like steps but did not parse: (line, reason).
    pub malformed: Vec<(usize, String)>,
    /// `stop` or `length`.
    pub finish_reason: crate::lm::FinishReason,
    /// Tokens in the prompt.
    pub prompt_tokens: usize,
    /// Tokens generated.
    pub completion_tokens: usize,
}

/// Run `corplex train`.
pub fn run_train(args: &TrainArgs) -> Result<()> {
    if args.size.is_some() && args.init.is_some() {
        return Err(Error::Usage("--size and --init exclude each other".into()));
    }
    let mut cfg = args.config();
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

/// Plan many inputs with a generator.
pub fn plan_many(
    g: &dyn Generator,
    inputs: &[(Vec<String>, String)],
    s: &Sampling,
) -> Result<Vec<PlanOutput>> {
    let prompts: Vec<String> = inputs.iter().map(|(o, c)| prompt_text(o, c)).collect();
    let gens = g.generate(&prompts, s)?;
    Ok(inputs
        .iter()
        .zip(gens)
        .map(|((o, c), gen)| {
            let (steps, bad) = parse_plan(&gen.text);
            PlanOutput {
                objects: o.clone(),
                command: c.clone(),
                steps,
                malformed: bad
                    .into_iter()
                    .map(|(l, e)| (l, e.reason().to_string()))
                    .collect(),
                output: gen.text,
                finish_reason: gen.finish_reason,
                prompt_tokens: gen.prompt_tokens,
                completion_tokens: gen.completion_tokens,
            }
        })
        .collect())
}

/// Run `corplex plan`.
pub fn run_plan(args: &PlanArgs) -> Result<()> {
    crate::cli::set_threads(args.threads);
    let planner = crate::world::load_planner(&args.model)?;
    let inputs: Vec<(Vec<String>, String)> = match &args.batch {
        Some(path) => read_batch(path)?,
        None => vec![(
            split_objects(args.objects.as_deref().unwrap_or_default()),
            args.command.clone().unwrap_or_default(),
        )],
    };
    let outs = plan_many(planner.as_ref(), &inputs, &args.sampling.sampling())?;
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

fn read_batch(path: &std::path::Path) -> Result<Vec<(Vec<String>, String)>> {
    let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("");
    if ext == "json" {
        let ds = Dataset::read(path)?;
        return Ok(ds
            .records
            .into_iter()
            .map(|r| (r.objects_on_table, r.command))
            .collect());
    }
    let f = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let mut out = Vec::new();
    for (i, line) in std::io::BufReader::new(f).lines().enumerate() {
        let line = line.map_err(|e| Error::io(path, e))?;
        if line.trim().is_empty() {
            continue;
        }
        let p: PlanInput = serde_json::from_str(&line).map_err(|e| {
            Error::input(
                Location::file(path).at_line(i as u64 + 1),
                format!("expected {{\"objects\": ..., \"command\": ...}}: {e}"),
            )
        })?;
        out.push((p.objects.items(), p.command));
    }
    Ok(out)
}
