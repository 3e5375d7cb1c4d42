//! Plain text: one item per line. With a FIELD, the field is a regular
//! expression applied to each line; group 1 of every match (or the whole
//! match) is an item.

use std::path::Path;

use regex::Regex;

use crate::corpus::{emit, for_each_line, open_text, BytesRead, ReadOptions, ReadReport, Sink};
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
    for_each_line(
        &mut r,
        path,
        &loc,
        opts,
        report,
        |_, text, report| match &rx {
            None => emit(sink, report, text),
            Some(rx) => {
                for caps in rx.captures_iter(text) {
                    let group = if rx.captures_len() > 1 {
                        caps.get(1)
                    } else {
                        caps.get(0)
                    };
                    emit(sink, report, group.map(|m| m.as_str()).unwrap_or(""))?;
                }
                Ok(())
            }
        },
    )
}
