//! JSON Lines and JSON documents with a dotted field path
//! ([`crate::corpus::fieldpath`]). A top-level JSON array is streamed
//! element by element; any other document is read whole and the path is
//! applied to it.

use std::cell::Cell;
use std::io::{BufRead, Read};
use std::path::Path;

use serde::de::{Deserializer, Error as _, SeqAccess, Visitor};
use serde_json::Value;

use crate::corpus::fieldpath::FieldPath;
use crate::corpus::{
    bad, check_binary, emit, for_each_line, open_text, BytesRead, ReadOptions, ReadReport, Sink,
};
use crate::error::{Error, Location, Result};

/// Select the strings of one record, with a clear error for a missing key
/// or an object given without a field.
fn select<'v>(v: &'v Value, path: &FieldPath, loc: &Location) -> Result<Vec<&'v str>> {
    let mut out = Vec::new();
    if path.is_empty() {
        if let Value::Object(m) = v {
            let keys: Vec<&str> = m.keys().map(String::as_str).collect();
            return Err(Error::input(
                loc.clone(),
                format!(
                    "the record is an object; name a field as PATH#FIELD (keys: {})",
                    keys.join(", ")
                ),
            ));
        }
    }
    path.select(v, &mut out)
        .map_err(|m| Error::input(loc.clone(), m.message()))?;
    Ok(out)
}

/// One JSON value per line.
pub fn read_jsonl(
    path: &Path,
    field: Option<&str>,
    opts: &ReadOptions,
    counter: Option<BytesRead>,
    report: &mut ReadReport,
    sink: &mut Sink<'_>,
) -> Result<()> {
    let loc = Location::file(path).with_field(field);
    let fp = FieldPath::parse(field);
    let mut r = open_text(path, counter)?;
    for_each_line(&mut r, path, &loc, opts, report, |line, text, report| {
        if text.trim().is_empty() {
            return Ok(());
        }
        let at = loc.at_line(line);
        let v = match parse_line(text, &at) {
            Ok(v) => v,
            Err(e) => return bad(report, opts, e),
        };
        match select(&v, &fp, &at) {
            Ok(texts) => texts.iter().try_for_each(|t| emit(sink, report, t)),
            Err(e) => bad(report, opts, e),
        }
    })
}

/// Parse one JSON line, naming the column on failure.
pub fn parse_line(text: &str, at: &Location) -> Result<Value> {
    serde_json::from_str(text).map_err(|e| {
        Error::input(
            at.clone(),
            format!(
                "malformed JSON at column {}: {}",
                e.column(),
                strip_position(&e)
            ),
        )
    })
}

/// serde_json's message without its " at line L column C" tail.
pub fn strip_position(e: &serde_json::Error) -> String {
    let s = e.to_string();
    match s.rfind(" at line ") {
        Some(p) => s[..p].to_string(),
        None => s,
    }
}

struct Elements<'a, 'b> {
    each: &'a mut dyn FnMut(u64, Value) -> Result<()>,
    stop: &'b mut Option<Error>,
    /// Where the element being read started, and its number.
    bound: &'b Bound,
}

/// The byte budget of one array element (`--max-record-bytes`), shared by
/// the element visitor and a [`Limited`] reader.
#[derive(Default)]
struct Bound {
    /// Bytes read so far.
    pos: Cell<u64>,
    /// `pos` where the current element started.
    start: Cell<u64>,
    /// The current element (1-based).
    record: Cell<u64>,
    /// Set when an element ran over the budget.
    over: Cell<bool>,
}

/// A reader that fails once the current element of a [`Bound`] is longer
/// than `max` bytes, so an over-long record is never held whole.
struct Limited<'b, R> {
    inner: R,
    bound: &'b Bound,
    max: u64,
}

impl<R: Read> Read for Limited<'_, R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let b = self.bound;
        let used = b.pos.get() - b.start.get();
        if used > self.max {
            b.over.set(true);
            return Err(std::io::Error::other("record over --max-record-bytes"));
        }
        // never read past the budget, so the check above sees every byte
        if buf.is_empty() {
            return Ok(0);
        }
        let room = (self.max - used).saturating_add(1).min(buf.len() as u64) as usize;
        let n = self.inner.read(&mut buf[..room])?;
        b.pos.set(b.pos.get() + n as u64);
        Ok(n)
    }
}

impl<'de> Visitor<'de> for Elements<'_, '_> {
    type Value = ();
    fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.write_str("a JSON array")
    }
    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<(), A::Error> {
        let mut i = 0u64;
        loop {
            self.bound.start.set(self.bound.pos.get());
            self.bound.record.set(i + 1);
            let Some(v) = seq.next_element::<Value>()? else {
                break;
            };
            i += 1;
            if let Err(e) = (self.each)(i, v) {
                *self.stop = Some(e);
                return Err(A::Error::custom("stopped by the reader"));
            }
        }
        Ok(())
    }
}

/// Files up to this size are read into memory and parsed from the buffer
/// (serde_json parses a slice several times faster than a reader); larger
/// ones are streamed.
const SLURP_MAX: u64 = 16 << 20;

/// The whole array through `elements`, then nothing but whitespace.
fn drive<'de, R: serde_json::de::Read<'de>>(
    mut de: serde_json::Deserializer<R>,
    elements: Elements<'_, '_>,
) -> serde_json::Result<()> {
    de.deserialize_seq(elements)?;
    de.end()
}

/// Stream the elements of a top-level JSON array read from `path` (through
/// `reader`) to `each(record, value)`; a small file is parsed from memory.
/// An element longer than `max` bytes stops the read (the array cannot be
/// resynchronised after it), naming the record.
pub fn stream_array<R: Read>(
    mut reader: R,
    path: &Path,
    loc: &Location,
    max: usize,
    each: &mut dyn FnMut(u64, Value) -> Result<()>,
) -> Result<()> {
    let mut stop = None;
    let bound = Bound::default();
    let elements = Elements {
        each,
        stop: &mut stop,
        bound: &bound,
    };
    let len = std::fs::metadata(path).map(|m| m.len()).ok();
    let res = match len {
        // no element of a file within the limit can exceed it
        Some(n) if n <= SLURP_MAX && n <= max as u64 => {
            let mut buf = Vec::with_capacity(n as usize);
            reader
                .read_to_end(&mut buf)
                .map_err(|e| Error::io(path, e))?;
            drive(serde_json::Deserializer::from_slice(&buf), elements)
        }
        _ => {
            let limited = Limited {
                inner: reader,
                bound: &bound,
                max: max as u64,
            };
            drive(serde_json::Deserializer::from_reader(limited), elements)
        }
    };
    if let Some(e) = stop {
        return Err(e);
    }
    if bound.over.get() {
        return Err(Error::input(
            loc.at_record(bound.record.get()),
            format!("record is longer than the limit of {max} bytes (--max-record-bytes)"),
        ));
    }
    res.map_err(|e| {
        Error::input(
            loc.at_line(e.line() as u64),
            format!(
                "malformed JSON at column {}: {}",
                e.column(),
                strip_position(&e)
            ),
        )
    })
}

/// The first non-whitespace byte of a buffered reader (after a BOM).
pub fn peek_start<R: BufRead>(r: &mut R, path: &Path) -> Result<Option<u8>> {
    // Only a BOM is consumed, so parsers still count every line; a buffer
    // holding nothing but whitespace (256 KiB of it) is skipped.
    loop {
        let buf = r.fill_buf().map_err(|e| Error::io(path, e))?;
        if buf.is_empty() {
            return Ok(None);
        }
        check_binary(&buf[..buf.len().min(8192)], &Location::file(path), 1)?;
        if buf.starts_with(b"\xEF\xBB\xBF") {
            r.consume(3);
            continue;
        }
        match buf.iter().position(|b| !b.is_ascii_whitespace()) {
            Some(i) => return Ok(Some(buf[i])),
            None => {
                let n = buf.len();
                r.consume(n);
            }
        }
    }
}

/// A document read whole is one record: one longer than `max` bytes
/// (`--max-record-bytes`) is an error before it is read.
pub fn check_document_size(path: &Path, loc: &Location, max: usize) -> Result<()> {
    let len = std::fs::metadata(path)
        .map_err(|e| Error::io(path, e))?
        .len();
    if len > max as u64 {
        return Err(Error::input(
            loc.clone(),
            format!(
                "the document ({len} bytes, read whole as one record) is longer than the limit of {max} bytes (--max-record-bytes)"
            ),
        ));
    }
    Ok(())
}

/// A JSON document: an array is streamed, records selected by the path;
/// anything else is parsed whole and the path applied to it.
pub fn read_json(
    path: &Path,
    field: Option<&str>,
    opts: &ReadOptions,
    counter: Option<BytesRead>,
    report: &mut ReadReport,
    sink: &mut Sink<'_>,
) -> Result<()> {
    let loc = Location::file(path).with_field(field);
    let fp = FieldPath::parse(field);
    let mut r = open_text(path, counter)?;
    match peek_start(&mut r, path)? {
        None => Ok(()),
        Some(b'[') => stream_array(r, path, &loc, opts.max_record_bytes, &mut |i, v| {
            let at = loc.at_record(i);
            match select(&v, &fp, &at) {
                Ok(texts) => {
                    for t in texts {
                        emit(sink, report, t)?;
                    }
                    Ok(())
                }
                Err(e) => bad(report, opts, e),
            }
        }),
        Some(_) => {
            check_document_size(path, &loc, opts.max_record_bytes)?;
            let v: Value = serde_json::from_reader(r).map_err(|e| {
                Error::input(
                    loc.at_line(e.line() as u64),
                    format!(
                        "malformed JSON at column {}: {}",
                        e.column(),
                        strip_position(&e)
                    ),
                )
            })?;
            for t in select(&v, &fp, &loc)? {
                emit(sink, report, t)?;
            }
            Ok(())
        }
    }
}
