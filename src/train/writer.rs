//! `hoi train`'s file writes off the training loop: the loop copies each
//! epoch's checkpoint to the host ([`checkpoint::Snapshot`], cheap) and
//! renders its records, and hands them here; one background thread encodes
//! the checkpoint (checksums, safetensors) and writes every file through a
//! temporary file, fsync and rename ([`files::write_atomic`]), in the order
//! they were handed over.
//!
//! Why the kill -9 guarantee holds: one thread applies the operations in
//! order, each one whole or not at all, and stops at its first failure. So
//! whatever moment a kill lands at, the run directory holds what the
//! synchronous loop would have left at some earlier moment: a prefix of the
//! same sequence of writes. `--resume` starts from the `last` checkpoint
//! found there (perhaps an epoch or two behind the one training had
//! reached) and replays the rest exactly, as it would after a kill of the
//! synchronous loop.
//!
//! Memory stays bounded: the queue holds at most [`DEPTH`] batches, and the
//! loop blocks when it is full.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::mpsc::{SyncSender, sync_channel};
use std::thread::JoinHandle;

use anyhow::{Context, Result, anyhow};

use crate::{checkpoint, files};

/// Batches queued before the loop waits: an epoch hands over two (its
/// checkpoint, then metrics.csv and the curves), so the queue holds two
/// epochs (with the batch being written, the disk is at most three behind),
/// and memory at most three copies of the checkpoint (1.5 MB each for the
/// demo). Two epochs absorb a slow fsync without making the loop wait.
pub const DEPTH: usize = 4;

/// One file operation in a run directory.
pub enum Op {
    /// Replace `path` by these bytes.
    Write(PathBuf, Arc<Vec<u8>>),
    /// Encode the checkpoint once and write it to each path in turn (a top-k
    /// file, `best` and `last` of one epoch hold the same bytes).
    Checkpoint(Vec<PathBuf>, Box<checkpoint::Snapshot>),
    /// Remove `path` where it exists: a top-k file pushed out of the k best
    /// (decided when the writer gets there, since the file may still have
    /// been in the queue when the loop decided).
    RemoveIfPresent(PathBuf),
}

impl Op {
    fn apply(self) -> Result<()> {
        match self {
            Op::Write(path, bytes) => files::write_atomic(&path, &bytes),
            Op::Checkpoint(paths, snapshot) => {
                let bytes = snapshot.encode()?;
                paths
                    .iter()
                    .try_for_each(|path| files::write_atomic(path, &bytes))
            }
            Op::RemoveIfPresent(path) if path.exists() => files::remove_own(&path),
            Op::RemoveIfPresent(_) => Ok(()),
        }
    }
}

/// The background writer: [`Writer::send`] queues, [`Writer::finish`] waits
/// for every queued write and says whether all of them succeeded. Dropped
/// without `finish` (an error or a panic on the training thread), it still
/// waits for the queued writes, so nothing the loop handed over is lost to
/// the process ending, and nothing is left half-written.
pub struct Writer {
    queue: Option<SyncSender<Vec<Op>>>,
    thread: Option<JoinHandle<Result<()>>>,
    /// The run directory, named in the error.
    run: PathBuf,
}

impl Writer {
    /// A writer for the files of the run in `run`.
    pub fn start(run: &Path) -> Result<Self> {
        let (queue, batches) = sync_channel::<Vec<Op>>(DEPTH);
        let thread = std::thread::Builder::new()
            .name("hoi-run-writer".into())
            .spawn(move || -> Result<()> {
                for batch in batches {
                    for op in batch {
                        // The first failure ends the thread: a later write
                        // (metrics.csv naming an epoch whose `last` failed)
                        // would break the prefix the module comment relies on.
                        op.apply()?;
                    }
                }
                Ok(())
            })
            .context("cannot start the thread that writes the run's files")?;
        Ok(Self {
            queue: Some(queue),
            thread: Some(thread),
            run: run.to_path_buf(),
        })
    }

    /// Queues `batch`, waiting while the queue is full. A write that failed
    /// before it is this call's error (the run then stops).
    pub fn send(&mut self, batch: Vec<Op>) -> Result<()> {
        // A failure ends the thread: say so now rather than at the end.
        if self.thread.as_ref().is_some_and(JoinHandle::is_finished) {
            self.close()?;
        }
        let Some(queue) = &self.queue else {
            return Err(anyhow!("the run's writer was already closed"));
        };
        if queue.send(batch).is_err() {
            // The thread is gone, so it failed: its error says why.
            self.close()?;
            return Err(anyhow!("the run's writer stopped"));
        }
        Ok(())
    }

    /// Waits for every queued write; the first one that failed, if any.
    pub fn finish(mut self) -> Result<()> {
        self.close()
    }

    fn close(&mut self) -> Result<()> {
        // Dropping the sender ends the thread's loop once the queue is empty.
        self.queue = None;
        let Some(thread) = self.thread.take() else {
            return Ok(());
        };
        match thread.join() {
            Ok(result) => result.with_context(|| {
                format!(
                    "writing the run's files failed (the run stays at its last whole epoch; fix the cause and continue it with `hoi train --resume {}`)",
                    self.run.display()
                )
            }),
            Err(_) => Err(anyhow!("the thread that writes the run's files panicked")),
        }
    }
}

impl Drop for Writer {
    fn drop(&mut self) {
        // Only reached without `finish` (an error is already on its way up,
        // or a panic): the queued writes are completed, their error dropped
        // in favour of the one being reported.
        let _ = self.close();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn writes_in_order_and_finish_waits_for_them() {
        let dir = crate::testutil::tempdir();
        let file = dir.path().join("f.txt");
        let mut w = Writer::start(dir.path()).unwrap();
        for i in 0..20 {
            w.send(vec![Op::Write(
                file.clone(),
                Arc::new(format!("{i}").into_bytes()),
            )])
            .unwrap();
        }
        w.send(vec![Op::RemoveIfPresent(dir.path().join("absent.txt"))])
            .unwrap();
        w.finish().unwrap();
        assert_eq!(std::fs::read_to_string(&file).unwrap(), "19");
        let mut w = Writer::start(dir.path()).unwrap();
        w.send(vec![Op::RemoveIfPresent(file.clone())]).unwrap();
        w.finish().unwrap();
        assert!(!file.exists());
    }

    #[test]
    fn a_failed_write_is_an_error_and_nothing_after_it_is_written() {
        let dir = crate::testutil::tempdir();
        // A file hoi did not write: write_atomic refuses to replace it.
        let foreign = dir.path().join("foreign.txt");
        std::fs::write(&foreign, "theirs").unwrap();
        let after = dir.path().join("after.txt");
        let mut w = Writer::start(dir.path()).unwrap();
        w.send(vec![Op::Write(foreign.clone(), Arc::new(b"ours".to_vec()))])
            .unwrap();
        // Sends after the failure may be accepted or refused, never written.
        let _ = w.send(vec![Op::Write(after.clone(), Arc::new(b"x".to_vec()))]);
        let e = format!("{:#}", w.finish().unwrap_err());
        assert!(e.contains("writing the run's files failed"), "{e}");
        assert!(e.contains("foreign.txt"), "{e}");
        assert_eq!(std::fs::read_to_string(&foreign).unwrap(), "theirs");
        assert!(!after.exists());
    }

    #[test]
    fn a_send_after_a_failure_reports_it() {
        let dir = crate::testutil::tempdir();
        let foreign = dir.path().join("foreign.txt");
        std::fs::write(&foreign, "theirs").unwrap();
        let mut w = Writer::start(dir.path()).unwrap();
        w.send(vec![Op::Write(foreign, Arc::new(b"ours".to_vec()))])
            .unwrap();
        // Up to 30 s for the writer thread to fail its first write: a
        // machine that leaves it waiting a second must not fail the test.
        let mut failed = None;
        for _ in 0..30_000 {
            if let Err(e) = w.send(Vec::new()) {
                failed = Some(format!("{e:#}"));
                break;
            }
            std::thread::sleep(std::time::Duration::from_millis(1));
        }
        let e = failed.expect("the failure reaches a later send");
        assert!(e.contains("writing the run's files failed"), "{e}");
    }
}
