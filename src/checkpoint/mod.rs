//! Checkpoints: one safetensors file holding the weights (`model.*`), the Adam
//! state (`adam.*`) and, as metadata, a JSON card with everything needed to use
//! the model without its training data: config, architecture, vocabulary, labels,
//! training history, a format version and a checksum of the tensors.
//!
//! | file | what it holds |
//! |---|---|
//! | `card.rs` | the [`Card`], its signature, the edits hoi makes to it |
//! | `save.rs` | writing: [`save`], [`Snapshot`], the optimiser's [`OptimizerState`] |
//! | `load.rs` | reading and checking: [`load`], [`Checkpoint`] |
//! | [`weights`] | named tensors, safetensors, assigning them to a network |
//! | [`export`] | PyTorch-named weights and a model card (`hoi export`) |

use std::path::{Path, PathBuf};

use anyhow::{Result, bail};

mod card;
pub mod export;
mod load;
mod save;
pub mod weights;

pub use card::{
    Architecture, Card, EpochMetrics, FEATURE_MARGIN, set_temperature, signed_card, update_card,
    with_card,
};
use card::{card_meta, check_signature};
pub use load::{CheckArchitecture, Checkpoint, from_bytes, load};
pub use save::{CardBase, OptimizerState, Snapshot, encode, save, snapshot};

/// Bumped when a change would make older readers misread a file. Version 2 added
/// GCN-GRU architectures; version 3 a checksum of the card itself
/// (`card_sha256`, required from 3 on). Older files read as before.
pub const FORMAT_VERSION: u32 = 3;

const FORMAT: &str = "hoi-checkpoint";
const CARD_KEY: &str = "hoi";

/// Where a run keeps its `best` or `last` checkpoint.
pub fn path(run: &Path, which: &str) -> PathBuf {
    run.join("checkpoints").join(format!("{which}.safetensors"))
}

/// The checkpoint a user names with `--run RUN --checkpoint WHICH`: `best` or
/// `last` of the run, or a checkpoint file. Says what is wrong when the run or
/// the checkpoint is not there, before anything is read.
pub fn resolve(run: &Path, which: &str) -> Result<PathBuf> {
    if !matches!(which, "best" | "last") {
        let file = Path::new(which);
        if file.is_file() {
            return Ok(file.to_path_buf());
        }
        bail!("--checkpoint {which}: expected best, last, or a checkpoint file that exists");
    }
    let file = path(run, which);
    if file.is_file() {
        return Ok(file);
    }
    if !run.exists() {
        bail!(
            "--run {}: no such folder (`hoi train --out DIR` writes a run)",
            run.display()
        );
    }
    if !run.join("config.toml").is_file() {
        bail!(
            "--run {}: not a run directory (no config.toml; `hoi train --out DIR` writes one)",
            run.display()
        );
    }
    let other = if which == "best" { "last" } else { "best" };
    if path(run, other).is_file() {
        bail!(
            "{}: the run has no `{which}` checkpoint (it stopped before writing one): try --checkpoint {other}",
            run.display()
        );
    }
    bail!(
        "{}: the run has no checkpoint yet (it stopped before its first epoch ended): continue it with `hoi train --resume {}`",
        run.display(),
        run.display()
    )
}
