//! The models, one folder each, and what every model shares.
//!
//! * [`ecc`]: the homecare seed's edge-conditioned convolution network on
//!   fully connected scene graphs (one graph → one activity).
//! * [`gcn_gru`]: the industrial seed's GCN on star graphs, fused over robots
//!   and run through a GRU over time (a window of frames → a goal).
//!
//! A model folder holds its encoding and batching, its network (burn
//! modules), its side of the training loop (a [`crate::train::Learner`]), its
//! inference and its export mapping. It may use [`crate::data`],
//! [`crate::config`], [`crate::checkpoint`] and [`crate::report`], and the
//! training seam in [`crate::train`]; the pipeline reaches a model only
//! through that seam and the loaders in each folder.

use std::path::Path;

use anyhow::Result;

use crate::checkpoint;
use crate::config::{Backend, ModelKind};

pub mod ecc;
pub(crate) mod fused_ops;
pub mod gcn_gru;
pub mod init;
pub(crate) mod simd;

/// Examples (graphs or windows) per forward pass at evaluation time (no gradients, so memory is small).
pub const EVAL_BATCH: usize = 2048;

/// What both learners read first: the training file (`data.path`), loaded
/// with the run's camera and limits, and its object and label vocabularies
/// (the sorted names of the training data only).
pub(crate) struct TrainingData {
    pub file: std::path::PathBuf,
    pub data: crate::data::Dataset,
    pub objects: crate::data::Vocabulary,
    pub labels: crate::data::Vocabulary,
}

impl TrainingData {
    pub(crate) fn load(config: &crate::config::Config) -> Result<Self> {
        let Some(file) = config.data.path.clone() else {
            anyhow::bail!("no training data: pass --data PATH or set data.path in the config");
        };
        let data = config.load_data(&file, crate::data::LabelPolicy::Required)?;
        let objects = crate::data::Vocabulary::from_names(
            data.graphs
                .iter()
                .flat_map(|g| g.nodes.iter().map(|n| n.object.as_str())),
        );
        let labels = crate::data::Vocabulary::from_names(
            data.graphs.iter().filter_map(|g| g.label.as_deref()),
        );
        Ok(Self {
            file,
            data,
            objects,
            labels,
        })
    }
}

/// A classifier needs two labels; `labels` are the training data's (`file`).
pub(crate) fn check_labels(labels: &crate::data::Vocabulary, file: &Path) -> Result<()> {
    if labels.len() < 2 {
        anyhow::bail!(
            "{}: {} label(s) in the training data; a classifier needs at least 2",
            file.display(),
            labels.len()
        );
    }
    Ok(())
}

/// The class `data.unknown_object` names, which must be one of `objects`.
pub(crate) fn unknown_object_class(
    config: &crate::config::Config,
    objects: &crate::data::Vocabulary,
) -> Result<Option<usize>> {
    match &config.data.unknown_object {
        Some(name) => match objects.get(name) {
            Some(i) => Ok(Some(i)),
            None => anyhow::bail!(
                "data.unknown_object = {name:?} is not an object class of the training data"
            ),
        },
        None => Ok(None),
    }
}

/// Logits [B, C] on the host, one row per example (probabilities come from
/// them through [`crate::checkpoint::Card::probabilities`], at the run's
/// temperature).
// Inlined across modules: measured ~10 % on the one-graph tensor path when it
// was not (after the move out of eval.rs; `hoi bench`, infer_us_p50).
#[inline]
pub fn logit_rows(logits: burn::tensor::Tensor<2>) -> Vec<Vec<f32>> {
    let c = logits.dims()[1];
    let flat = logits.into_data().try_to_vec::<f32>().expect("f32 logits");
    flat.chunks(c).map(<[f32]>::to_vec).collect()
}

/// A trained model of either kind, as a run's checkpoint holds it.
pub enum Trained {
    // Boxed: each model holds a network of kilobytes; the enum stays small.
    Ecc(Box<ecc::predict::EccModel>),
    GcnGru(Box<gcn_gru::tracker::GcnGruModel>),
}

/// Loads the model in a run's `which` checkpoint (`best` or `last`), reading
/// the checkpoint once: its card says which model it is.
pub fn load(run: &Path, which: &str, backend: Backend) -> Result<Trained> {
    let ck = checkpoint::load(&checkpoint::resolve(run, which)?)?;
    Ok(match ck.card.config.model {
        ModelKind::Ecc => Trained::Ecc(Box::new(ecc::predict::EccModel::from_checkpoint(
            ck, backend,
        )?)),
        ModelKind::GcnGru => {
            let model = gcn_gru::tracker::GcnGruModel::from_checkpoint(ck, backend)?;
            Trained::GcnGru(Box::new(model))
        }
    })
}

impl Trained {
    /// The ECC model, or an error saying that `command` needs one.
    pub fn into_ecc(self, command: &str) -> Result<ecc::predict::EccModel> {
        match self {
            Trained::Ecc(m) => Ok(*m),
            Trained::GcnGru(_) => anyhow::bail!(
                "{command} is for ecc runs; this run is a gcn-gru model (try hoi infer or hoi eval)"
            ),
        }
    }

    /// The GCN-GRU model, or an error saying that `command` needs one.
    pub fn into_gcn_gru(self, command: &str) -> Result<gcn_gru::tracker::GcnGruModel> {
        match self {
            Trained::GcnGru(m) => Ok(*m),
            Trained::Ecc(_) => anyhow::bail!(
                "{command} is for gcn-gru runs; this run is an ecc model (try hoi infer or hoi eval)"
            ),
        }
    }
}
