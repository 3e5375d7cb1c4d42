//! The journal: `DIR/journal.jsonl`, one line per finished request (its key,
//! a hash of the request body, the body, and the server's response or the
//! final error), appended with a single `write` before the response is used.
//!
//! A process killed at any moment leaves at most one partial last line; on
//! `--resume` it is cut off and every complete line with a response answers
//! its key without a request. A key whose request body differs from the
//! journaled one (domain, templates, model or seed changed) is an error.

use std::collections::HashMap;
use std::fs::{File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::error::{Error, Location, Result};

/// One journal line.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Entry {
    /// Deterministic request key (`objects/000`, `commands/w002/05`, `steps/000017`).
    pub key: String,
    /// FNV-1a hash of the request body.
    pub hash: String,
    /// The request body (never the API key, which is a header).
    pub request: Value,
    /// The server's JSON answer, when the request succeeded.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub response: Option<Value>,
    /// Why the request failed after its retries.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    /// Attempts made.
    pub attempts: u32,
}

/// FNV-1a 64 of a request body, hex.
pub fn body_hash(body: &Value) -> String {
    let s = serde_json::to_string(body).expect("JSON serializes");
    let mut h: u64 = 0xcbf29ce484222325;
    for b in s.bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x100000001b3);
    }
    format!("{h:016x}")
}

/// An open journal.
#[derive(Debug)]
pub struct Journal {
    path: PathBuf,
    file: Mutex<File>,
    replay: HashMap<String, (String, Value, u64)>,
    /// Lines read at open.
    pub lines_read: usize,
    /// Bytes of a partial last line that were cut off at open.
    pub cut_bytes: usize,
}

impl Journal {
    /// Open (creating) the journal at `path`. Without `resume`, a journal
    /// that already holds responses for a key starting with one of
    /// `prefixes` is refused, so a fresh run never mixes with an old one.
    pub fn open(path: &Path, resume: bool, prefixes: &[&str]) -> Result<Journal> {
        if let Some(dir) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        }
        let mut replay = HashMap::new();
        let mut lines_read = 0;
        let mut cut_bytes = 0;
        if path.exists() {
            let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
            let complete = bytes.iter().rposition(|&b| b == b'\n').map_or(0, |i| i + 1);
            if complete < bytes.len() {
                cut_bytes = bytes.len() - complete;
                let f = OpenOptions::new()
                    .write(true)
                    .open(path)
                    .map_err(|e| Error::io(path, e))?;
                f.set_len(complete as u64).map_err(|e| Error::io(path, e))?;
                f.sync_all().map_err(|e| Error::io(path, e))?;
            }
            let text = std::str::from_utf8(&bytes[..complete]).map_err(|e| {
                Error::input(Location::file(path), format!("journal is not UTF-8: {e}"))
            })?;
            for (i, line) in text.lines().enumerate() {
                if line.trim().is_empty() {
                    continue;
                }
                lines_read += 1;
                let e: Entry = serde_json::from_str(line).map_err(|e| {
                    Error::input(
                        Location::file(path).at_line(i as u64 + 1),
                        format!("not a journal entry: {e}"),
                    )
                })?;
                if let Some(r) = e.response {
                    if !resume && prefixes.iter().any(|p| e.key.starts_with(p)) {
                        return Err(Error::Usage(format!(
                            "{}: already holds responses for `{}`; pass --resume to continue that run, or choose another --out",
                            path.display(),
                            e.key
                        )));
                    }
                    replay.entry(e.key).or_insert((e.hash, r, i as u64 + 1));
                }
            }
        }
        let file = OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
            .map_err(|e| Error::io(path, e))?;
        Ok(Journal {
            path: path.to_path_buf(),
            file: Mutex::new(file),
            replay,
            lines_read,
            cut_bytes,
        })
    }

    /// The journaled response of `key`, if any; an error when the journaled
    /// request body differs.
    pub fn lookup(&self, key: &str, hash: &str) -> Result<Option<&Value>> {
        match self.replay.get(key) {
            None => Ok(None),
            Some((h, _, line)) if h != hash => Err(Error::Usage(format!(
                "{}:{line}: request `{key}` differs from the journaled one (domain, templates, model, seed or flags changed); resume with the same settings or choose another --out",
                self.path.display()
            ))),
            Some((_, v, _)) => Ok(Some(v)),
        }
    }

    /// Responses available for replay.
    pub fn replayable(&self) -> usize {
        self.replay.len()
    }

    /// Append one entry as a single write (flushed to the OS before return).
    pub fn append(&self, e: &Entry) -> Result<()> {
        let mut line = serde_json::to_string(e).expect("entry serializes");
        line.push('\n');
        let mut f = self.file.lock().unwrap_or_else(|p| p.into_inner());
        f.write_all(line.as_bytes())
            .and_then(|_| f.flush())
            .map_err(|err| Error::io(&self.path, err))
    }

    /// fsync the journal (at the end of each wave and stage).
    pub fn sync(&self) -> Result<()> {
        let f = self.file.lock().unwrap_or_else(|p| p.into_inner());
        f.sync_data().map_err(|e| Error::io(&self.path, e))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn entry(key: &str, ok: bool) -> Entry {
        let request = serde_json::json!({"k": key});
        Entry {
            key: key.into(),
            hash: body_hash(&request),
            request,
            response: ok.then(|| serde_json::json!({"ok": key})),
            error: (!ok).then(|| "boom".to_string()),
            attempts: 1,
        }
    }

    #[test]
    fn partial_last_line_is_cut_and_replay_works() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("journal.jsonl");
        {
            let j = Journal::open(&p, false, &["a"]).unwrap();
            j.append(&entry("a/1", true)).unwrap();
            j.append(&entry("a/2", false)).unwrap();
        }
        let mut bytes = std::fs::read(&p).unwrap();
        let good = bytes.len();
        bytes.extend_from_slice(b"{\"key\":\"a/3\",\"hash\":\"12");
        std::fs::write(&p, &bytes).unwrap();
        // Without --resume a journal with responses for the stage is refused.
        assert!(Journal::open(&p, false, &["a/"]).is_err());
        assert!(Journal::open(&p, false, &["b/"]).is_ok());
        let j = Journal::open(&p, true, &["a/"]).unwrap();
        assert_eq!(std::fs::metadata(&p).unwrap().len() as usize, good);
        assert_eq!(j.replayable(), 1);
        let h = body_hash(&serde_json::json!({"k": "a/1"}));
        assert!(j.lookup("a/1", &h).unwrap().is_some());
        assert!(j.lookup("a/2", "x").unwrap().is_none());
        assert!(j.lookup("a/1", "different").is_err());
        j.append(&entry("a/3", true)).unwrap();
        drop(j);
        let j = Journal::open(&p, true, &[]).unwrap();
        assert_eq!(j.replayable(), 2);
        assert_eq!(j.lines_read, 3);
    }
}
