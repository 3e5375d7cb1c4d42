//! `corplex generate`: build a COST command-steps dataset for a domain with
//! an LLM behind any OpenAI-compatible chat-completions server.
//!
//! Stages, in order:
//! 1. [`domain`]: the domain file (TOML) → [`Domain`];
//! 2. [`templates`]: the four prompt templates (minijinja);
//! 3. objects: ask for objects with reasons until `counts.objects`
//!    (`DIR/objects.json`);
//! 4. commands: waves of requests, each over a seeded sample of
//!    `objects_per_prompt` objects, asking `commands_per_request` commands
//!    `(<objects>), <instruction>`; answers merge in key order
//!    (`DIR/commands.json`);
//! 5. steps: one request per command, fixed or flexible variant
//!    (`DIR/Dataset.json`, `DIR/dataset.jsonl`);
//!
//! with [`client`] (HTTP, retries, rate limit), [`journal`] (every answer
//! appended before use; `--resume` replays it), [`postprocess`] (parsing and
//! counted drops, `DIR/drops.json`) and [`assemble`] (seeded distractors).
//! [`mock`] is a local server for the tests and `generate bench`.
//!
//! Every request has a key derived only from the seed and earlier answers
//! (`objects/000`, `commands/w001/03`, `steps/000042`), so a run killed at
//! any moment and resumed writes the same dataset as an uninterrupted one.

pub mod assemble;
pub mod client;
pub mod domain;
pub mod journal;
pub mod mock;
pub mod postprocess;
pub mod templates;

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use serde::{Deserialize, Serialize};
use serde_json::{json, Value};

use crate::cost::{Dataset, Record};
use crate::error::{Error, Result};
use client::{Client, ClientConfig, Prices, Usage};
pub use domain::{Domain, Mode};
use journal::{body_hash, Entry, Journal};
use postprocess::{CommandState, Drops, ObjectEntry, ObjectList, StageReport};
use templates::Templates;

/// Settings of the generating stages (`corplex generate objects|commands|steps|all`).
#[derive(Debug, Clone)]
pub struct RunConfig {
    /// Domain file (TOML).
    pub domain: PathBuf,
    /// Output folder (journal, stage files, dataset).
    pub out: Option<PathBuf>,
    /// Chat-completions base URL (`/chat/completions` is appended).
    pub base_url: String,
    /// Model (default: the domain file's `llm.model`).
    pub model: Option<String>,
    /// Environment variable holding the API key.
    pub api_key_env: String,
    /// How many: objects for `objects`, commands for `commands` and `all`.
    pub count: Option<usize>,
    /// Seed of every random choice (object samples, distractors).
    pub seed: u64,
    /// Continue a run from DIR/journal.jsonl.
    pub resume: bool,
    /// Print the filled prompts of the first requests; send nothing.
    pub dry_run: bool,
    /// Sampling temperature (default: domain file, else 0.7).
    pub temperature: Option<f32>,
    /// Most completion tokens (default: domain file, else 1500).
    pub max_tokens: Option<u32>,
    /// Requests in flight at once.
    pub concurrency: usize,
    /// Requests per minute (default: domain file, else unlimited).
    pub rpm: Option<u32>,
    /// Per-request timeout in seconds.
    pub timeout: f64,
    /// Retries after the first attempt (429, 5xx, timeouts, broken bodies).
    pub retries: u32,
    /// First backoff delay, in milliseconds (doubles per retry, with jitter).
    pub retry_base_ms: u64,
    /// Longest backoff or honoured Retry-After, in milliseconds.
    pub retry_max_ms: u64,
    /// Price per 1M prompt tokens, in dollars (default: by model name).
    pub price_in: Option<f64>,
    /// Price per 1M completion tokens, in dollars (default: by model name).
    pub price_out: Option<f64>,
    /// Folder with objects.j2, commands.j2, steps_fixed.j2, steps_flexible.j2.
    pub templates: Option<PathBuf>,
    /// Drop requests that fail after their retries instead of stopping.
    pub skip_failed: bool,
    /// No progress bar.
    pub quiet: bool,
}

/// What `corplex generate bench` measures.
#[derive(Debug, Clone)]
pub struct BenchConfig {
    /// Concurrency levels.
    pub concurrency: Vec<usize>,
    /// Requests (commands) per level.
    pub requests: usize,
    /// Domain file (default: the embedded tabletop domain).
    pub domain: Option<PathBuf>,
}

/// Which stages a run covers.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stage {
    /// Objects only.
    Objects,
    /// Commands only.
    Commands,
    /// Steps only.
    Steps,
    /// All three.
    All,
}

/// One request of a stage.
#[derive(Debug, Clone)]
pub struct Pending {
    /// Deterministic key.
    pub key: String,
    /// The filled prompt.
    pub prompt: String,
}

/// One answer.
#[derive(Debug, Clone, Default)]
pub struct Answer {
    /// The assistant's text.
    pub content: String,
    /// `finish_reason`.
    pub finish: Option<String>,
    /// Why the request failed (only with `--skip-failed`).
    pub failed: Option<String>,
}

/// `DIR/objects.json`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ObjectsFile {
    /// The domain's place.
    pub place: String,
    /// The objects.
    pub objects: Vec<ObjectEntry>,
}

/// `DIR/commands.json`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct CommandsFile {
    /// The domain's place.
    pub place: String,
    /// The object list after the commands stage.
    pub objects: Vec<ObjectEntry>,
    /// The commands in order.
    pub commands: Vec<postprocess::Command>,
}

/// Model and network settings of a pipeline.
#[derive(Debug, Clone)]
pub struct Settings {
    /// Model name.
    pub model: String,
    /// Temperature.
    pub temperature: f32,
    /// Max completion tokens.
    pub max_tokens: u32,
    /// Seed.
    pub seed: u64,
    /// Workers.
    pub concurrency: usize,
    /// Prices for the estimate.
    pub prices: Prices,
    /// Continue from the journal.
    pub resume: bool,
    /// Print prompts only.
    pub dry_run: bool,
    /// Drop failed requests instead of stopping.
    pub skip_failed: bool,
    /// No progress bar.
    pub quiet: bool,
    /// Count override.
    pub count: Option<usize>,
}

/// The generation pipeline over one output folder.
pub struct Pipeline {
    /// The domain.
    pub domain: Domain,
    templates: Templates,
    out: PathBuf,
    settings: Settings,
    client: Option<Client>,
    journal: Option<Journal>,
    prompt_tokens: AtomicU64,
    completion_tokens: AtomicU64,
    sent: AtomicUsize,
}

impl std::fmt::Debug for Pipeline {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Pipeline")
            .field("domain", &self.domain.name)
            .field("out", &self.out)
            .finish()
    }
}

fn answer_of(body: &Value) -> Answer {
    let c = &body["choices"][0];
    Answer {
        content: c["message"]["content"].as_str().unwrap_or("").to_string(),
        finish: c["finish_reason"].as_str().map(str::to_string),
        failed: None,
    }
}

impl Pipeline {
    /// A pipeline writing into `out`; `client` None only for dry runs.
    pub fn new(
        domain: Domain,
        templates: Templates,
        out: PathBuf,
        settings: Settings,
        client: Option<Client>,
        stage: Stage,
    ) -> Result<Pipeline> {
        let journal = if settings.dry_run {
            None
        } else {
            let prefixes: &[&str] = match stage {
                Stage::Objects => &["objects/"],
                Stage::Commands => &["commands/"],
                Stage::Steps => &["steps/"],
                Stage::All => &["objects/", "commands/", "steps/"],
            };
            Some(Journal::open(
                &out.join("journal.jsonl"),
                settings.resume,
                prefixes,
            )?)
        };
        Ok(Pipeline {
            domain,
            templates,
            out,
            settings,
            client,
            journal,
            prompt_tokens: AtomicU64::new(0),
            completion_tokens: AtomicU64::new(0),
            sent: AtomicUsize::new(0),
        })
    }

    /// The request body of a prompt.
    pub fn body(&self, key: &str, prompt: &str) -> Value {
        let mut messages = Vec::new();
        if let Some(s) = &self.domain.system {
            messages.push(json!({"role": "system", "content": s}));
        }
        messages.push(json!({"role": "user", "content": prompt}));
        let mut seed_rng = assemble::stream(self.settings.seed, key, 0, 0);
        let seed: u32 = rand::RngExt::random_range(&mut seed_rng, 0..i32::MAX as u32);
        json!({
            "model": self.settings.model,
            "messages": messages,
            "temperature": self.settings.temperature,
            "max_tokens": self.settings.max_tokens,
            "seed": seed,
        })
    }

    fn usage_line(&self) -> String {
        let u = Usage {
            prompt_tokens: self.prompt_tokens.load(Ordering::Relaxed),
            completion_tokens: self.completion_tokens.load(Ordering::Relaxed),
        };
        format!(
            "tokens {} in / {} out · ${:.4}",
            u.prompt_tokens,
            u.completion_tokens,
            self.settings.prices.cost(u)
        )
    }

    fn progress(&self, label: &str, n: usize) -> ProgressBar {
        let pb = if self.settings.quiet || !std::io::stderr().is_terminal() {
            ProgressBar::hidden()
        } else {
            ProgressBar::with_draw_target(Some(n as u64), ProgressDrawTarget::stderr())
        };
        pb.set_style(
            ProgressStyle::with_template(
                "{prefix:>9} [{bar:30}] {pos}/{len} {per_sec} eta {eta} · {msg}",
            )
            .expect("template")
            .progress_chars("=> "),
        );
        pb.set_prefix(label.to_string());
        pb.set_message(self.usage_line());
        pb
    }

    /// Answer `reqs` (journal first, then the server), in input order.
    pub fn exchange(
        &self,
        label: &str,
        reqs: &[Pending],
        rep: &mut StageReport,
    ) -> Result<Vec<Answer>> {
        if self.settings.dry_run {
            let show = reqs.len().min(5);
            for r in &reqs[..show] {
                println!("===== {} =====\n{}", r.key, r.prompt);
            }
            if reqs.len() > show {
                println!(
                    "===== … and {} more {label} prompts =====",
                    reqs.len() - show
                );
            }
            return Ok(vec![]);
        }
        let journal = self.journal.as_ref().expect("journal outside dry runs");
        let bodies: Vec<Value> = reqs.iter().map(|r| self.body(&r.key, &r.prompt)).collect();
        let hashes: Vec<String> = bodies.iter().map(body_hash).collect();
        let mut answers: Vec<Option<Answer>> = vec![None; reqs.len()];
        let mut todo = Vec::new();
        for (i, r) in reqs.iter().enumerate() {
            match journal.lookup(&r.key, &hashes[i])? {
                Some(v) => answers[i] = Some(answer_of(v)),
                None => todo.push(i),
            }
        }
        rep.requests += reqs.len();
        rep.replayed += reqs.len() - todo.len();
        if !todo.is_empty() {
            let client = self
                .client
                .as_ref()
                .ok_or_else(|| Error::Other("no client".into()))?;
            let pb = self.progress(label, todo.len());
            let next = AtomicUsize::new(0);
            let abort = AtomicBool::new(false);
            let fatal: Mutex<Option<Error>> = Mutex::new(None);
            let slots: Vec<Mutex<Option<Answer>>> =
                (0..reqs.len()).map(|_| Mutex::new(None)).collect();
            let workers = self.settings.concurrency.max(1).min(todo.len());
            std::thread::scope(|s| {
                for _ in 0..workers {
                    s.spawn(|| loop {
                        let t = next.fetch_add(1, Ordering::SeqCst);
                        if t >= todo.len() || abort.load(Ordering::SeqCst) {
                            break;
                        }
                        let i = todo[t];
                        let bytes = serde_json::to_vec(&bodies[i]).expect("JSON");
                        let jitter = u64::from_str_radix(&hashes[i], 16).unwrap_or(0);
                        let (entry, ans, fatal_msg) = match client.chat(&bytes, jitter) {
                            Ok(reply) => {
                                let u = Usage::of(&reply.body);
                                self.prompt_tokens
                                    .fetch_add(u.prompt_tokens, Ordering::Relaxed);
                                self.completion_tokens
                                    .fetch_add(u.completion_tokens, Ordering::Relaxed);
                                let a = answer_of(&reply.body);
                                (
                                    Entry {
                                        key: reqs[i].key.clone(),
                                        hash: hashes[i].clone(),
                                        request: bodies[i].clone(),
                                        response: Some(reply.body),
                                        error: None,
                                        attempts: reply.attempts,
                                    },
                                    a,
                                    None,
                                )
                            }
                            Err(f) => (
                                Entry {
                                    key: reqs[i].key.clone(),
                                    hash: hashes[i].clone(),
                                    request: bodies[i].clone(),
                                    response: None,
                                    error: Some(f.message.clone()),
                                    attempts: f.attempts,
                                },
                                Answer {
                                    failed: Some(f.message.clone()),
                                    ..Default::default()
                                },
                                f.fatal.then(|| f.message.clone()),
                            ),
                        };
                        // The journal line is written before the answer is used.
                        if let Err(e) = journal.append(&entry) {
                            *fatal.lock().unwrap_or_else(|p| p.into_inner()) = Some(e);
                            abort.store(true, Ordering::SeqCst);
                            break;
                        }
                        self.sent.fetch_add(1, Ordering::Relaxed);
                        if let Some(m) = fatal_msg {
                            *fatal.lock().unwrap_or_else(|p| p.into_inner()) = Some(Error::Other(
                                format!("{}: {} ({m}); stopping", client.url(), reqs[i].key),
                            ));
                            abort.store(true, Ordering::SeqCst);
                        }
                        *slots[i].lock().unwrap_or_else(|p| p.into_inner()) = Some(ans);
                        pb.inc(1);
                        pb.set_message(self.usage_line());
                    });
                }
            });
            pb.finish_and_clear();
            journal.sync()?;
            if let Some(e) = fatal.into_inner().unwrap_or_else(|p| p.into_inner()) {
                return Err(e);
            }
            for i in todo {
                answers[i] = slots[i].lock().unwrap_or_else(|p| p.into_inner()).take();
            }
        }
        let answers: Vec<Answer> = answers.into_iter().map(|a| a.unwrap_or_default()).collect();
        let failed: Vec<(&Pending, &Answer)> = reqs
            .iter()
            .zip(&answers)
            .filter(|(_, a)| a.failed.is_some())
            .collect();
        if !failed.is_empty() && !self.settings.skip_failed {
            return Err(Error::Other(format!(
                "{} {label} request(s) failed after {} retries (first: {}: {}); every answer so far is in {}: rerun with --resume, or pass --skip-failed",
                failed.len(),
                self.client.as_ref().map_or(0, Client::retries),
                failed[0].0.key,
                failed[0].1.failed.as_deref().unwrap_or(""),
                self.out.join("journal.jsonl").display()
            )));
        }
        Ok(answers)
    }

    fn domain_objects(&self) -> ObjectList {
        ObjectList::from_entries(
            self.domain
                .sample_objects
                .iter()
                .map(|o| ObjectEntry {
                    name: domain::clean_name(&o.name),
                    reason: o.description.clone(),
                    source: "domain".into(),
                })
                .collect(),
        )
    }

    fn save_report(&self, stage: &str, rep: &StageReport) -> Result<()> {
        eprintln!("corplex: {stage}: {}", rep.summary());
        if self.settings.dry_run {
            return Ok(());
        }
        let path = self.out.join("drops.json");
        let mut drops: Drops = if path.exists() {
            crate::io::read_json(&path).unwrap_or_default()
        } else {
            Drops::new()
        };
        drops.insert(stage.to_string(), rep.clone());
        crate::io::write_json(&path, &drops)
    }

    /// Stage 1: the object list (`DIR/objects.json`).
    pub fn objects(&self, want: Option<usize>) -> Result<ObjectList> {
        let mut list = self.domain_objects();
        let want = want.unwrap_or(self.domain.counts.objects).max(list.len());
        let pattern = self.domain.pattern()?;
        let mut rep = StageReport::default();
        const MAX_ROUNDS: usize = 8;
        for round in 0..MAX_ROUNDS {
            if list.len() >= want {
                break;
            }
            let prompt = self.templates.render(
                "objects",
                &json!({"domain": &self.domain, "count": want - list.len(), "objects": list.names()}),
            )?;
            let key = format!("objects/{round:03}");
            let ans = self.exchange(
                "objects",
                &[Pending {
                    key: key.clone(),
                    prompt,
                }],
                &mut rep,
            )?;
            if self.settings.dry_run {
                return Ok(list);
            }
            let a = &ans[0];
            if let Some(f) = &a.failed {
                rep.drop(postprocess::FAILED, &key, f);
                continue;
            }
            postprocess::take_objects(
                &mut list,
                &a.content,
                a.finish.as_deref(),
                &key,
                pattern.as_ref(),
                want,
                &mut rep,
            );
        }
        if list.len() < want {
            eprintln!(
                "corplex: objects: warning: {} of {want} objects after {MAX_ROUNDS} rounds",
                list.len()
            );
        }
        rep.kept = list.len();
        crate::io::write_json(
            &self.out.join("objects.json"),
            &ObjectsFile {
                place: self.domain.place.clone(),
                objects: list.entries.clone(),
            },
        )?;
        self.save_report("objects", &rep)?;
        Ok(list)
    }

    /// Stage 2: commands over seeded object samples (`DIR/commands.json`).
    pub fn commands(&self, list: ObjectList, want: Option<usize>) -> Result<CommandsFile> {
        let d = &self.domain;
        let want = want.unwrap_or(d.counts.commands);
        let per = d.commands_per_request;
        let pattern = d.pattern()?;
        let max_requests = 3 * want.div_ceil(per) + 8;
        let mut st = CommandState::new(list, d);
        let mut rep = StageReport::default();
        let mut sent = 0;
        let mut wave = 0u64;
        while st.commands.len() < want && sent < max_requests {
            let remaining = want - st.commands.len();
            let n = d.wave.min(remaining.div_ceil(per)).min(max_requests - sent);
            let names = st.objects.names();
            let mut reqs = Vec::with_capacity(n);
            for i in 0..n {
                let mut rng = assemble::stream(self.settings.seed, "commands", wave, i as u64);
                let sample = assemble::sample_names(&mut rng, &names, d.objects_per_prompt);
                let prompt = self.templates.render(
                    "commands",
                    &json!({"domain": d, "count": per, "objects": sample}),
                )?;
                reqs.push(Pending {
                    key: format!("commands/w{wave:03}/{i:02}"),
                    prompt,
                });
            }
            let answers = self.exchange("commands", &reqs, &mut rep)?;
            if self.settings.dry_run {
                return Ok(CommandsFile {
                    place: d.place.clone(),
                    objects: st.objects.entries,
                    commands: vec![],
                });
            }
            for (r, a) in reqs.iter().zip(&answers) {
                if let Some(f) = &a.failed {
                    rep.drop(postprocess::FAILED, &r.key, f);
                    continue;
                }
                st.take(
                    &a.content,
                    a.finish.as_deref(),
                    &r.key,
                    d,
                    pattern.as_ref(),
                    want,
                    &mut rep,
                );
            }
            sent += n;
            wave += 1;
        }
        if st.commands.len() < want {
            eprintln!(
                "corplex: commands: warning: {} of {want} commands after {sent} requests",
                st.commands.len()
            );
        }
        let file = CommandsFile {
            place: d.place.clone(),
            objects: st.objects.entries,
            commands: st.commands,
        };
        crate::io::write_json(&self.out.join("commands.json"), &file)?;
        self.save_report("commands", &rep)?;
        Ok(file)
    }

    /// Stage 3: steps for every command; writes `DIR/Dataset.json` and
    /// `DIR/dataset.jsonl`.
    pub fn steps(&self, file: CommandsFile) -> Result<Dataset> {
        let d = &self.domain;
        let seed = self.settings.seed;
        let pool: Vec<String> = file.objects.iter().map(|o| o.name.clone()).collect();
        let mut reqs = Vec::with_capacity(file.commands.len());
        let mut tables = Vec::with_capacity(file.commands.len());
        for (j, c) in file.commands.iter().enumerate() {
            let table = assemble::objects_on_table(seed, j, &c.used_objects, &pool, &d.distractors);
            let (name, ctx) = match d.mode {
                Mode::Fixed => (
                    "steps_fixed",
                    json!({"domain": d, "objects": &table, "command": &c.command}),
                ),
                Mode::Flexible => (
                    "steps_flexible",
                    json!({"domain": d, "objects": &table, "used_objects": &c.used_objects, "command": &c.command}),
                ),
            };
            reqs.push(Pending {
                key: format!("steps/{j:06}"),
                prompt: self.templates.render(name, &ctx)?,
            });
            tables.push(table);
        }
        let mut rep = StageReport::default();
        let answers = self.exchange("steps", &reqs, &mut rep)?;
        let mut objects = ObjectList::from_entries(file.objects.clone());
        if self.settings.dry_run {
            return Ok(Dataset::default());
        }
        let mut records = Vec::new();
        for (j, ((c, a), r)) in file.commands.iter().zip(&answers).zip(&reqs).enumerate() {
            if let Some(f) = &a.failed {
                rep.drop(postprocess::FAILED, &r.key, f);
                continue;
            }
            let plan = match postprocess::parse_steps_answer(&a.content, a.finish.as_deref(), d) {
                Ok(p) => p,
                Err(reason) => {
                    let class = postprocess::reason_class(&reason).to_string();
                    rep.drop(&class, &r.key, &format!("{reason} | {}", c.command));
                    continue;
                }
            };
            let (used, table) = match (d.mode, plan.required) {
                (Mode::Flexible, Some(req)) => {
                    let mut used: Vec<String> = Vec::new();
                    for o in req {
                        if objects.get(&o).is_none() {
                            objects.push(ObjectEntry {
                                name: o.clone(),
                                reason: String::new(),
                                source: r.key.clone(),
                            });
                            rep.folded_objects += 1;
                        }
                        let canon = objects.get(&o).expect("just added").to_string();
                        if !used.contains(&canon) {
                            used.push(canon);
                        }
                    }
                    let table = assemble::objects_on_table(seed, j, &used, &pool, &d.distractors);
                    (used, table)
                }
                _ => (c.used_objects.clone(), tables[j].clone()),
            };
            records.push(Record {
                objects_on_table: table,
                used_objects: used,
                command: c.command.clone(),
                steps: plan.steps,
                family: None,
            });
            rep.kept += 1;
        }
        let ds = Dataset {
            place: d.place.clone(),
            objects: objects.names(),
            records,
        };
        ds.write_study_json(&self.out.join("Dataset.json"))?;
        ds.write_jsonl(&self.out.join("dataset.jsonl"))?;
        self.save_report("steps", &rep)?;
        Ok(ds)
    }

    /// Run `stage`.
    pub fn run(&self, stage: Stage) -> Result<()> {
        let t0 = Instant::now();
        match stage {
            Stage::Objects => {
                self.objects(self.settings.count)?;
            }
            Stage::Commands => {
                let p = self.out.join("objects.json");
                let list = if p.exists() {
                    ObjectList::from_entries(crate::io::read_json::<ObjectsFile>(&p)?.objects)
                } else {
                    self.domain_objects()
                };
                self.commands(list, self.settings.count)?;
            }
            Stage::Steps => {
                let file = self.commands_input()?;
                self.steps(file)?;
            }
            Stage::All => {
                let list = self.objects(None)?;
                let file = self.commands(list, self.settings.count)?;
                let file = if self.settings.dry_run {
                    self.sample_commands_file(file)
                } else {
                    file
                };
                self.steps(file)?;
            }
        }
        if !self.settings.dry_run {
            eprintln!(
                "corplex: {} requests sent in {:.1}s; {}; outputs in {}",
                self.sent.load(Ordering::Relaxed),
                t0.elapsed().as_secs_f64(),
                self.usage_line(),
                self.out.display()
            );
        }
        Ok(())
    }

    fn sample_commands_file(&self, mut file: CommandsFile) -> CommandsFile {
        if file.commands.is_empty() {
            file.commands = self
                .domain
                .sample_commands
                .iter()
                .filter_map(|c| domain::split_command(c))
                .map(|(o, i)| postprocess::Command {
                    key: "sample".into(),
                    used_objects: o,
                    command: i,
                })
                .collect();
        }
        file
    }

    fn commands_input(&self) -> Result<CommandsFile> {
        let p = self.out.join("commands.json");
        if p.exists() {
            return crate::io::read_json(&p);
        }
        if self.settings.dry_run {
            let f = CommandsFile {
                place: self.domain.place.clone(),
                objects: self.domain_objects().entries,
                commands: vec![],
            };
            return Ok(self.sample_commands_file(f));
        }
        Err(Error::Usage(format!(
            "{}: not found; run `corplex generate commands` (or `all`) first",
            p.display()
        )))
    }
}

fn build(args: &RunConfig, stage: Stage) -> Result<Pipeline> {
    let domain = Domain::read(&args.domain)?;
    let templates = Templates::load(args.templates.as_deref(), Some(&args.domain))?;
    let model = args
        .model
        .clone()
        .or_else(|| domain.llm.model.clone())
        .ok_or_else(|| {
            Error::Usage("no model: pass --model or set llm.model in the domain file".into())
        })?;
    let mut prices = client::prices_for(&model);
    if let Some(p) = args.price_in {
        prices.input = p;
    }
    if let Some(p) = args.price_out {
        prices.output = p;
    }
    let settings = Settings {
        temperature: args.temperature.or(domain.llm.temperature).unwrap_or(0.7),
        max_tokens: args.max_tokens.or(domain.llm.max_tokens).unwrap_or(1500),
        model,
        seed: args.seed,
        concurrency: args.concurrency.max(1),
        prices,
        resume: args.resume,
        dry_run: args.dry_run,
        skip_failed: args.skip_failed,
        quiet: args.quiet,
        count: args.count,
    };
    let out = match (&args.out, args.dry_run) {
        (Some(o), _) => o.clone(),
        (None, true) => PathBuf::from("."),
        (None, false) => return Err(Error::Usage("--out DIR is required".into())),
    };
    let client = if args.dry_run {
        None
    } else {
        let key = std::env::var(&args.api_key_env)
            .ok()
            .filter(|k| !k.trim().is_empty());
        if key.is_none() && args.base_url.trim_end_matches('/') == client::DEFAULT_BASE_URL {
            return Err(Error::Usage(format!(
                "the OpenAI API needs a key: set ${} (or name another variable with --api-key-env)",
                args.api_key_env
            )));
        }
        Some(Client::new(ClientConfig {
            base_url: args.base_url.clone(),
            api_key: key,
            timeout: Duration::from_secs_f64(args.timeout.max(0.001)),
            retries: args.retries,
            retry_base: Duration::from_millis(args.retry_base_ms),
            retry_max: Duration::from_millis(args.retry_max_ms),
            rpm: args.rpm.or(domain.llm.rpm),
            concurrency: settings.concurrency,
        })?)
    };
    Pipeline::new(domain, templates, out, settings, client, stage)
}

/// Run the generating stages `stage` covers (`corplex generate …`).
pub fn run(args: &RunConfig, stage: Stage) -> Result<()> {
    build(args, stage)?.run(stage)
}

/// The answer the bench server gives every steps request.
const BENCH_ANSWER: &str = "Step 1. PICK up the RED CUBE. (ACTION: PICK | TARGET: RED CUBE)\nStep 2. PLACE the red cube in the RED BOWL. (ACTION: PLACE | TARGET: RED BOWL)";

/// Requests per second of the steps stage (journal, client, parsing,
/// assembly) against a local server that answers at once.
pub fn bench_once(domain: &Domain, requests: usize, concurrency: usize) -> Result<f64> {
    let server = mock::MockServer::start(|_, _| mock::Reply::chat(BENCH_ANSWER))
        .map_err(|e| Error::Other(format!("bench server: {e}")))?;
    let dir = tempfile::tempdir().map_err(|e| Error::Other(e.to_string()))?;
    let names = domain.sample_object_names();
    let file = CommandsFile {
        place: domain.place.clone(),
        objects: domain_entries(domain),
        commands: (0..requests)
            .map(|i| postprocess::Command {
                key: format!("bench/{i}"),
                used_objects: vec![names[i % names.len()].clone()],
                command: format!("Move object {i} to the middle of the table."),
            })
            .collect(),
    };
    let settings = Settings {
        model: "bench".into(),
        temperature: 0.0,
        max_tokens: 256,
        seed: 0,
        concurrency,
        prices: Prices::default(),
        resume: false,
        dry_run: false,
        skip_failed: false,
        quiet: true,
        count: None,
    };
    let client = Client::new(ClientConfig {
        base_url: server.url(),
        api_key: None,
        timeout: Duration::from_secs(30),
        retries: 0,
        retry_base: Duration::from_millis(10),
        retry_max: Duration::from_millis(10),
        rpm: None,
        concurrency,
    })?;
    let p = Pipeline::new(
        domain.clone(),
        Templates::load(None, None)?,
        dir.path().to_path_buf(),
        settings,
        Some(client),
        Stage::Steps,
    )?;
    let t = Instant::now();
    let ds = p.steps(file)?;
    let secs = t.elapsed().as_secs_f64();
    if ds.records.len() != requests {
        return Err(Error::Other(format!(
            "bench: {} of {requests} records",
            ds.records.len()
        )));
    }
    Ok(requests as f64 / secs)
}

fn domain_entries(d: &Domain) -> Vec<ObjectEntry> {
    d.sample_objects
        .iter()
        .map(|o| ObjectEntry {
            name: domain::clean_name(&o.name),
            reason: o.description.clone(),
            source: "domain".into(),
        })
        .collect()
}

/// Print the steps stage's requests/s at each concurrency level
/// (`corplex generate bench`).
pub fn bench(args: &BenchConfig) -> Result<()> {
    let domain = match &args.domain {
        Some(p) => Domain::read(p)?,
        None => Domain::parse(
            include_str!("../../corpora/domains/tabletop.toml"),
            Path::new("corpora/domains/tabletop.toml"),
        )?,
    };
    println!("| concurrency | requests | requests/s |");
    println!("|---:|---:|---:|");
    for &c in &args.concurrency {
        let rps = bench_once(&domain, args.requests, c.max(1))?;
        println!("| {c} | {} | {rps:.0} |", args.requests);
    }
    Ok(())
}
