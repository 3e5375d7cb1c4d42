//! Tables: CSV and TSV (header row) and Apache Parquet. FIELD names the
//! column (or gives its 0-based index); without it, a column named `text`,
//! `instruction` or `sentence`, else the last one.
//!
//! CSV follows RFC 4180 quoting and is read with polars. TSV
//! (IANA `text/tab-separated-values`) has no quoting or escapes — a field
//! cannot hold a tab or a line break, and quotes are text — so it is
//! streamed line by line here: bounded memory, a bad line named by number,
//! and analysis starts while the file is still being read. Parquet files
//! are read with polars in row slices, so memory stays bounded.

use std::io::Read;
use std::path::Path;
use std::sync::atomic::Ordering;
use std::sync::Arc;

use polars::prelude::*;

use crate::corpus::{
    bad, check_binary, emit, for_each_line, open_file, open_text, BytesRead, ReadOptions,
    ReadReport, Sink,
};
use crate::error::{Error, Location, Result};

/// Rows per Parquet slice.
const PARQUET_SLICE: usize = 65_536;

fn pick_column(names: &[String], field: Option<&str>, loc: &Location) -> Result<String> {
    if let Some(f) = field {
        if names.iter().any(|n| n == f) {
            return Ok(f.to_string());
        }
        if let Ok(i) = f.parse::<usize>() {
            if let Some(n) = names.get(i) {
                return Ok(n.clone());
            }
        }
        return Err(Error::input(
            loc.clone(),
            format!("no column `{f}` (columns: {})", names.join(", ")),
        ));
    }
    for c in ["text", "instruction", "sentence"] {
        if names.iter().any(|n| n == c) {
            return Ok(c.to_string());
        }
    }
    names
        .last()
        .cloned()
        .ok_or_else(|| Error::input(loc.clone(), "the table has no columns"))
}

fn polars_err(loc: &Location, e: PolarsError) -> Error {
    // polars' messages run over several lines of advice: keep the first
    let msg = e.to_string();
    let first = msg
        .lines()
        .find(|l| !l.trim().is_empty())
        .unwrap_or("unknown error");
    // and at most 200 characters of it (polars quotes whole fields)
    let first = first.trim();
    let short = match first.char_indices().nth(200) {
        Some((i, _)) => format!("{}…", &first[..i]),
        None => first.to_string(),
    };
    Error::input(loc.clone(), format!("cannot read the table: {short}"))
}

/// A polars error on a CSV file: the record whose quoting is malformed
/// when there is one (polars does not say which), else polars' message.
fn csv_err(path: &Path, loc: &Location, e: PolarsError) -> Error {
    let scan = open_file(path)
        .and_then(|f| check_csv_records(std::io::BufReader::new(f), loc, usize::MAX, true));
    match scan {
        Err(located @ Error::Input { .. }) => located,
        _ => polars_err(loc, e),
    }
}

/// A row without a value in the column is no item; with `--skip-bad` it
/// is reported.
fn null_cell(report: &mut ReadReport, opts: &ReadOptions, at: Location) {
    if opts.skip_bad {
        report.skip(&Error::input(at, "empty (null) cell"));
    }
}

fn emit_column(
    df: &DataFrame,
    col: &str,
    loc: &Location,
    first_record: u64,
    opts: &ReadOptions,
    report: &mut ReadReport,
    sink: &mut Sink<'_>,
) -> Result<()> {
    let s = df.column(col).map_err(|e| polars_err(loc, e))?;
    let s = s.cast(&DataType::String).map_err(|e| polars_err(loc, e))?;
    let ca = s.str().map_err(|e| polars_err(loc, e))?;
    for (i, v) in ca.iter().enumerate() {
        let at = || loc.at_record(first_record + i as u64);
        match v {
            Some(t) if t.len() > opts.max_record_bytes => {
                let msg = format!(
                    "cell of {} bytes is longer than the limit of {} bytes (--max-record-bytes)",
                    t.len(),
                    opts.max_record_bytes
                );
                bad(report, opts, Error::input(at(), msg))?
            }
            Some(t) => emit(sink, report, t)?,
            None => null_cell(report, opts, at()),
        }
    }
    Ok(())
}

/// Check that no CSV record (a row as written, quoted line breaks
/// included) is longer than `max` bytes: polars reads the file whole, so
/// an over-long record stops the read, naming its line and record (data
/// rows count from 1, after the header). RFC 4180 quoting: a quote opens a
/// quoted field only at the field's start, `""` inside is a quote. With
/// `quoting`, a closing quote followed by more of the field, or a quoted
/// field still open at the end of the file, is an error too.
pub fn check_csv_records<R: Read>(
    mut r: R,
    loc: &Location,
    max: usize,
    quoting: bool,
) -> Result<()> {
    let path = loc.file.clone();
    let mut buf = vec![0u8; 64 << 10];
    let (mut in_q, mut pending, mut field_start) = (false, false, true);
    let (mut len, mut line, mut start_line, mut record) = (0usize, 1u64, 1u64, 0u64);
    let at = |line: u64, record: u64| {
        let at = loc.at_line(line);
        if record > 0 {
            at.at_record(record)
        } else {
            at
        }
    };
    let too_long = |start_line: u64, record: u64| {
        Error::input(
            at(start_line, record),
            format!("record is longer than the limit of {max} bytes (--max-record-bytes)"),
        )
    };
    loop {
        let n = r.read(&mut buf).map_err(|e| Error::io(&path, e))?;
        if n == 0 {
            break;
        }
        for &c in &buf[..n] {
            if c == b'\n' {
                line += 1;
            }
            if in_q {
                if pending {
                    pending = false;
                    if c == b'"' {
                        len += 1;
                        continue;
                    }
                    in_q = false;
                    if quoting && !matches!(c, b',' | b'\n' | b'\r') {
                        return Err(Error::input(
                            at(line, record),
                            "malformed CSV: text after the closing quote of a field (RFC 4180: a quote inside a quoted field is written \"\")",
                        ));
                    }
                } else {
                    if c == b'"' {
                        pending = true;
                    }
                    len += 1;
                    if len > max {
                        return Err(too_long(start_line, record));
                    }
                    continue;
                }
            }
            match c {
                b'"' if field_start => {
                    in_q = true;
                    field_start = false;
                }
                b',' => field_start = true,
                b'\n' => {
                    // the end of a record (a `\r` before it is not counted)
                    record += 1;
                    len = 0;
                    start_line = line;
                    field_start = true;
                    continue;
                }
                b'\r' => continue,
                _ => field_start = false,
            }
            len += 1;
            if len > max {
                return Err(too_long(start_line, record));
            }
        }
    }
    if quoting && in_q && !pending {
        return Err(Error::input(
            at(start_line, record),
            "malformed CSV: a quoted field is not closed before the end of the file",
        ));
    }
    Ok(())
}

/// TSV with a header row, streamed: a line's cells are split at tabs; a
/// line with fewer cells than the chosen column has none there (a null
/// cell, reported with `--skip-bad`), extra cells are ignored.
pub fn read_tsv(
    path: &Path,
    field: Option<&str>,
    opts: &ReadOptions,
    counter: Option<BytesRead>,
    report: &mut ReadReport,
    sink: &mut Sink<'_>,
) -> Result<()> {
    let file_loc = Location::file(path);
    let mut column: Option<(usize, Location)> = None;
    let mut r = open_text(path, counter)?;
    for_each_line(
        &mut r,
        path,
        &file_loc,
        opts,
        report,
        |line, text, report| {
            let Some((idx, loc)) = &column else {
                let names: Vec<String> = text.split('\t').map(str::to_string).collect();
                let loc = file_loc.with_field(field);
                let col = pick_column(&names, field, &loc)?;
                let idx = names.iter().position(|n| *n == col).unwrap_or(0);
                column = Some((idx, file_loc.with_field(Some(&col))));
                return Ok(());
            };
            if text.is_empty() {
                return Ok(());
            }
            match text.split('\t').nth(*idx) {
                Some(cell) => emit(sink, report, cell),
                None => {
                    null_cell(report, opts, loc.at_line(line));
                    Ok(())
                }
            }
        },
    )
}

/// CSV with a header row (RFC 4180 quoting), read with polars.
pub fn read_csv(
    path: &Path,
    field: Option<&str>,
    opts: &ReadOptions,
    counter: Option<BytesRead>,
    report: &mut ReadReport,
    sink: &mut Sink<'_>,
) -> Result<()> {
    let loc = Location::file(path).with_field(field);
    let mut head = Vec::with_capacity(8192);
    open_file(path)?
        .take(8192)
        .read_to_end(&mut head)
        .map_err(|e| Error::io(path, e))?;
    check_binary(&head, &Location::file(path), 1)?;
    if head.is_empty() {
        return Ok(());
    }
    // name the line of invalid UTF-8 (polars would only say that there is some)
    let strict = ReadOptions {
        skip_bad: false,
        max_record_bytes: usize::MAX,
        ..opts.clone()
    };
    let mut scratch = ReadReport::default();
    crate::corpus::for_each_line(
        &mut std::io::BufReader::new(open_file(path)?),
        path,
        &Location::file(path),
        &strict,
        &mut scratch,
        |_, _, _| Ok(()),
    )?;
    // no record of a file within the limit can exceed it
    let size = std::fs::metadata(path)
        .map_err(|e| Error::io(path, e))?
        .len();
    if size > opts.max_record_bytes as u64 {
        check_csv_records(
            std::io::BufReader::new(open_file(path)?),
            &Location::file(path),
            opts.max_record_bytes,
            false,
        )?;
    }
    let options = |n_rows: Option<usize>| {
        CsvReadOptions::default()
            .with_has_header(true)
            .with_infer_schema_length(Some(0))
            .with_n_rows(n_rows)
            .with_n_threads(Some(1))
            .map_parse_options(|p| {
                p.with_separator(b',')
                    .with_quote_char(Some(b'"'))
                    .with_truncate_ragged_lines(true)
            })
    };
    let schema_df = options(Some(0))
        .try_into_reader_with_file_path(Some(path.to_path_buf()))
        .and_then(|r| r.finish())
        // with no rows asked, polars reads the header record only
        .map_err(|e| csv_err(path, &loc.at_line(1), e))?;
    let names: Vec<String> = schema_df
        .get_column_names()
        .iter()
        .map(|s| s.to_string())
        .collect();
    let col = pick_column(&names, field, &loc)?;
    let loc = loc.with_field(Some(&col));
    let df = options(None)
        .with_columns(Some(Arc::from([PlSmallStr::from(col.as_str())])))
        .try_into_reader_with_file_path(Some(path.to_path_buf()))
        .and_then(|r| r.finish())
        .map_err(|e| csv_err(path, &loc, e))?;
    if let Some(c) = &counter {
        c.fetch_add(
            std::fs::metadata(path).map(|m| m.len()).unwrap_or(0),
            Ordering::Relaxed,
        );
    }
    emit_column(&df, &col, &loc, 1, opts, report, sink)
}

/// Run a polars call on a Parquet file: polars panics on some corrupt
/// files (thrift metadata, page offsets) instead of returning an error, so
/// a panic becomes an input error naming the file.
fn guarded<T>(loc: &Location, f: impl FnOnce() -> Result<T>) -> Result<T> {
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)).unwrap_or_else(|p| {
        let why = p
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| p.downcast_ref::<String>().cloned())
            .unwrap_or_default();
        let why: String = why.lines().next().unwrap_or("").chars().take(200).collect();
        Err(Error::input(
            loc.clone(),
            format!("corrupt Parquet file (the reader failed: {why})"),
        ))
    })
}

/// An Apache Parquet file, one column, read in slices of rows.
pub fn read_parquet(
    path: &Path,
    field: Option<&str>,
    opts: &ReadOptions,
    counter: Option<BytesRead>,
    report: &mut ReadReport,
    sink: &mut Sink<'_>,
) -> Result<()> {
    let loc = Location::file(path).with_field(field);
    guarded(&loc, || {
        read_parquet_unguarded(path, field, opts, counter, report, sink)
    })
}

fn read_parquet_unguarded(
    path: &Path,
    field: Option<&str>,
    opts: &ReadOptions,
    counter: Option<BytesRead>,
    report: &mut ReadReport,
    sink: &mut Sink<'_>,
) -> Result<()> {
    let loc = Location::file(path).with_field(field);
    let open =
        || -> Result<ParquetReader<std::fs::File>> { Ok(ParquetReader::new(open_file(path)?)) };
    let mut r = open()?;
    let schema = r.schema().map_err(|e| polars_err(&loc, e))?;
    let names: Vec<String> = schema.iter_names().map(|s| s.to_string()).collect();
    let col = pick_column(&names, field, &loc)?;
    let loc = loc.with_field(Some(&col));
    let rows = r.num_rows().map_err(|e| polars_err(&loc, e))?;
    let size = std::fs::metadata(path).map(|m| m.len()).unwrap_or(0);
    let mut start = 0usize;
    while start < rows {
        let len = PARQUET_SLICE.min(rows - start);
        let df = open()?
            .with_columns(Some(vec![col.clone()]))
            .with_slice(Some((start, len)))
            .finish()
            .map_err(|e| polars_err(&loc, e))?;
        emit_column(&df, &col, &loc, start as u64 + 1, opts, report, sink)?;
        if let Some(c) = &counter {
            c.fetch_add(size * len as u64 / rows.max(1) as u64, Ordering::Relaxed);
        }
        start += len;
    }
    Ok(())
}
