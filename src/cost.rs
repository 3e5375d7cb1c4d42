//! The COST record: the one type that generation, the symbolic world,
//! training, planning and evaluation share.
//!
//! A record is one command with the objects in front of the robot and its
//! numbered action steps `Step k. <text> (ACTION: <action> | TARGET: <targets>)`.
//! A dataset is a list of records plus the domain's place and object list;
//! on disk it is either the study's `Dataset.json` layout (one object of
//! parallel lists) or a JSONL with one [`Record`] per line.
//!
//! The language-model text of a record is [`training_text`]:
//! `<|sos|>Objects= ['A', 'B']\nCommand= …\nAction Step= \nStep 1. …\n…<|eos|>`;
//! a planner is prompted with [`prompt_text`] (the same text up to and
//! including `Action Step= \n`).

use std::fmt::Write as _;
use std::path::Path;

use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::error::{Error, Location, Result};

/// Start-of-sequence token of the training text.
pub const SOS: &str = "<|sos|>";
/// End-of-sequence token of the training text.
pub const EOS: &str = "<|eos|>";
/// Padding token.
pub const PAD: &str = "<|pad|>";

/// One action step.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Step {
    /// 1-based step number.
    pub index: usize,
    /// The step's words, without the `Step k.` prefix and the `(ACTION …)` suffix.
    pub text: String,
    /// The action (upper case as written by the study: `PICK`, `PLACE`, …).
    pub action: String,
    /// The targets, split on `,`.
    pub targets: Vec<String>,
}

impl Step {
    /// The step in the study's line format.
    pub fn line(&self) -> String {
        format!(
            "Step {}. {} (ACTION: {} | TARGET: {})",
            self.index,
            self.text,
            self.action,
            self.targets.join(", ")
        )
    }
}

/// Why a step line could not be parsed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum StepError {
    /// The line does not start with `Step k.`.
    NoNumber,
    /// The `(ACTION: … | TARGET: …)` suffix is missing.
    NoAction,
    /// The suffix has an action but no `TARGET:` part.
    NoTarget,
    /// Nothing but the number and the suffix.
    EmptyText,
}

impl StepError {
    /// A short reason, for drop counts and failure tables.
    pub fn reason(self) -> &'static str {
        match self {
            StepError::NoNumber => "step without `Step k.` number",
            StepError::NoAction => "step without `(ACTION: … | TARGET: …)`",
            StepError::NoTarget => "step without TARGET",
            StepError::EmptyText => "step with empty text",
        }
    }
}

/// Parse one line `Step k. <text> (ACTION: <a> | TARGET: <t1>, <t2>)`.
///
/// Case-insensitive in the keywords, tolerant of `Step k:` / `Step k)` and
/// extra spaces; the action is returned as written (trimmed).
pub fn parse_step(line: &str) -> std::result::Result<Step, StepError> {
    let s = line.trim();
    let lower = s.to_ascii_lowercase();
    if !lower.starts_with("step") {
        return Err(StepError::NoNumber);
    }
    let rest = s[4..].trim_start();
    let digits = rest.bytes().take_while(u8::is_ascii_digit).count();
    if digits == 0 {
        return Err(StepError::NoNumber);
    }
    let index: usize = rest[..digits].parse().map_err(|_| StepError::NoNumber)?;
    let mut rest = rest[digits..].trim_start();
    if let Some(r) = rest.strip_prefix(['.', ':', ')']) {
        rest = r.trim_start();
    }
    // The suffix: the last `(` that opens `ACTION:`.
    let rl = rest.to_ascii_lowercase();
    let Some(open) = rl.rfind("(action") else {
        return Err(StepError::NoAction);
    };
    let text = rest[..open].trim().to_string();
    let inner = rest[open + 1..].trim_end();
    let inner = inner.strip_suffix(')').unwrap_or(inner);
    let inner = inner.trim_end_matches('.').trim();
    let il = inner.to_ascii_lowercase();
    let after_action = il["action".len()..].trim_start();
    let Some(after_colon) = after_action.strip_prefix(':') else {
        return Err(StepError::NoAction);
    };
    let offset = inner.len() - after_colon.len();
    let body = &inner[offset..];
    let bl = body.to_ascii_lowercase();
    let Some(tpos) = bl.find("target") else {
        return Err(StepError::NoTarget);
    };
    let action = body[..tpos].trim().trim_end_matches('|').trim().to_string();
    let tail = body[tpos + "target".len()..].trim_start();
    let tail = tail.strip_prefix(['s', 'S']).unwrap_or(tail).trim_start();
    let Some(tail) = tail.strip_prefix(':') else {
        return Err(StepError::NoTarget);
    };
    if action.is_empty() {
        return Err(StepError::NoAction);
    }
    let targets: Vec<String> = tail
        .split(',')
        .map(|t| t.trim().to_string())
        .filter(|t| !t.is_empty())
        .collect();
    if targets.is_empty() {
        return Err(StepError::NoTarget);
    }
    if text.is_empty() {
        return Err(StepError::EmptyText);
    }
    Ok(Step {
        index,
        text,
        action,
        targets,
    })
}

/// Parse a whole plan (one step per line; blank lines and lines before the
/// first `Step` ignored). Returns the steps parsed and, for each line that
/// looked like a step but failed, its 1-based line number and the reason.
pub fn parse_plan(text: &str) -> (Vec<Step>, Vec<(usize, StepError)>) {
    let mut steps = Vec::new();
    let mut bad = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let t = line.trim();
        if t.is_empty() {
            continue;
        }
        match parse_step(t) {
            Ok(s) => steps.push(s),
            Err(StepError::NoNumber) if steps.is_empty() && bad.is_empty() => continue,
            Err(e) => bad.push((i + 1, e)),
        }
    }
    (steps, bad)
}

/// One command with its context and plan.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Record {
    /// The objects in front of the robot (used objects plus distractors).
    pub objects_on_table: Vec<String>,
    /// The objects the command needs.
    #[serde(default)]
    pub used_objects: Vec<String>,
    /// The high-level command.
    pub command: String,
    /// The plan.
    #[serde(default)]
    pub steps: Vec<Step>,
    /// The command family, where the source knows it (the symbolic world does).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub family: Option<String>,
}

/// A dataset: the domain's place and object list plus the records.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Dataset {
    /// The domain (`tabletop`, `kitchen`, …).
    pub place: String,
    /// Every object of the domain.
    pub objects: Vec<String>,
    /// The records.
    pub records: Vec<Record>,
}

/// Python-style list of quoted strings: `['A', 'B']`, as the study writes it.
pub fn python_list(items: &[String]) -> String {
    let mut s = String::from("[");
    for (i, it) in items.iter().enumerate() {
        if i > 0 {
            s.push_str(", ");
        }
        if it.contains('\'') && !it.contains('"') {
            let _ = write!(s, "\"{it}\"");
        } else {
            let _ = write!(s, "'{}'", it.replace('\'', "\\'"));
        }
    }
    s.push(']');
    s
}

/// The planner prompt: `<|sos|>Objects= [...]\nCommand= ...\nAction Step= \n`.
pub fn prompt_text(objects: &[String], command: &str) -> String {
    format!(
        "{SOS}Objects= {}\nCommand= {}\nAction Step= \n",
        python_list(objects),
        command.trim()
    )
}

/// Parse a Python-style list of quoted strings (`['A', "B's"]`), as the
/// study writes objects lists.
pub fn parse_python_list(text: &str) -> Option<Vec<String>> {
    let t = text.trim();
    let inner = t.strip_prefix('[')?.strip_suffix(']')?;
    let mut out = Vec::new();
    let mut chars = inner.chars().peekable();
    loop {
        while chars.peek().is_some_and(|c| c.is_whitespace() || *c == ',') {
            chars.next();
        }
        let Some(q) = chars.next() else { break };
        if q != '\'' && q != '"' {
            return None;
        }
        let mut s = String::new();
        loop {
            match chars.next()? {
                '\\' => s.push(chars.next()?),
                c if c == q => break,
                c => s.push(c),
            }
        }
        out.push(s.trim().to_string());
    }
    Some(out)
}

/// The objects list and command of a planner prompt
/// (`<|sos|>Objects= [...]\nCommand= ...\nAction Step= \n`; the `<|sos|>` and
/// the `Action Step=` line are optional).
pub fn parse_prompt(prompt: &str) -> Option<(Vec<String>, String)> {
    let mut objects = None;
    let mut command = None;
    for line in prompt.lines() {
        let l = line.trim().trim_start_matches(SOS).trim();
        if let Some(rest) = strip_key(l, "objects") {
            objects = parse_python_list(rest);
        } else if let Some(rest) = strip_key(l, "command") {
            command = Some(rest.trim().to_string());
        }
    }
    Some((objects?, command?))
}

fn strip_key<'a>(line: &'a str, key: &str) -> Option<&'a str> {
    let head = line.get(..key.len())?;
    if !head.eq_ignore_ascii_case(key) {
        return None;
    }
    line[key.len()..].trim_start().strip_prefix(['=', ':'])
}

/// The full training text of a record (prompt, step lines, `<|eos|>`).
pub fn training_text(r: &Record) -> String {
    let mut s = prompt_text(&r.objects_on_table, &r.command);
    let n = r.steps.len();
    for (i, st) in r.steps.iter().enumerate() {
        s.push_str(&st.line());
        if i + 1 < n {
            s.push('\n');
        }
    }
    s.push_str(EOS);
    s
}

impl Dataset {
    /// The study's `Dataset.json` layout: parallel lists.
    pub fn to_study_json(&self) -> Value {
        let mut m = serde_json::Map::new();
        m.insert("place".into(), Value::String(self.place.clone()));
        m.insert("objects".into(), serde_json::json!(self.objects));
        let list = |f: &dyn Fn(&Record) -> Value| -> Value {
            Value::Array(self.records.iter().map(f).collect())
        };
        m.insert(
            "high_instructions".into(),
            list(&|r| Value::String(r.command.clone())),
        );
        m.insert(
            "steps".into(),
            list(&|r| serde_json::json!(r.steps.iter().map(Step::line).collect::<Vec<_>>())),
        );
        m.insert(
            "used_objects".into(),
            list(&|r| serde_json::json!(r.used_objects)),
        );
        m.insert(
            "objects_on_table".into(),
            list(&|r| serde_json::json!(r.objects_on_table)),
        );
        if self.records.iter().any(|r| r.family.is_some()) {
            m.insert(
                "families".into(),
                list(&|r| serde_json::json!(r.family.clone().unwrap_or_default())),
            );
        }
        Value::Object(m)
    }

    /// Write `Dataset.json` atomically (pretty, deterministic).
    pub fn write_study_json(&self, path: &Path) -> Result<()> {
        let mut s = serde_json::to_string_pretty(&self.to_study_json())
            .map_err(|e| Error::Other(format!("{}: {e}", path.display())))?;
        s.push('\n');
        crate::io::write_atomic(path, s.as_bytes())
    }

    /// Write one [`Record`] per line, atomically.
    pub fn write_jsonl(&self, path: &Path) -> Result<()> {
        let mut s = String::new();
        for r in &self.records {
            s.push_str(&serde_json::to_string(r).expect("records serialize"));
            s.push('\n');
        }
        crate::io::write_atomic(path, s.as_bytes())
    }

    /// Read a dataset: the study's `Dataset.json` layout, or a JSONL of
    /// [`Record`]s (`.jsonl`), chosen by content.
    pub fn read(path: &Path) -> Result<Dataset> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        let first = text.trim_start();
        let loc = Location::file(path);
        let is_jsonl = path.extension().is_some_and(|e| e == "jsonl")
            || (first.starts_with('{') && first.lines().nth(1).is_some_and(|l| l.starts_with('{')));
        if is_jsonl {
            let mut records = Vec::new();
            for (i, line) in text.lines().enumerate() {
                if line.trim().is_empty() {
                    continue;
                }
                let r: Record = serde_json::from_str(line).map_err(|e| {
                    Error::input(loc.at_line(i as u64 + 1), format!("not a COST record: {e}"))
                })?;
                records.push(r);
            }
            let mut objects: Vec<String> = Vec::new();
            for r in &records {
                for o in &r.objects_on_table {
                    if !objects.contains(o) {
                        objects.push(o.clone());
                    }
                }
            }
            return Ok(Dataset {
                place: String::new(),
                objects,
                records,
            });
        }
        let v: Value = serde_json::from_str(&text).map_err(|e| {
            Error::input(
                loc.at_line(e.line() as u64),
                format!("malformed JSON at column {}: {e}", e.column()),
            )
        })?;
        Self::from_study_json(&v, path)
    }

    /// Parse the study's parallel-list layout.
    pub fn from_study_json(v: &Value, path: &Path) -> Result<Dataset> {
        let loc = Location::file(path);
        let obj = v.as_object().ok_or_else(|| {
            Error::input(loc.clone(), "expected a COST object with parallel lists")
        })?;
        let strings = |v: &Value, field: &str, rec: usize| -> Result<Vec<String>> {
            match v {
                Value::Array(a) => a
                    .iter()
                    .map(|x| {
                        x.as_str().map(str::to_string).ok_or_else(|| {
                            Error::input(
                                loc.at_record(rec as u64 + 1).with_field(Some(field)),
                                "expected a list of strings",
                            )
                        })
                    })
                    .collect(),
                Value::String(s) => Ok(s.lines().map(str::to_string).collect()),
                Value::Null => Ok(vec![]),
                _ => Err(Error::input(
                    loc.at_record(rec as u64 + 1).with_field(Some(field)),
                    "expected a list of strings",
                )),
            }
        };
        let cmds = obj
            .get("high_instructions")
            .and_then(Value::as_array)
            .ok_or_else(|| {
                Error::input(
                    loc.with_field(Some("high_instructions")),
                    "missing or not a list",
                )
            })?;
        let col = |key: &str| -> Result<Option<&Vec<Value>>> {
            match obj.get(key) {
                None => Ok(None),
                Some(Value::Array(a)) if a.len() == cmds.len() => Ok(Some(a)),
                Some(Value::Array(a)) => Err(Error::input(
                    loc.with_field(Some(key)),
                    format!(
                        "has {} entries but high_instructions has {}",
                        a.len(),
                        cmds.len()
                    ),
                )),
                Some(_) => Err(Error::input(loc.with_field(Some(key)), "not a list")),
            }
        };
        let steps = col("steps")?;
        let used = col("used_objects")?;
        let table = col("objects_on_table")?;
        let fams = col("families")?;
        let mut records = Vec::with_capacity(cmds.len());
        for (i, c) in cmds.iter().enumerate() {
            let command = c
                .as_str()
                .ok_or_else(|| {
                    Error::input(
                        loc.at_record(i as u64 + 1)
                            .with_field(Some("high_instructions")),
                        "expected a string",
                    )
                })?
                .to_string();
            let mut plan = Vec::new();
            if let Some(s) = steps {
                for line in strings(&s[i], "steps", i)? {
                    let step = parse_step(&line).map_err(|e| {
                        Error::input(
                            loc.at_record(i as u64 + 1).with_field(Some("steps")),
                            format!("{}: {line:?}", e.reason()),
                        )
                    })?;
                    plan.push(step);
                }
            }
            records.push(Record {
                objects_on_table: match table {
                    Some(t) => strings(&t[i], "objects_on_table", i)?,
                    None => vec![],
                },
                used_objects: match used {
                    Some(u) => strings(&u[i], "used_objects", i)?,
                    None => vec![],
                },
                command,
                steps: plan,
                family: fams
                    .and_then(|f| f[i].as_str())
                    .filter(|s| !s.is_empty())
                    .map(str::to_string),
            });
        }
        Ok(Dataset {
            place: obj
                .get("place")
                .and_then(Value::as_str)
                .unwrap_or_default()
                .to_string(),
            objects: match obj.get("objects") {
                Some(v) => strings(v, "objects", 0)?,
                None => vec![],
            },
            records,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_study_steps() {
        let s = parse_step(
            "Step 2. PLACE the red circle block at the BOTTOM of the table. (ACTION: PLACE | TARGET: BOTTOM OF THE TABLE)",
        )
        .unwrap();
        assert_eq!(s.index, 2);
        assert_eq!(s.action, "PLACE");
        assert_eq!(s.targets, vec!["BOTTOM OF THE TABLE"]);
        assert_eq!(
            s.text,
            "PLACE the red circle block at the BOTTOM of the table."
        );
        let k = parse_step("Step 3: Cut the bread (ACTION: Cut | TARGET: bread, knife)").unwrap();
        assert_eq!(k.targets, vec!["bread", "knife"]);
        assert_eq!(parse_step("Step 1. pick it"), Err(StepError::NoAction));
        assert_eq!(
            parse_step("Step 1. pick it (ACTION: PICK)"),
            Err(StepError::NoTarget)
        );
        assert_eq!(parse_step("pick it"), Err(StepError::NoNumber));
    }

    #[test]
    fn round_trips_study_layout() {
        let r = Record {
            objects_on_table: vec!["Red bowl".into(), "Red cube".into()],
            used_objects: vec!["Red cube".into()],
            command: "Put the red cube in the red bowl.".into(),
            steps: vec![
                parse_step("Step 1. Pick up the red cube. (ACTION: PICK | TARGET: RED CUBE)")
                    .unwrap(),
                parse_step("Step 2. Place it in the red bowl. (ACTION: PLACE | TARGET: RED BOWL)")
                    .unwrap(),
            ],
            family: None,
        };
        let d = Dataset {
            place: "tabletop".into(),
            objects: vec!["Red bowl".into(), "Red cube".into()],
            records: vec![r.clone()],
        };
        let back = Dataset::from_study_json(&d.to_study_json(), Path::new("x")).unwrap();
        assert_eq!(back, d);
        let t = training_text(&r);
        assert_eq!(
            t,
            "<|sos|>Objects= ['Red bowl', 'Red cube']\nCommand= Put the red cube in the red bowl.\nAction Step= \nStep 1. Pick up the red cube. (ACTION: PICK | TARGET: RED CUBE)\nStep 2. Place it in the red bowl. (ACTION: PLACE | TARGET: RED BOWL)<|eos|>"
        );
    }
}
