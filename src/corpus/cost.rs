//! COST `Dataset.json`: one object of parallel lists (`high_instructions`,
//! `steps`, `objects_on_table`, `used_objects`, ...). Two views, chosen by
//! FIELD: `commands` (default) and `steps`. The steps view strips the
//! `Step N.` prefix and the `(ACTION: … | TARGET: …)` suffix unless
//! `--steps-text full`.

use std::path::Path;
use std::sync::OnceLock;

use regex::Regex;
use serde_json::Value;

use crate::corpus::json::peek_start;
use crate::corpus::{emit, open_text, BytesRead, ReadOptions, ReadReport, Sink, StepsText};
use crate::error::{Error, Location, Result};

/// Strip `Step N.` and `(ACTION: … | TARGET: …)` from one step line.
pub fn plain_step(step: &str) -> &str {
    static PREFIX: OnceLock<Regex> = OnceLock::new();
    static SUFFIX: OnceLock<Regex> = OnceLock::new();
    let pre = PREFIX.get_or_init(|| Regex::new(r"(?i)^\s*step\s*\d+\s*[.:)]?\s*").unwrap());
    let suf = SUFFIX.get_or_init(|| Regex::new(r"(?i)\s*\(\s*action\s*:[^()]*\)\s*$").unwrap());
    let s = match pre.find(step) {
        Some(m) => &step[m.end()..],
        None => step,
    };
    match suf.find(s) {
        Some(m) => &s[..m.start()],
        None => s,
    }
}

/// The step lines of one `steps` entry: a list of strings, or one string
/// with a step per line.
fn step_lines(v: &Value) -> Vec<String> {
    match v {
        Value::String(s) => s.lines().map(str::to_string).collect(),
        Value::Array(a) => a.iter().flat_map(step_lines).collect(),
        _ => vec![],
    }
}

/// Read a COST dataset in the given view.
pub fn read(
    path: &Path,
    field: Option<&str>,
    opts: &ReadOptions,
    counter: Option<BytesRead>,
    report: &mut ReadReport,
    sink: &mut Sink<'_>,
) -> Result<()> {
    let view = field.unwrap_or("commands");
    let key = match view {
        "commands" | "high_instructions" => "high_instructions",
        "steps" => "steps",
        other => {
            return Err(Error::Usage(format!(
                "{}: unknown COST view `{other}` (known: commands, steps)",
                path.display()
            )))
        }
    };
    let loc = Location::file(path).with_field(Some(key));
    let mut r = open_text(path, counter)?;
    if peek_start(&mut r, path)?.is_none() {
        return Ok(());
    }
    crate::corpus::json::check_document_size(path, &loc, opts.max_record_bytes)?;
    let v: Value = serde_json::from_reader(r).map_err(|e| {
        Error::input(
            loc.at_line(e.line() as u64),
            format!(
                "malformed JSON at column {}: {}",
                e.column(),
                crate::corpus::json::strip_position(&e)
            ),
        )
    })?;
    let Some(obj) = v.as_object() else {
        return Err(Error::input(
            loc,
            "expected a COST object with parallel lists",
        ));
    };
    let Some(list) = obj.get(key).and_then(Value::as_array) else {
        let keys: Vec<&str> = obj.keys().map(String::as_str).collect();
        return Err(Error::input(
            loc,
            format!("missing or not a list (keys: {})", keys.join(", ")),
        ));
    };
    for entry in list {
        if key == "steps" {
            for s in step_lines(entry) {
                let t = match opts.steps_text {
                    StepsText::Plain => plain_step(&s),
                    StepsText::Full => &s,
                };
                emit(sink, report, t)?;
            }
        } else if let Some(s) = entry.as_str() {
            emit(sink, report, s)?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn strips_step_format() {
        assert_eq!(
            plain_step("Step 1. Pick up the red block (ACTION: PICK | TARGET: Red block)"),
            "Pick up the red block"
        );
        assert_eq!(plain_step("Step 12: wash it"), "wash it");
        assert_eq!(plain_step("no format here"), "no format here");
    }
}
