//! Low-level file output shared by every module: atomic writes, JSON and
//! CSV. It imports nothing of the project but [`crate::error`].

use std::io::Write;
use std::path::Path;

use crate::error::{Error, Result};

/// Write `bytes` to `path` atomically: a temporary file in the same folder,
/// flushed and synced, then renamed over the target.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    let mut tmp = tempfile::NamedTempFile::new_in(dir).map_err(|e| Error::io(dir, e))?;
    tmp.write_all(bytes).map_err(|e| Error::io(path, e))?;
    tmp.as_file().sync_all().map_err(|e| Error::io(path, e))?;
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let _ = tmp
            .as_file()
            .set_permissions(std::fs::Permissions::from_mode(0o644));
    }
    tmp.persist(path).map_err(|e| Error::io(path, e.error))?;
    Ok(())
}

/// Read and parse a JSON file; a parse error names the file and line.
pub fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    serde_json::from_str(&text).map_err(|e| {
        Error::input(
            crate::error::Location::file(path).at_line(e.line() as u64),
            format!("malformed: {e}"),
        )
    })
}

/// Write a value as pretty JSON (with a final newline), atomically.
pub fn write_json<T: serde::Serialize>(path: &Path, v: &T) -> Result<()> {
    let mut s = serde_json::to_string_pretty(v).expect("serializable values");
    s.push('\n');
    write_atomic(path, s.as_bytes())
}

/// Read a whole text file; invalid UTF-8 is an input error naming the
/// line and the byte of the line (a missing file is an I/O error).
pub fn read_utf8(path: &Path) -> Result<String> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    String::from_utf8(bytes).map_err(|e| {
        let bytes = e.as_bytes();
        let bad = e.utf8_error().valid_up_to();
        let line = bytes[..bad].iter().filter(|&&b| b == b'\n').count() as u64 + 1;
        let col = bad
            - bytes[..bad]
                .iter()
                .rposition(|&b| b == b'\n')
                .map_or(0, |i| i + 1);
        Error::input(
            crate::error::Location::file(path).at_line(line),
            format!("invalid UTF-8 at byte {} of the line", col + 1),
        )
    })
}

/// The 1-based line of byte offset `at` of `text` (clamped to its end; an
/// offset inside a character is fine).
pub fn line_at(text: &str, at: usize) -> u64 {
    let b = text.as_bytes();
    b[..at.min(b.len())].iter().filter(|&&c| c == b'\n').count() as u64 + 1
}

/// A CSV document written row by row through the `csv` crate: RFC 4180
/// quoting (a field is quoted only when it holds a comma, a quote, CR or
/// LF) and `\n` line ends, for every CSV file corplex writes.
pub struct CsvText(csv::Writer<Vec<u8>>);

impl Default for CsvText {
    fn default() -> Self {
        CsvText::new()
    }
}

impl CsvText {
    /// An empty document.
    pub fn new() -> CsvText {
        CsvText(
            csv::WriterBuilder::new()
                .terminator(csv::Terminator::Any(b'\n'))
                .flexible(true)
                .from_writer(Vec::new()),
        )
    }

    /// Append one row.
    pub fn row<I, T>(&mut self, fields: I) -> &mut CsvText
    where
        I: IntoIterator<Item = T>,
        T: AsRef<[u8]>,
    {
        self.0
            .write_record(fields)
            .expect("writing CSV into memory cannot fail");
        self
    }

    /// The document's text.
    pub fn finish(self) -> String {
        let bytes = self
            .0
            .into_inner()
            .expect("flushing CSV into memory cannot fail");
        String::from_utf8(bytes).expect("CSV of UTF-8 fields is UTF-8")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn csv_quotes_only_what_needs_it() {
        let mut c = CsvText::new();
        c.row(["id", "text"]);
        c.row(["a,b", "say \"hi\""]);
        c.row(["line\nbreak", "cr\r"]);
        c.row(["plain", ""]);
        assert_eq!(
            c.finish(),
            "id,text\n\"a,b\",\"say \"\"hi\"\"\"\n\"line\nbreak\",\"cr\r\"\nplain,\n"
        );
    }
}
