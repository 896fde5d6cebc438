//! Live sources: answers as soon as a graph is complete.
//!
//! A stream reader cannot know that a graph is complete until a row of the
//! next one arrives, which on a robot at 1-2 Hz is a whole frame of delay. So a
//! live source may end a graph itself with an empty line (the CSV reader turns
//! it into an end-of-graph mark; files with empty lines read as before), and a
//! source that cannot, may let hoi end it after a silence: [`IdleEnds`] writes
//! that empty line when no byte has arrived for `--graph-timeout-ms`.

use std::io::Read;
use std::sync::mpsc::{Receiver, RecvTimeoutError, sync_channel};
use std::time::Duration;

/// Bytes of input in flight between the reading thread and the parser: the
/// thread blocks beyond this, so memory stays bounded.
const CHUNKS_IN_FLIGHT: usize = 16;
const CHUNK: usize = 64 * 1024;

/// A reader that ends the graph being written after a silence: it reads its
/// input on a thread and, when nothing has come for `idle`, returns one empty
/// line (once per silence, at a line boundary, after some input).
pub struct IdleEnds {
    chunks: Receiver<std::io::Result<Vec<u8>>>,
    idle: Duration,
    /// The current chunk and how much of it was returned.
    chunk: Vec<u8>,
    at: usize,
    /// Whether the last byte returned ended a line, and whether anything came
    /// since the last empty line this reader wrote.
    at_line_start: bool,
    fresh: bool,
    done: bool,
}

impl IdleEnds {
    pub fn new<R: Read + Send + 'static>(mut input: R, idle: Duration) -> Self {
        let (tx, rx) = sync_channel(CHUNKS_IN_FLIGHT);
        std::thread::spawn(move || {
            loop {
                let mut buf = vec![0u8; CHUNK];
                match input.read(&mut buf) {
                    Ok(0) => break,
                    Ok(n) => {
                        buf.truncate(n);
                        if tx.send(Ok(buf)).is_err() {
                            break;
                        }
                    }
                    Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                    Err(e) => {
                        let _ = tx.send(Err(e));
                        break;
                    }
                }
            }
        });
        Self {
            chunks: rx,
            idle,
            chunk: Vec::new(),
            at: 0,
            at_line_start: true,
            fresh: false,
            done: false,
        }
    }
}

impl Read for IdleEnds {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        if buf.is_empty() {
            return Ok(0);
        }
        while self.at == self.chunk.len() {
            if self.done {
                return Ok(0);
            }
            match self.chunks.recv_timeout(self.idle) {
                Ok(chunk) => {
                    self.chunk = chunk?;
                    self.at = 0;
                }
                Err(RecvTimeoutError::Timeout) => {
                    if self.at_line_start && self.fresh {
                        self.fresh = false;
                        buf[0] = b'\n';
                        return Ok(1);
                    }
                }
                Err(RecvTimeoutError::Disconnected) => self.done = true,
            }
        }
        let n = buf.len().min(self.chunk.len() - self.at);
        buf[..n].copy_from_slice(&self.chunk[self.at..self.at + n]);
        self.at += n;
        self.at_line_start = buf[n - 1] == b'\n';
        self.fresh = true;
        Ok(n)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;
    use std::time::Instant;

    /// A pipe written by a test thread: a line, a silence, a line.
    #[test]
    fn a_silence_after_a_line_reads_as_one_empty_line() {
        let (reader, mut writer) = std::io::pipe().unwrap();
        // The second line is written only once the reader has answered the
        // silence: a test thread the machine leaves waiting longer than the
        // silence would otherwise find both lines queued at once and see no
        // silence at all.
        let (go, answered) = std::sync::mpsc::channel::<()>();
        let started = Instant::now();
        let t = std::thread::spawn(move || {
            writer.write_all(b"a,b\n").unwrap();
            answered.recv().unwrap();
            // Five idle periods more: still one empty line.
            std::thread::sleep(Duration::from_millis(150));
            writer.write_all(b"c,d\n").unwrap();
        });
        let mut r = IdleEnds::new(reader, Duration::from_millis(30));
        let mut out = Vec::new();
        let mut buf = [0u8; 64];
        while !out.ends_with(b"\n\n") {
            let n = r.read(&mut buf).unwrap();
            assert!(
                n > 0,
                "the input ended before the silence was answered: {out:?}"
            );
            out.extend_from_slice(&buf[..n]);
        }
        go.send(()).unwrap();
        r.read_to_end(&mut out).unwrap();
        t.join().unwrap();
        // One empty line in the silence (not one per 30 ms), none at the end.
        assert_eq!(out, b"a,b\n\nc,d\n");
        assert!(started.elapsed() >= Duration::from_millis(150));
    }

    #[test]
    fn no_empty_line_inside_a_line() {
        let (reader, mut writer) = std::io::pipe().unwrap();
        let t = std::thread::spawn(move || {
            writer.write_all(b"a,").unwrap();
            std::thread::sleep(Duration::from_millis(100));
            writer.write_all(b"b\n").unwrap();
        });
        let mut out = Vec::new();
        IdleEnds::new(reader, Duration::from_millis(20))
            .read_to_end(&mut out)
            .unwrap();
        t.join().unwrap();
        assert_eq!(out, b"a,b\n");
    }
}
