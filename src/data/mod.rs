//! Positional data: the canonical long CSV (one row per detected node) and the
//! homecare seed's "wide" folder format. See `docs/data-format.md`.
//!
//! Everything here is backend-free: rows become [`Graph`]s of named objects at
//! 3-D positions. Turning names into indices is each model's encoding (`models/*/`); the
//! vocabularies it uses ([`Vocabulary`]) live here.
//!
//! | file | what it holds |
//! |---|---|
//! | `graph.rs` | [`Node`], [`Graph`], [`Dataset`] and its [`Grouping`] |
//! | `canonical.rs` | the canonical CSV: [`CanonicalReader`], [`read_canonical`], [`LabelPolicy`] |
//! | `stream.rs` | graphs as soon as they are complete: [`GraphStream`] |
//! | `frame_order.rs` | [`FrameOrder`]: a sample's frames never go back |
//! | `wide.rs` | the seed's wide folder: [`load_wide_folder`], [`read_wide`], [`SEED_ID_MAP`] |
//! | `names.rs` | [`Names`]: a list of names in one buffer |
//! | `packed.rs` | a training set held compactly: [`Packed`], [`load_packed`] |
//! | `write.rs` | graphs as canonical CSV: [`write_canonical`] |
//! | `error.rs` | [`DataError`]: a message at a line and column of a file |
//! | `limits.rs` | [`Limits`] on one read, and the line guard under each CSV parser |
//! | `vocabulary.rs` | [`Vocabulary`], unseen objects, the unknown-object error |
//! | [`live`] | end-of-graph marks after a silence, for live sources |
//! | [`room`] | positions a room can hold |
//! | [`camera`] | lifting pixel detections to 3-D points |
//! | [`keypoints`] | the body keypoints (COCO-17) as node classes |
//! | [`augment`] | augmentation by removing objects |
//! | [`fingerprint`] | content fingerprints of samples |
//! | [`wordvec`] | word vectors as node inputs |

use std::path::Path;

use anyhow::{Context, Result};

use camera::Camera;

pub mod augment;
pub mod camera;
mod canonical;
mod error;
pub mod fasthash;
pub mod fingerprint;
mod frame_order;
mod graph;
pub mod keypoints;
mod limits;
pub mod live;
mod names;
mod packed;
pub mod room;
mod stream;
mod vocabulary;
mod wide;
pub mod wordvec;
mod write;

pub use canonical::{CanonicalReader, Item, LabelPolicy, Row, read_canonical};
pub use error::DataError;
pub use frame_order::FrameOrder;
pub use graph::{Dataset, Graph, Grouping, Node};
pub use limits::Limits;
pub use names::Names;
pub use packed::Packed;
pub use stream::{GraphStream, room_for_a_node};
pub use vocabulary::{UNKNOWN_OBJECT_HINT, UnseenObjects, Vocabulary, note_unseen, unknown_object};
pub use wide::{SEED_ID_MAP, WideFile, load_wide_folder, read_wide, source_of};
pub use write::{write_canonical, write_canonical_grouped};

/// Loads a canonical CSV file or a seed wide-format folder, told apart by what the
/// path is.
pub fn load(
    path: &Path,
    labels: LabelPolicy,
    camera: Option<&Camera>,
    limits: Limits,
) -> Result<Dataset> {
    let data = if path.is_dir() {
        load_wide_folder(path, limits)?
    } else {
        let file =
            std::fs::File::open(path).with_context(|| format!("cannot open {}", path.display()))?;
        read_canonical(file, path, labels, camera, limits)?
    };
    for g in &data.graphs {
        room::check(g, limits.max_position, path)?;
    }
    Ok(data)
}

/// As [`load`], into a [`Packed`] set: how training reads its millions of
/// graphs in a third of a [`Dataset`]'s memory.
pub fn load_packed(
    path: &Path,
    labels: LabelPolicy,
    camera: Option<&Camera>,
    limits: Limits,
) -> Result<Packed> {
    let data = if path.is_dir() {
        Packed::from(load_wide_folder(path, limits)?)
    } else {
        let file =
            std::fs::File::open(path).with_context(|| format!("cannot open {}", path.display()))?;
        Packed::read(file, path, labels, camera, limits)?
    };
    data.check_room(limits.max_position, path)?;
    Ok(data)
}
