//! Corpus readers: a spec (`[NAME=]PATH[#FIELD]`) becomes one stream of
//! items, whatever the format.
//!
//! One file per format: [`lines`] (plain text, one item per line, or a regex
//! per line), [`json`] (JSONL and JSON arrays with a dotted field path),
//! [`table`] (CSV and Parquet through polars, TSV streamed), [`lima`] (both LIMA
//! layouts with a role filter), [`cost`] (COST `Dataset.json`, commands or
//! steps), [`conllu`] (the `# text =` lines of CoNLL-U).
//!
//! Readers push items to a sink one at a time, so a corpus is never held in
//! memory whole where the format allows streaming.

pub mod conllu;
pub mod cost;
pub mod fieldpath;
pub mod json;
pub mod lima;
pub mod lines;
#[cfg(feature = "tables")]
pub mod table;
pub mod tfrecord;

use std::fs::File;
use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

use crate::error::{Error, Location, Result};

/// One text item of a corpus, lent to the sink (which copies what it
/// keeps, so readers allocate nothing per item).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Item<'a> {
    /// The text, trimmed, never empty.
    pub text: &'a str,
}

/// File formats corplex reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    /// One item per line (with a FIELD: a regex, group 1 of each match).
    Lines,
    /// One JSON value per line.
    Jsonl,
    /// A JSON array of records (or one object with a FIELD).
    Json,
    /// CSV with a header row.
    Csv,
    /// TSV with a header row.
    Tsv,
    /// Apache Parquet.
    Parquet,
    /// LIMA, Alpaca-style JSON or `{"conversations": [...]}` JSONL.
    Lima,
    /// COST `Dataset.json`.
    Cost,
    /// CoNLL-U (the `# text =` comments are the items).
    Conllu,
    /// TFRecord shards of `tf.train.Example` (RLDS / TFDS releases).
    TfRecord,
}

impl FromStr for Format {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        Ok(match s.to_ascii_lowercase().as_str() {
            "lines" | "txt" | "text" => Format::Lines,
            "jsonl" | "ndjson" => Format::Jsonl,
            "json" => Format::Json,
            "csv" => Format::Csv,
            "tsv" => Format::Tsv,
            "parquet" => Format::Parquet,
            "lima" => Format::Lima,
            "cost" => Format::Cost,
            "conllu" => Format::Conllu,
            "tfrecord" | "rlds" | "tfds" => Format::TfRecord,
            other => {
                return Err(Error::Usage(format!(
                    "unknown format `{other}` (known: lines, jsonl, json, csv, tsv, parquet, lima, cost, conllu, tfrecord)"
                )))
            }
        })
    }
}

/// Which turns of a LIMA conversation are items.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Role {
    /// The user's turns (instructions, prompts).
    User,
    /// The assistant's turns (responses).
    Assistant,
    /// Every turn.
    #[default]
    All,
}

crate::named::command_names!(Role, "LIMA role", {
    User => "user", "The user's turns (instructions, prompts)",
    Assistant => "assistant", "The assistant's turns (responses)",
    All => "all", "Every turn",
});

/// How COST steps are read.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum StepsText {
    /// Strip `Step N.` and the `(ACTION: … | TARGET: …)` suffix.
    #[default]
    Plain,
    /// Keep each step as written.
    Full,
}

crate::named::command_names!(StepsText, "steps text", {
    Plain => "plain", "Strip `Step N.` and the `(ACTION: … | TARGET: …)` suffix",
    Full => "full", "Keep each step as written",
});

/// What one item of an RLDS episode is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Per {
    /// One item per episode (its instruction).
    #[default]
    Episode,
    /// One item per step.
    Step,
}

crate::named::command_names!(Per, "RLDS item", {
    Episode => "episode", "One item per episode (its instruction)",
    Step => "step", "One item per step",
});

/// Options shared by all readers.
#[derive(Debug, Clone)]
pub struct ReadOptions {
    /// Override format detection.
    pub format: Option<Format>,
    /// LIMA turns.
    pub role: Role,
    /// COST steps text.
    pub steps_text: StepsText,
    /// Skip malformed records instead of stopping.
    pub skip_bad: bool,
    /// Longest line or record accepted, in bytes.
    pub max_record_bytes: usize,
    /// TFRecord episodes: one item per episode or per step.
    pub per: Per,
}

impl Default for ReadOptions {
    fn default() -> Self {
        ReadOptions {
            format: None,
            role: Role::All,
            steps_text: StepsText::Plain,
            skip_bad: false,
            max_record_bytes: 16 << 20,
            per: Per::Episode,
        }
    }
}

/// A corpus on the command line: `[NAME=]PATH[,PATH...][#FIELD]`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CorpusSpec {
    /// Name in tables (default: the first file's stem).
    pub name: String,
    /// Files read one after the other as one corpus.
    pub paths: Vec<PathBuf>,
    /// Field path, column, view or regex, depending on the format.
    pub field: Option<String>,
}

impl FromStr for CorpusSpec {
    type Err = Error;
    /// Parse a spec. `=` and `#` are separators unless the whole text is an
    /// existing path.
    fn from_str(spec: &str) -> Result<Self> {
        let exists = |s: &str| Path::new(s).exists();
        let mut rest = spec;
        let mut name = None;
        if !exists(rest) {
            if let Some((n, r)) = rest.split_once('=') {
                if !n.is_empty() && !n.contains(['/', '\\', ',', '#']) {
                    name = Some(n.to_string());
                    rest = r;
                }
            }
        }
        let mut field = None;
        if !exists(rest) {
            if let Some((p, f)) = rest.rsplit_once('#') {
                field = Some(f.to_string());
                rest = p;
            }
        }
        let paths: Vec<PathBuf> = if exists(rest) {
            vec![PathBuf::from(rest)]
        } else {
            rest.split(',')
                .filter(|s| !s.is_empty())
                .map(PathBuf::from)
                .collect()
        };
        if paths.is_empty() {
            return Err(Error::Usage(format!("corpus spec `{spec}` names no file")));
        }
        let name = name.unwrap_or_else(|| {
            paths[0]
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_else(|| "corpus".into())
        });
        Ok(CorpusSpec {
            name,
            paths,
            field: field.filter(|f| !f.is_empty()),
        })
    }
}

/// What a read saw besides the items.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ReadReport {
    /// Items delivered.
    pub items: u64,
    /// Malformed records skipped (`--skip-bad`).
    pub skipped: u64,
    /// Where the first skipped records were.
    pub skipped_at: Vec<String>,
}

impl ReadReport {
    /// Record a skipped record.
    pub fn skip(&mut self, err: &Error) {
        self.skipped += 1;
        if self.skipped_at.len() < 10 {
            self.skipped_at.push(err.to_string());
        }
    }
}

/// The sink that readers push items to.
pub type Sink<'a> = dyn FnMut(Item<'_>) -> Result<()> + 'a;

/// A byte counter shared with a progress bar.
pub type BytesRead = Arc<AtomicU64>;

/// Detect a file's format from its extension (and, for `.json`/`.jsonl`
/// without a field, its content: COST or LIMA).
pub fn detect(path: &Path, field: Option<&str>) -> Result<Format> {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default();
    if name.contains(".tfrecord") || name.ends_with(".tfrec") {
        return Ok(Format::TfRecord);
    }
    let ext = path
        .extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default();
    Ok(match ext.as_str() {
        "jsonl" | "ndjson" => {
            if field.is_none() && sniff(path)?.contains("\"conversations\"") {
                Format::Lima
            } else {
                Format::Jsonl
            }
        }
        "json" => {
            let head = if field.is_none() || matches!(field, Some("commands" | "steps")) {
                sniff(path)?
            } else {
                String::new()
            };
            if head.contains("\"high_instructions\"") {
                Format::Cost
            } else if field.is_none()
                && head.trim_start().starts_with('[')
                && head.contains("\"instruction\"")
                && head.contains("\"output\"")
            {
                Format::Lima
            } else {
                Format::Json
            }
        }
        "csv" => Format::Csv,
        "tsv" | "tab" => Format::Tsv,
        "parquet" | "pq" => Format::Parquet,
        "conllu" => Format::Conllu,
        _ => Format::Lines,
    })
}

/// The first 64 KiB of a file, lossily decoded, for format detection.
fn sniff(path: &Path) -> Result<String> {
    let f = open_file(path)?;
    let mut buf = Vec::with_capacity(65536);
    f.take(65536)
        .read_to_end(&mut buf)
        .map_err(|e| Error::io(path, e))?;
    Ok(String::from_utf8_lossy(&buf).into_owned())
}

/// Open a file for reading with clear errors for missing paths and folders.
pub fn open_file(path: &Path) -> Result<File> {
    let loc = Location::file(path);
    let meta = std::fs::metadata(path).map_err(|e| match e.kind() {
        std::io::ErrorKind::NotFound => Error::input(loc.clone(), "no such file"),
        _ => Error::io(path, e),
    })?;
    if meta.is_dir() {
        return Err(Error::input(loc, "is a directory, not a file"));
    }
    File::open(path).map_err(|e| Error::io(path, e))
}

/// A reader that counts the bytes read into a shared counter.
pub struct Counting<R> {
    inner: R,
    counter: Option<BytesRead>,
}

impl<R: Read> Read for Counting<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.inner.read(buf)?;
        if let Some(c) = &self.counter {
            c.fetch_add(n as u64, Ordering::Relaxed);
        }
        Ok(n)
    }
}

/// Open a text file as a buffered, counted reader.
pub fn open_text(path: &Path, counter: Option<BytesRead>) -> Result<BufReader<Counting<File>>> {
    let f = open_file(path)?;
    Ok(BufReader::with_capacity(
        256 << 10,
        Counting { inner: f, counter },
    ))
}

/// Read one line into `buf` (without the line break), keeping at most
/// `max` bytes. Returns `None` at end of file, `Some(false)` when the line
/// was longer than `max` (the rest is consumed, not stored).
pub fn read_line_bounded<R: BufRead>(
    r: &mut R,
    buf: &mut Vec<u8>,
    max: usize,
) -> std::io::Result<Option<bool>> {
    buf.clear();
    let mut any = false;
    let mut fits = true;
    loop {
        let avail = r.fill_buf()?;
        if avail.is_empty() {
            if buf.len() > max {
                fits = false;
                buf.clear();
            }
            return Ok(if any { Some(fits) } else { None });
        }
        any = true;
        let (chunk, done) = match memchr(b'\n', avail) {
            Some(i) => (&avail[..i], Some(i + 1)),
            None => (avail, None),
        };
        if fits {
            // one byte of slack for the '\r' of a CRLF line end
            if buf.len() + chunk.len() > max.saturating_add(1) {
                fits = false;
                buf.clear();
            } else {
                buf.extend_from_slice(chunk);
            }
        }
        let used = done.unwrap_or(avail.len());
        r.consume(used);
        if done.is_some() {
            if buf.last() == Some(&b'\r') {
                buf.pop();
            }
            if buf.len() > max {
                fits = false;
                buf.clear();
            }
            return Ok(Some(fits));
        }
    }
}

#[inline]
fn memchr(needle: u8, hay: &[u8]) -> Option<usize> {
    hay.iter().position(|&b| b == needle)
}

/// Stop on a NUL byte: the file is binary, not text.
pub fn check_binary(buf: &[u8], loc: &Location, line: u64) -> Result<()> {
    if buf.contains(&0) {
        return Err(Error::input(
            loc.at_line(line),
            "binary data (NUL byte); expected a text file",
        ));
    }
    Ok(())
}

/// Decode one line as UTF-8 (a BOM on line 1 is dropped), naming the line
/// and byte on failure.
pub fn decode_line<'a>(buf: &'a [u8], loc: &Location, line: u64) -> Result<&'a str> {
    let buf = if line == 1 {
        buf.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(buf)
    } else {
        buf
    };
    std::str::from_utf8(buf).map_err(|e| {
        Error::input(
            loc.at_line(line),
            format!("invalid UTF-8 at byte {} of the line", e.valid_up_to() + 1),
        )
    })
}

/// Read text line by line: an over-long line or invalid UTF-8 is a bad
/// record (skipped and reported with `--skip-bad`), a NUL byte stops the
/// read (a binary file). `each(line_number, text, report)` gets every line.
pub fn for_each_line<R: BufRead>(
    r: &mut R,
    path: &Path,
    loc: &Location,
    opts: &ReadOptions,
    report: &mut ReadReport,
    mut each: impl FnMut(u64, &str, &mut ReadReport) -> Result<()>,
) -> Result<()> {
    let mut buf = Vec::new();
    let mut line = 0u64;
    while let Some(fits) =
        read_line_bounded(r, &mut buf, opts.max_record_bytes).map_err(|e| Error::io(path, e))?
    {
        line += 1;
        if !fits {
            let msg = format!(
                "line is longer than the limit of {} bytes (--max-record-bytes)",
                opts.max_record_bytes
            );
            bad(report, opts, Error::input(loc.at_line(line), msg))?;
            continue;
        }
        check_binary(&buf, loc, line)?;
        match decode_line(&buf, loc, line) {
            Ok(text) => each(line, text, report)?,
            Err(e) => bad(report, opts, e)?,
        }
    }
    Ok(())
}

/// Trim an item as Python's `str.strip()` does; `None` when nothing is left.
pub fn clean(text: &str) -> Option<&str> {
    let t = text.trim_matches(crate::text::chars::is_space);
    (!t.is_empty()).then_some(t)
}

/// Push a trimmed, non-empty text to the sink.
pub fn emit(sink: &mut Sink<'_>, report: &mut ReadReport, text: &str) -> Result<()> {
    if let Some(t) = clean(text) {
        report.items += 1;
        sink(Item { text: t })?;
    }
    Ok(())
}

/// Handle a bad record: skip it (recording where) or stop.
pub fn bad(report: &mut ReadReport, opts: &ReadOptions, err: Error) -> Result<()> {
    if opts.skip_bad {
        report.skip(&err);
        Ok(())
    } else {
        Err(err)
    }
}

/// Read every file of a spec, in order, into the sink.
pub fn read_spec(
    spec: &CorpusSpec,
    opts: &ReadOptions,
    counter: Option<BytesRead>,
    sink: &mut Sink<'_>,
) -> Result<ReadReport> {
    let mut report = ReadReport::default();
    for path in expand_globs(&spec.paths)? {
        let path = &path;
        let field = spec.field.as_deref();
        let format = match opts.format {
            Some(f) => f,
            None => detect(path, field)?,
        };
        let c = counter.clone();
        match format {
            Format::Lines => lines::read(path, field, opts, c, &mut report, sink)?,
            Format::Jsonl => json::read_jsonl(path, field, opts, c, &mut report, sink)?,
            Format::Json => json::read_json(path, field, opts, c, &mut report, sink)?,
            #[cfg(feature = "tables")]
            Format::Csv => table::read_csv(path, field, opts, c, &mut report, sink)?,
            #[cfg(feature = "tables")]
            Format::Tsv => table::read_tsv(path, field, opts, c, &mut report, sink)?,
            #[cfg(feature = "tables")]
            Format::Parquet => table::read_parquet(path, field, opts, c, &mut report, sink)?,
            #[cfg(not(feature = "tables"))]
            Format::Csv | Format::Tsv | Format::Parquet => {
                return Err(Error::input(
                    Location::file(path),
                    "CSV, TSV and Parquet corpora need the `tables` feature (this build has none)",
                ))
            }
            Format::Lima => lima::read(path, opts, c, &mut report, sink)?,
            Format::Cost => cost::read(path, field, opts, c, &mut report, sink)?,
            Format::Conllu => conllu::read(path, opts, c, &mut report, sink)?,
            Format::TfRecord => tfrecord::read(path, field, opts, c, &mut report, sink)?,
        }
    }
    Ok(report)
}

/// Expand shard globs (`train.tfrecord-*`): each pattern must match a file.
pub fn expand_globs(paths: &[PathBuf]) -> Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    for p in paths {
        let s = p.to_string_lossy();
        if !s.contains(['*', '?', '[']) || p.exists() {
            out.push(p.clone());
            continue;
        }
        let mut matched: Vec<PathBuf> = glob::glob(&s)
            .map_err(|e| Error::Usage(format!("{s}: bad glob: {e}")))?
            .filter_map(|r| r.ok())
            .filter(|p| p.is_file())
            .collect();
        if matched.is_empty() {
            return Err(Error::input(Location::file(p), "no file matches this glob"));
        }
        matched.sort();
        out.extend(matched);
    }
    Ok(out)
}

/// Total size of a spec's files, globs expanded (for progress bars);
/// missing files count 0.
pub fn total_bytes(spec: &CorpusSpec) -> u64 {
    expand_globs(&spec.paths)
        .unwrap_or_else(|_| spec.paths.clone())
        .iter()
        .filter_map(|p| std::fs::metadata(p).ok())
        .map(|m| m.len())
        .sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spec_parsing() {
        let s: CorpusSpec = "lima=/no/such/lima.json#conversations.0".parse().unwrap();
        assert_eq!(s.name, "lima");
        assert_eq!(s.paths, vec![PathBuf::from("/no/such/lima.json")]);
        assert_eq!(s.field.as_deref(), Some("conversations.0"));
        let s: CorpusSpec = "/x/a.tsv,/x/b.tsv".parse().unwrap();
        assert_eq!((s.name.as_str(), s.paths.len(), s.field), ("a", 2, None));
        let s: CorpusSpec = "cmds=/x/OUT.md#Command= (.*)".parse().unwrap();
        assert_eq!(
            (s.name.as_str(), s.field.as_deref()),
            ("cmds", Some("Command= (.*)"))
        );
    }

    #[test]
    fn total_bytes_sums_glob_matches() {
        let dir = tempfile::tempdir().unwrap();
        for (name, len) in [("a.tfrecord-0", 10), ("a.tfrecord-1", 32), ("b.txt", 5)] {
            std::fs::write(dir.path().join(name), vec![b'x'; len]).unwrap();
        }
        let glob = dir.path().join("a.tfrecord-*");
        let spec: CorpusSpec = glob.to_string_lossy().parse().unwrap();
        assert_eq!(total_bytes(&spec), 42);
        let both = format!("{},{}", glob.display(), dir.path().join("b.txt").display());
        assert_eq!(total_bytes(&both.parse().unwrap()), 47);
        let none: CorpusSpec = dir.path().join("z*").to_string_lossy().parse().unwrap();
        assert_eq!(total_bytes(&none), 0);
    }

    #[test]
    fn bounded_lines() {
        let data = b"short\r\nthis line is long\nend";
        let mut r = &data[..];
        let mut buf = Vec::new();
        assert_eq!(read_line_bounded(&mut r, &mut buf, 8).unwrap(), Some(true));
        assert_eq!(buf, b"short");
        assert_eq!(read_line_bounded(&mut r, &mut buf, 8).unwrap(), Some(false));
        assert_eq!(read_line_bounded(&mut r, &mut buf, 8).unwrap(), Some(true));
        assert_eq!(buf, b"end");
        assert_eq!(read_line_bounded(&mut r, &mut buf, 8).unwrap(), None);
    }
}
