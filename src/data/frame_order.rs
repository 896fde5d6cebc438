//! The rule that a sample's frames never go back (`docs/data-format.md`):
//! sequence data read in file order, by every reader that needs it.

use std::collections::HashMap;
use std::path::Path;

use super::DataError;

/// The rule that a sample's frames never go back, checked as rows or graphs
/// arrive (file order), by every reader that needs it: a windows model's
/// sequences and tracker, the robot runtime.
#[derive(Debug, Default)]
pub struct FrameOrder {
    /// Per sample: the latest frame and the line it started on.
    latest: HashMap<String, (u64, u64)>,
}

impl FrameOrder {
    /// Forgets a sample (evicted by a bounded tracker).
    pub fn forget(&mut self, sample: &str) {
        self.latest.remove(sample);
    }

    pub fn check(
        &mut self,
        sample: &str,
        frame: u64,
        line: u64,
        file: &Path,
    ) -> Result<(), DataError> {
        match self.latest.get(sample) {
            Some(&(latest, first_line)) if frame < latest => Err(DataError {
                file: file.to_path_buf(),
                line,
                column: 0,
                message: format!(
                    "frame {frame} of sample {sample:?} comes after frame {latest} (line {first_line}): the frames of a sequence must not go backwards"
                ),
            }),
            Some(&(latest, _)) if frame == latest => Ok(()),
            _ => {
                self.latest.insert(sample.to_string(), (frame, line));
                Ok(())
            }
        }
    }
}
