//! `corplex evaluate`: score raw planner outputs against a COST dataset.
//!
//! Every output is scored for format validity (every line after the first
//! step parses as `Step k. … (ACTION: … | TARGET: …)`, numbered 1..n) and
//! grounding (every target names an object on the table — or, on the
//! tabletop, a place of the table). Items the world can read (tabletop
//! objects, a command in one of the families' phrasings) are also executed:
//! executability (every step legal) and success (the goal holds on the final
//! state, the gripper is empty and nothing the command does not involve was
//! moved). Items it cannot read — the kitchen, free-form commands — get the
//! format and grounding measures only; `world_items` says how many were
//! goal-checked.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::Serialize;
use serde_json::{json, Value};

use crate::cost::{parse_plan, prompt_text, Dataset, Record, Step, EOS};
use crate::error::{Error, Location, Result};
use crate::lm::{Generator, Sampling};

use super::objects::words;
use super::state::{Target, World};
use super::task::Family;

/// The score of one output.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ItemResult {
    /// 0-based index of the record in the dataset.
    pub index: usize,
    /// The record's family, when the dataset names one.
    pub family: Option<String>,
    /// Whether the world read the command and checked the goal.
    pub world: bool,
    /// Every line parses as a step; steps numbered 1..n; at least one step.
    pub format_valid: bool,
    /// Every target names an object on the table (or a place of the table).
    pub grounded: bool,
    /// Every step is legal (world items only).
    pub executable: Option<bool>,
    /// The goal is reached (world items only).
    pub success: Option<bool>,
    /// Steps parsed from the output.
    pub steps: usize,
    /// Steps of the reference plan.
    pub reference_steps: usize,
    /// Why the item failed (the first problem found), if it did.
    pub reason: Option<String>,
}

impl ItemResult {
    /// Whether this item counts as a failure (not reached, or for non-world
    /// items, not valid or not grounded).
    pub fn failed(&self) -> bool {
        match self.success {
            Some(s) => !s,
            None => !(self.format_valid && self.grounded),
        }
    }
}

/// Aggregate measures over a set of items.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Rates {
    /// Items.
    pub items: usize,
    /// Items the world goal-checked.
    pub world_items: usize,
    /// Share of world items whose goal was reached.
    pub success_rate: Option<f64>,
    /// Share of world items whose every step is legal.
    pub executable_rate: Option<f64>,
    /// Share of items in valid COST format.
    pub format_valid_rate: f64,
    /// Share of items whose targets are all grounded.
    pub grounded_rate: f64,
    /// Mean ratio of steps to reference steps, over successful world items
    /// (over format-valid items with a reference when no item is a world item).
    pub step_ratio: Option<f64>,
}

fn rate(k: usize, n: usize) -> Option<f64> {
    (n > 0).then(|| k as f64 / n as f64)
}

impl Rates {
    /// The measures of these items.
    pub fn of(items: &[&ItemResult]) -> Rates {
        let n = items.len();
        let world: Vec<&&ItemResult> = items.iter().filter(|i| i.world).collect();
        let count = |f: &dyn Fn(&ItemResult) -> bool| items.iter().filter(|i| f(i)).count();
        let ratios: Vec<f64> = if world.is_empty() {
            items
                .iter()
                .filter(|i| i.format_valid && i.reference_steps > 0)
                .map(|i| i.steps as f64 / i.reference_steps as f64)
                .collect()
        } else {
            world
                .iter()
                .filter(|i| i.success == Some(true) && i.reference_steps > 0)
                .map(|i| i.steps as f64 / i.reference_steps as f64)
                .collect()
        };
        Rates {
            items: n,
            world_items: world.len(),
            success_rate: rate(
                world.iter().filter(|i| i.success == Some(true)).count(),
                world.len(),
            ),
            executable_rate: rate(
                world.iter().filter(|i| i.executable == Some(true)).count(),
                world.len(),
            ),
            format_valid_rate: rate(count(&|i| i.format_valid), n).unwrap_or(0.0),
            grounded_rate: rate(count(&|i| i.grounded), n).unwrap_or(0.0),
            step_ratio: (!ratios.is_empty())
                .then(|| ratios.iter().sum::<f64>() / ratios.len() as f64),
        }
    }
}

/// The whole evaluation.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Report {
    /// The overall measures.
    pub overall: Rates,
    /// Per family (`-` for records without one), in name order.
    pub families: Vec<(String, Rates)>,
    /// Failures per reason category (`no output`, `format`, `step`, `goal`,
    /// `grounding`).
    pub failure_kinds: BTreeMap<String, usize>,
    /// Every item.
    pub items: Vec<ItemResult>,
}

/// The plan text of a raw output: everything before `<|eos|>`.
pub fn clean_output(raw: &str) -> &str {
    raw.split(EOS).next().unwrap_or("").trim()
}

/// Whether a free-form target (no world) names an object on the table: some
/// object's words occur, in order and together, among the target's words
/// (a trailing plural `s` ignored).
fn grounded_free(target: &str, table: &[String]) -> bool {
    let norm = |w: &str| w.strip_suffix('s').unwrap_or(w).to_string();
    let t: Vec<String> = words(target).iter().map(|w| norm(w)).collect();
    table.iter().any(|o| {
        let ow: Vec<String> = words(o).iter().map(|w| norm(w)).collect();
        !ow.is_empty() && t.windows(ow.len()).any(|win| win == ow.as_slice())
    })
}

fn format_check(text: &str) -> (Vec<Step>, Option<String>) {
    let (steps, bad) = parse_plan(text);
    if let Some((line, e)) = bad.first() {
        return (steps, Some(format!("format: line {line}: {}", e.reason())));
    }
    if steps.is_empty() {
        return (steps, Some("format: no steps".into()));
    }
    if let Some((k, s)) = steps.iter().enumerate().find(|(k, s)| s.index != k + 1) {
        let why = format!("format: step {} is numbered {}", k + 1, s.index);
        return (steps, Some(why));
    }
    (steps, None)
}

/// Score one output against its record.
pub fn score(index: usize, rec: &Record, raw: &str, tabletop: bool) -> ItemResult {
    let text = clean_output(raw);
    let (steps, format_err) = format_check(text);
    let fam = rec.family.as_deref().and_then(Family::parse);
    let reading = if tabletop {
        super::read_command(&rec.objects_on_table, &rec.command, fam)
    } else {
        None
    };
    let reference_steps = if rec.steps.is_empty() {
        reading.as_ref().map_or(0, |r| r.plan.len())
    } else {
        rec.steps.len()
    };
    let mut reason = if text.is_empty() {
        Some("no output".to_string())
    } else {
        format_err.clone()
    };
    let format_valid = format_err.is_none();
    let mut result = ItemResult {
        index,
        family: rec.family.clone(),
        world: reading.is_some(),
        format_valid,
        grounded: false,
        executable: None,
        success: None,
        steps: steps.len(),
        reference_steps,
        reason: None,
    };
    match &reading {
        Some(r) => {
            let ungrounded =
                steps
                    .iter()
                    .flat_map(|s| &s.targets)
                    .find(|t| match Target::parse(t) {
                        Some(Target::In(o) | Target::On(o) | Target::NextTo(o)) => {
                            !r.table.contains(&o)
                        }
                        Some(_) => false,
                        None => true,
                    });
            result.grounded = !steps.is_empty() && ungrounded.is_none();
            let mut w = World::new(&r.table);
            let run = w.run(&steps);
            let executable = format_valid && run.is_ok();
            result.executable = Some(executable);
            if reason.is_none() {
                if let Err(e) = &run {
                    reason = Some(e.to_string());
                }
            }
            let goal = if executable {
                r.task.check(&w)
            } else {
                Err(String::new())
            };
            result.success = Some(executable && goal.is_ok());
            if reason.is_none() {
                if let Err(e) = goal {
                    reason = Some(format!("goal: {e}"));
                }
            }
        }
        None => {
            let ungrounded = steps
                .iter()
                .flat_map(|s| &s.targets)
                .find(|t| !grounded_free(t, &rec.objects_on_table));
            result.grounded = !steps.is_empty() && ungrounded.is_none();
            if reason.is_none() {
                if let Some(t) = ungrounded {
                    reason = Some(format!("grounding: {t:?} names no object on the table"));
                }
            }
        }
    }
    if result.failed() || reason.is_some() {
        result.reason = reason.or_else(|| Some("not grounded".into()));
    }
    result
}

/// Whether a dataset is tabletop data the world can judge.
pub fn is_tabletop(ds: &Dataset) -> bool {
    ds.place.is_empty() || ds.place.eq_ignore_ascii_case("tabletop")
}

/// Score one output per record (missing outputs count as empty).
pub fn evaluate(ds: &Dataset, outputs: &[String]) -> Report {
    let tabletop = is_tabletop(ds);
    let items: Vec<ItemResult> = ds
        .records
        .iter()
        .enumerate()
        .map(|(i, r)| score(i, r, outputs.get(i).map_or("", String::as_str), tabletop))
        .collect();
    let all: Vec<&ItemResult> = items.iter().collect();
    let mut fams: BTreeMap<String, Vec<&ItemResult>> = BTreeMap::new();
    for it in &items {
        fams.entry(it.family.clone().unwrap_or_else(|| "-".into()))
            .or_default()
            .push(it);
    }
    let mut kinds: BTreeMap<String, usize> = BTreeMap::new();
    for it in items.iter().filter(|i| i.failed()) {
        let r = it.reason.as_deref().unwrap_or("");
        let k = r
            .split(':')
            .next()
            .unwrap_or("")
            .split(' ')
            .next()
            .unwrap_or("");
        let k = match k {
            "no" => "no output",
            "format" | "step" | "goal" | "grounding" => k,
            _ => "other",
        };
        *kinds.entry(k.to_string()).or_default() += 1;
    }
    Report {
        overall: Rates::of(&all),
        families: fams.into_iter().map(|(k, v)| (k, Rates::of(&v))).collect(),
        failure_kinds: kinds,
        items,
    }
}

/// Read `{"index": i, "output": "..."}` lines (0-based indices into the
/// dataset's records); an index without a line gets an empty output.
pub fn read_plans(path: &Path, n: usize) -> Result<Vec<String>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let loc = Location::file(path);
    let mut out: Vec<Option<String>> = vec![None; n];
    for (i, line) in text.lines().enumerate() {
        let l = loc.at_line(i as u64 + 1);
        if line.trim().is_empty() {
            continue;
        }
        let v: Value = serde_json::from_str(line)
            .map_err(|e| Error::input(l.clone(), format!("not a JSON object: {e}")))?;
        let index = v.get("index").and_then(Value::as_u64).ok_or_else(|| {
            Error::input(
                l.with_field(Some("index")),
                "missing or not a non-negative integer",
            )
        })? as usize;
        let output = v
            .get("output")
            .and_then(Value::as_str)
            .ok_or_else(|| Error::input(l.with_field(Some("output")), "missing or not a string"))?;
        if index >= n {
            return Err(Error::input(
                l.with_field(Some("index")),
                format!("index {index} is past the dataset's {n} items (indices are 0-based)"),
            ));
        }
        if out[index].is_some() {
            return Err(Error::input(
                l.with_field(Some("index")),
                format!("index {index} appears twice"),
            ));
        }
        out[index] = Some(output.to_string());
    }
    Ok(out.into_iter().map(Option::unwrap_or_default).collect())
}

/// Complete every record's prompt with a generator, `batch` prompts a call.
pub fn generate_outputs(
    g: &dyn Generator,
    ds: &Dataset,
    sampling: &Sampling,
    batch: usize,
) -> Result<Vec<String>> {
    let prompts: Vec<String> = ds
        .records
        .iter()
        .map(|r| prompt_text(&r.objects_on_table, &r.command))
        .collect();
    let mut out = Vec::with_capacity(prompts.len());
    for chunk in prompts.chunks(batch.max(1)) {
        let gens = g.generate(chunk, sampling)?;
        if gens.len() != chunk.len() {
            return Err(Error::Other(format!(
                "the generator returned {} completions for {} prompts",
                gens.len(),
                chunk.len()
            )));
        }
        out.extend(gens.into_iter().map(|g| g.text));
    }
    Ok(out)
}

fn opt(x: Option<f64>) -> Value {
    x.map_or(Value::Null, |v| json!(v))
}

fn rates_json(r: &Rates) -> serde_json::Map<String, Value> {
    let mut m = serde_json::Map::new();
    m.insert("items".into(), json!(r.items));
    m.insert("world_items".into(), json!(r.world_items));
    m.insert("success_rate".into(), opt(r.success_rate));
    m.insert("executable_rate".into(), opt(r.executable_rate));
    m.insert("format_valid_rate".into(), json!(r.format_valid_rate));
    m.insert("grounded_rate".into(), json!(r.grounded_rate));
    m.insert("step_ratio".into(), opt(r.step_ratio));
    m
}

impl Report {
    /// The summary JSON `--json` prints.
    pub fn summary_json(&self, dataset: &Path) -> Value {
        let mut m = serde_json::Map::new();
        m.insert("dataset".into(), json!(dataset.display().to_string()));
        m.extend(rates_json(&self.overall));
        m.insert(
            "families".into(),
            Value::Array(
                self.families
                    .iter()
                    .map(|(f, r)| {
                        let mut x = serde_json::Map::new();
                        x.insert("family".into(), json!(f));
                        x.extend(rates_json(r));
                        Value::Object(x)
                    })
                    .collect(),
            ),
        );
        m.insert("failure_kinds".into(), json!(self.failure_kinds));
        Value::Object(m)
    }

    /// The terminal table: overall and per family.
    pub fn table(&self) -> String {
        let mut t = comfy_table::Table::new();
        t.load_preset(comfy_table::presets::NOTHING);
        t.set_header(vec![
            "family",
            "items",
            "success",
            "executable",
            "format",
            "grounded",
            "step ratio",
        ]);
        let pct = |x: Option<f64>| x.map_or("-".to_string(), |v| format!("{:.1}%", 100.0 * v));
        let row = |name: &str, r: &Rates| {
            vec![
                name.to_string(),
                r.items.to_string(),
                pct(r.success_rate),
                pct(r.executable_rate),
                pct(Some(r.format_valid_rate)),
                pct(Some(r.grounded_rate)),
                r.step_ratio.map_or("-".into(), |v| format!("{v:.2}")),
            ]
        };
        for (f, r) in &self.families {
            t.add_row(row(f, r));
        }
        t.add_row(row("all", &self.overall));
        for i in 1..7 {
            if let Some(c) = t.column_mut(i) {
                c.set_cell_alignment(comfy_table::CellAlignment::Right);
            }
        }
        t.to_string()
    }

    /// Write `summary.json`, `results.jsonl` (one [`ItemResult`] per line),
    /// `families.csv` and `failures.csv` (index, family, reason, output).
    pub fn write(&self, dir: &Path, dataset: &Path, outputs: &[String]) -> Result<()> {
        let mut s = serde_json::to_string_pretty(&self.summary_json(dataset)).expect("json");
        s.push('\n');
        crate::io::write_atomic(&dir.join("summary.json"), s.as_bytes())?;
        let mut r = String::new();
        for it in &self.items {
            r.push_str(&serde_json::to_string(it).expect("json"));
            r.push('\n');
        }
        crate::io::write_atomic(&dir.join("results.jsonl"), r.as_bytes())?;
        let f3 = |x: Option<f64>| x.map_or(String::new(), |v| format!("{v:.4}"));
        let mut c = crate::io::CsvText::new();
        c.row([
            "family",
            "items",
            "world_items",
            "success_rate",
            "executable_rate",
            "format_valid_rate",
            "grounded_rate",
            "step_ratio",
        ]);
        for (f, r) in self
            .families
            .iter()
            .map(|(f, r)| (f.as_str(), r))
            .chain([("all", &self.overall)])
        {
            c.row([
                f.to_string(),
                r.items.to_string(),
                r.world_items.to_string(),
                f3(r.success_rate),
                f3(r.executable_rate),
                f3(Some(r.format_valid_rate)),
                f3(Some(r.grounded_rate)),
                f3(r.step_ratio),
            ]);
        }
        crate::io::write_atomic(&dir.join("families.csv"), c.finish().as_bytes())?;
        let mut f = crate::io::CsvText::new();
        f.row(["index", "family", "reason", "output"]);
        for it in self.items.iter().filter(|i| i.failed()) {
            f.row([
                it.index.to_string().as_str(),
                it.family.as_deref().unwrap_or(""),
                it.reason.as_deref().unwrap_or(""),
                outputs.get(it.index).map_or("", String::as_str),
            ]);
        }
        crate::io::write_atomic(&dir.join("failures.csv"), f.finish().as_bytes())
    }
}

/// What `corplex evaluate` scores (plans from a file or a model) and
/// where the results go.
#[derive(Debug, Clone)]
pub struct EvaluateConfig {
    /// The COST dataset (e.g. `data/world/test.json`).
    pub dataset: PathBuf,
    /// A trained planner: its outputs on every record's prompt are scored.
    pub model: Option<PathBuf>,
    /// Plans from any source: one `{"index": i, "output": "<raw plan text>"}` line per record (0-based).
    pub plans: Option<PathBuf>,
    /// Print the summary as JSON.
    pub json: bool,
    /// Write summary.json, results.jsonl, families.csv and failures.csv here.
    pub out: Option<PathBuf>,
    /// Most new tokens per plan (`--model`).
    pub max_new_tokens: usize,
    /// Prompts per generator call (`--model`).
    pub batch_size: usize,
    /// Grounded decoding (`--model`): plans may name only objects on the table.
    pub grounded: bool,
}

/// Run `corplex evaluate`.
pub fn run(a: &EvaluateConfig) -> Result<()> {
    let ds = Dataset::read(&a.dataset)?;
    let outputs = match (&a.plans, &a.model) {
        (Some(p), _) => read_plans(p, ds.records.len())?,
        (None, Some(dir)) => {
            let g = crate::world::load_planner(dir)?;
            let sampling = Sampling {
                max_new_tokens: a.max_new_tokens,
                grounded: a.grounded,
                ..Sampling::default()
            };
            generate_outputs(g.as_ref(), &ds, &sampling, a.batch_size)?
        }
        (None, None) => return Err(Error::Usage("give --plans FILE or --model DIR".into())),
    };
    let report = evaluate(&ds, &outputs);
    if let Some(dir) = &a.out {
        report.write(dir, &a.dataset, &outputs)?;
    }
    if a.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&report.summary_json(&a.dataset)).expect("json")
        );
    } else {
        println!("{}", report.table());
        if report.overall.world_items == 0 {
            println!(
                "(no item is a tabletop command the world can read: format and grounding only)"
            );
        }
    }
    Ok(())
}
