//! Plain text: one item per line. With a FIELD, the field is a regular
//! expression applied to each line; group 1 of every match (or the whole
//! match) is an item.

use std::path::Path;

use regex::Regex;

use crate::corpus::{
    bad, check_binary, decode_line, emit, open_text, read_line_bounded, BytesRead, ReadOptions,
    ReadReport, Sink,
};
use crate::error::{Error, Location, Result};

/// Read a text file line by line.
pub fn read(
    path: &Path,
    field: Option<&str>,
    opts: &ReadOptions,
    counter: Option<BytesRead>,
    report: &mut ReadReport,
    sink: &mut Sink<'_>,
) -> Result<()> {
    let loc = Location::file(path).with_field(field);
    let rx = match field {
        Some(f) => Some(Regex::new(f).map_err(|e| {
            Error::Usage(format!(
                "{}: field `{f}` is not a valid regex: {e}",
                path.display()
            ))
        })?),
        None => None,
    };
    let mut r = open_text(path, counter)?;
    let mut buf = Vec::new();
    let mut line = 0u64;
    while let Some(fits) = read_line_bounded(&mut r, &mut buf, opts.max_record_bytes)
        .map_err(|e| Error::io(path, e))?
    {
        line += 1;
        if !fits {
            bad(
                report,
                opts,
                Error::input(
                    loc.at_line(line),
                    format!(
                        "line is longer than the limit of {} bytes (--max-record-bytes)",
                        opts.max_record_bytes
                    ),
                ),
            )?;
            continue;
        }
        check_binary(&buf, &loc, line)?;
        let text = match decode_line(&buf, &loc, line) {
            Ok(t) => t,
            Err(e) => {
                bad(report, opts, e)?;
                continue;
            }
        };
        match &rx {
            None => emit(sink, report, text)?,
            Some(rx) => {
                for caps in rx.captures_iter(text) {
                    let group = if rx.captures_len() > 1 {
                        caps.get(1)
                    } else {
                        caps.get(0)
                    };
                    let m = group.map(|m| m.as_str()).unwrap_or("");
                    emit(sink, report, m)?;
                }
            }
        }
    }
    Ok(())
}
