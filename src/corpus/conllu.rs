//! CoNLL-U as a corpus: the `# text = …` comment of each sentence is an item.

use std::path::Path;

use crate::corpus::{
    bad, check_binary, decode_line, emit, open_text, read_line_bounded, BytesRead, ReadOptions,
    ReadReport, Sink,
};
use crate::error::{Error, Location, Result};

/// Read the sentence texts of a CoNLL-U file.
pub fn read(
    path: &Path,
    opts: &ReadOptions,
    counter: Option<BytesRead>,
    report: &mut ReadReport,
    sink: &mut Sink<'_>,
) -> Result<()> {
    let loc = Location::file(path).with_field(Some("# text"));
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
                    "line is longer than the limit (--max-record-bytes)",
                ),
            )?;
            continue;
        }
        check_binary(&buf, &loc, line)?;
        match decode_line(&buf, &loc, line) {
            Ok(t) => {
                if let Some(text) = t.strip_prefix("# text =") {
                    emit(sink, report, text)?;
                }
            }
            Err(e) => bad(report, opts, e)?,
        }
    }
    Ok(())
}
