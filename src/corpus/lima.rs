//! LIMA in both layouts, with a role filter:
//! - Alpaca-style JSON array (`instruction`, `input`, `output`, `history`
//!   = earlier `[user, assistant]` pairs), as LLaMA-Factory ships it;
//! - the original JSONL, one `{"conversations": [user, assistant, ...]}`
//!   per line.

use std::path::Path;

use serde_json::Value;

use crate::corpus::json::{parse_line, peek_start, stream_array};
use crate::corpus::{
    bad, emit, for_each_line, open_text, BytesRead, ReadOptions, ReadReport, Role, Sink,
};
use crate::error::{Error, Location, Result};

fn keys(v: &Value) -> String {
    match v {
        Value::Object(m) => m.keys().cloned().collect::<Vec<_>>().join(", "),
        _ => "none: not an object".into(),
    }
}

/// The turns of one Alpaca-style record, as (is_user, text).
fn alpaca_turns(v: &Value, loc: &Location) -> Result<Vec<(bool, String)>> {
    let get = |k: &str| v.get(k).and_then(Value::as_str);
    let Some(instruction) = get("instruction") else {
        return Err(Error::input(
            loc.with_field(Some("instruction")),
            format!("missing or not a string (keys: {})", keys(v)),
        ));
    };
    let Some(output) = get("output") else {
        return Err(Error::input(
            loc.with_field(Some("output")),
            format!("missing or not a string (keys: {})", keys(v)),
        ));
    };
    let mut turns = Vec::new();
    if let Some(h) = v.get("history").and_then(Value::as_array) {
        for pair in h {
            let p = pair.as_array().map(|a| a.as_slice()).unwrap_or(&[]);
            for (k, t) in p.iter().enumerate() {
                if let Some(t) = t.as_str() {
                    turns.push((k % 2 == 0, t.to_string()));
                }
            }
        }
    }
    let user = match get("input") {
        Some(i) if !i.trim().is_empty() => format!("{instruction}\n{i}"),
        _ => instruction.to_string(),
    };
    turns.push((true, user));
    turns.push((false, output.to_string()));
    Ok(turns)
}

/// The turns of one `{"conversations": [...]}` record.
fn conversation_turns(v: &Value, loc: &Location) -> Result<Vec<(bool, String)>> {
    let Some(c) = v.get("conversations").and_then(Value::as_array) else {
        return Err(Error::input(
            loc.with_field(Some("conversations")),
            format!("missing or not a list (keys: {})", keys(v)),
        ));
    };
    Ok(c.iter()
        .enumerate()
        .filter_map(|(k, t)| t.as_str().map(|t| (k % 2 == 0, t.to_string())))
        .collect())
}

fn keep(role: Role, is_user: bool) -> bool {
    match role {
        Role::All => true,
        Role::User => is_user,
        Role::Assistant => !is_user,
    }
}

/// Read a LIMA file in either layout.
pub fn read(
    path: &Path,
    opts: &ReadOptions,
    counter: Option<BytesRead>,
    report: &mut ReadReport,
    sink: &mut Sink<'_>,
) -> Result<()> {
    let loc = Location::file(path);
    let mut r = open_text(path, counter)?;
    match peek_start(&mut r, path)? {
        None => Ok(()),
        Some(b'[') => {
            stream_array(
                r,
                path,
                &loc,
                opts.max_record_bytes,
                &mut |i, v| match alpaca_turns(&v, &loc.at_record(i)) {
                    Ok(turns) => {
                        for (u, t) in turns {
                            if keep(opts.role, u) {
                                emit(sink, report, &t)?;
                            }
                        }
                        Ok(())
                    }
                    Err(e) => bad(report, opts, e),
                },
            )
        }
        Some(_) => for_each_line(&mut r, path, &loc, opts, report, |line, text, report| {
            if text.trim().is_empty() {
                return Ok(());
            }
            let at = loc.at_line(line);
            match parse_line(text, &at).and_then(|v| conversation_turns(&v, &at)) {
                Ok(turns) => turns
                    .iter()
                    .filter(|(u, _)| keep(opts.role, *u))
                    .try_for_each(|(_, t)| emit(sink, report, t)),
                Err(e) => bad(report, opts, e),
            }
        }),
    }
}
