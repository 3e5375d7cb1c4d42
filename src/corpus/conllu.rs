//! CoNLL-U as a corpus: the `# text = …` comment of each sentence is an item.

use std::path::Path;

use crate::corpus::{emit, for_each_line, open_text, BytesRead, ReadOptions, ReadReport, Sink};
use crate::error::{Location, Result};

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
    for_each_line(
        &mut r,
        path,
        &loc,
        opts,
        report,
        |_, text, report| match text.strip_prefix("# text =") {
            Some(t) => emit(sink, report, t),
            None => Ok(()),
        },
    )
}
