//! Planning many inputs with a [`Generator`]: the library side of
//! `corplex plan` (its flags and the choice of planner are in `cli::lm`).

use std::io::BufRead as _;

use serde::{Deserialize, Serialize};

use crate::cost::{parse_plan, prompt_text, Dataset, Step};
use crate::error::{Error, Location, Result};
use crate::lm::{Generator, Sampling};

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

/// The inputs of a batch file: a COST dataset (`.json`: every record's
/// objects and command) or JSONL lines `{"objects": [...] or "A, B",
/// "command": "..."}`.
pub fn read_inputs(path: &std::path::Path) -> Result<Vec<(Vec<String>, String)>> {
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
