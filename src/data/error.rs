//! Data errors that point at a place in a file ([`DataError`]), and the CSV
//! parser's errors turned into them.

use std::fmt;
use std::path::{Path, PathBuf};

/// A data error that points at a place in a file, as an editor shows it.
#[derive(Debug, Clone, PartialEq)]
pub struct DataError {
    pub file: PathBuf,
    /// 1-based line; 0 when the error concerns the file as a whole.
    pub line: u64,
    /// 1-based column (field index); 0 when not about one field.
    pub column: usize,
    pub message: String,
}

impl fmt::Display for DataError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.file.display())?;
        if self.line > 0 {
            write!(f, ":{}", self.line)?;
            if self.column > 0 {
                write!(f, ":{}", self.column)?;
            }
        }
        write!(f, ": {}", self.message)
    }
}

impl std::error::Error for DataError {}

pub(super) fn err(file: &Path, line: u64, column: usize, message: impl Into<String>) -> DataError {
    DataError {
        file: file.to_path_buf(),
        line,
        column,
        message: message.into(),
    }
}

/// The error a [`LineGuard`](super::limits::LineGuard) returns, found again in [`csv_error`].
#[derive(Debug)]
pub(super) struct LineTooLong {
    pub(super) line: u64,
    pub(super) max: usize,
}

impl fmt::Display for LineTooLong {
    fn fmt(&self, f: &mut fmt::Formatter) -> fmt::Result {
        write!(
            f,
            "the line is longer than {} bytes (data.max_line_bytes): a row that long is not positional data; raise the limit in the config if it is",
            self.max
        )
    }
}

impl std::error::Error for LineTooLong {}

pub(super) fn csv_error(file: &Path, e: csv::Error) -> DataError {
    let line = e.position().map_or(0, |p| p.line());
    match e.kind() {
        csv::ErrorKind::Utf8 { .. } => err(file, line, 0, "invalid UTF-8: expected UTF-8 text"),
        csv::ErrorKind::Io(io) => {
            match io.get_ref().and_then(|e| e.downcast_ref::<LineTooLong>()) {
                Some(long) => err(file, long.line, 0, long.to_string()),
                None => err(file, line, 0, format!("read error: {io}")),
            }
        }
        _ => err(file, line, 0, format!("malformed CSV: {e}")),
    }
}
