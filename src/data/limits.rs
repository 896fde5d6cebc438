//! How much one read may take in ([`Limits`]), and the reader under each
//! CSV parser that enforces the line limit ([`LineGuard`]).

use std::io::Read;

use super::error::LineTooLong;

/// How much one read may take in. Past a limit the reader stops with an error
/// naming the limit and the config key that raises it, so memory is bounded by
/// these figures, not by the size of the input.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    /// Bytes in one physical line (`data.max_line_bytes`): a row with a million
    /// fields is refused before it is held.
    pub max_line_bytes: usize,
    /// Rows a loaded dataset may hold (`data.max_rows`); streams hold one graph.
    pub max_rows: usize,
    /// Nodes in one graph (`data.max_nodes`).
    pub max_nodes: usize,
    /// The largest |x|, |y| or |z| a node may have, in metres
    /// (`data.max_position`; see [`room`](super::room)).
    pub max_position: f32,
    /// Rows with a `confidence` below this are dropped, not read as nodes
    /// (`data.min_keypoint_confidence`).
    pub min_confidence: f32,
}

/// The `[data]` defaults (a config's `data.limits()` gives its own).
impl Default for Limits {
    fn default() -> Self {
        Self {
            max_line_bytes: 1 << 20,
            max_rows: 1_000_000,
            max_nodes: 64,
            max_position: 1000.0,
            min_confidence: 0.3,
        }
    }
}

/// A reader that fails once a line grows past `max` bytes. It sits under the CSV
/// parser, which would otherwise buffer a whole line however long it is. For a
/// canonical reader it also turns each empty line after the header into an
/// end-of-graph mark (a one-field record [`GRAPH_END`]), which a live source
/// writes to have a graph answered at once (`live.rs`); the line count, and so
/// every error's line number, is unchanged.
pub(super) struct LineGuard<R> {
    inner: R,
    max: usize,
    line: u64,
    since_newline: usize,
    /// Whether empty lines are marks (canonical rows) or nothing (wide rows).
    marks: bool,
    /// Whether the current line holds anything but whitespace, and whether a
    /// line with content (the header) has ended.
    content: bool,
    started: bool,
    scratch: Vec<u8>,
}

/// The field of the record an empty line becomes (see [`LineGuard`]).
pub(super) const GRAPH_END: &str = "\u{1}";

impl<R: Read> LineGuard<R> {
    pub(super) fn new(inner: R, max: usize) -> Self {
        Self {
            inner,
            max,
            line: 1,
            since_newline: 0,
            marks: false,
            content: false,
            started: false,
            scratch: Vec::new(),
        }
    }

    pub(super) fn with_graph_ends(inner: R, max: usize) -> Self {
        Self {
            marks: true,
            ..Self::new(inner, max)
        }
    }
}

impl<R: Read> Read for LineGuard<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        if !self.marks {
            return self.check(buf);
        }
        // Each input byte gives at most two (a mark before an empty line's end).
        let want = (buf.len() / 2).max(1);
        let mut scratch = std::mem::take(&mut self.scratch);
        scratch.resize(want, 0);
        let n = self.check(&mut scratch)?;
        let mut out = 0;
        for &b in &scratch[..n] {
            if b == b'\n' {
                if self.started && !self.content {
                    buf[out] = GRAPH_END.as_bytes()[0];
                    out += 1;
                }
                self.started |= self.content;
                self.content = false;
            } else if !matches!(b, b'\r' | b' ' | b'\t') {
                self.content = true;
            }
            buf[out] = b;
            out += 1;
        }
        self.scratch = scratch;
        Ok(out)
    }
}

impl<R: Read> LineGuard<R> {
    /// Reads, counting lines and failing on one longer than `max`.
    fn check(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.inner.read(buf)?;
        for &b in &buf[..n] {
            if b == b'\n' {
                self.line += 1;
                self.since_newline = 0;
            } else {
                self.since_newline += 1;
                if self.since_newline > self.max {
                    return Err(std::io::Error::new(
                        std::io::ErrorKind::InvalidData,
                        LineTooLong {
                            line: self.line,
                            max: self.max,
                        },
                    ));
                }
            }
        }
        Ok(n)
    }
}
