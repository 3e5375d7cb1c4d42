//! Errors with a location (file, line, field) and an exit status.
//!
//! Bad input is exit status 2 with a one-line message that names the file,
//! the line (or record) and the field; anything else is exit status 1.

use std::fmt;
use std::path::{Path, PathBuf};

/// Where in the user's input something went wrong.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Location {
    /// The file being read.
    pub file: PathBuf,
    /// 1-based line number, when the format has lines.
    pub line: Option<u64>,
    /// 1-based record number (JSON array element, table row), when known.
    pub record: Option<u64>,
    /// The field (JSON path, column) being read.
    pub field: Option<String>,
}

impl Location {
    /// A location that names only a file.
    pub fn file(path: &Path) -> Self {
        Location {
            file: path.to_path_buf(),
            ..Default::default()
        }
    }
    /// The same location at a given line.
    pub fn at_line(&self, line: u64) -> Self {
        Location {
            line: Some(line),
            ..self.clone()
        }
    }
    /// The same location at a given record.
    pub fn at_record(&self, record: u64) -> Self {
        Location {
            record: Some(record),
            ..self.clone()
        }
    }
    /// The same location naming a field.
    pub fn with_field(&self, field: Option<&str>) -> Self {
        Location {
            field: field.map(str::to_string),
            ..self.clone()
        }
    }
}

impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.file.display())?;
        if let Some(l) = self.line {
            write!(f, ":{l}")?;
        }
        if let Some(r) = self.record {
            write!(f, ": record {r}")?;
        }
        if let Some(field) = &self.field {
            write!(f, ": field `{}`", one_line(field))?;
        }
        Ok(())
    }
}

/// `s` with line breaks written as `\n` and `\r`.
fn one_line(s: &str) -> std::borrow::Cow<'_, str> {
    if s.contains(['\n', '\r']) {
        s.replace('\n', "\\n").replace('\r', "\\r").into()
    } else {
        s.into()
    }
}

/// Every error corplex reports.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The user's input is malformed (exit status 2).
    #[error("{loc}: {msg}")]
    Input {
        /// Where.
        loc: Location,
        /// What is wrong, in one line.
        msg: String,
    },
    /// A command line that cannot be carried out (exit status 2).
    #[error("{0}")]
    Usage(String),
    /// An I/O failure on a named path (exit status 2 for the user's input).
    #[error("{}: {source}", path.display())]
    Io {
        /// The path.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// Anything else (exit status 1).
    #[error("{0}")]
    Other(String),
}

impl Error {
    /// An input error at a location. Line breaks in the message (from
    /// quoted input: keys, fields) are written as `\n`, so it stays one line.
    pub fn input(loc: Location, msg: impl Into<String>) -> Self {
        let msg = msg.into();
        Error::Input {
            loc,
            msg: one_line(&msg).into_owned(),
        }
    }
    /// An I/O error on a path.
    pub fn io(path: &Path, source: std::io::Error) -> Self {
        Error::Io {
            path: path.to_path_buf(),
            source,
        }
    }
    /// The process exit status for this error.
    pub fn exit_code(&self) -> i32 {
        match self {
            Error::Input { .. } | Error::Usage(_) | Error::Io { .. } => 2,
            Error::Other(_) => 1,
        }
    }
}

/// corplex's result type.
pub type Result<T, E = Error> = std::result::Result<T, E>;
