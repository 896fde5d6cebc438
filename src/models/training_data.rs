//! What every family's learner reads first: the training file, its
//! vocabularies and the checks on them.

use std::path::Path;

use anyhow::Result;

/// What both learners read first: the training file (`data.path`), loaded
/// with the run's camera and limits, and its object and label vocabularies
/// (the sorted names of the training data only). The data is a
/// [`Dataset`](crate::data::Dataset), or [`Packed`](crate::data::Packed)
/// for the scene models ([`TrainingData::load_packed`]).
pub(crate) struct TrainingData<D = crate::data::Dataset> {
    pub file: std::path::PathBuf,
    pub data: D,
    pub objects: crate::data::Vocabulary,
    pub labels: crate::data::Vocabulary,
}

/// The training file `config` names.
fn training_file(config: &crate::config::Config) -> Result<std::path::PathBuf> {
    match config.data.path.clone() {
        Some(file) => Ok(file),
        None => anyhow::bail!("no training data: pass --data PATH or set data.path in the config"),
    }
}

impl TrainingData {
    pub(crate) fn load(config: &crate::config::Config) -> Result<Self> {
        let file = training_file(config)?;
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

impl TrainingData<crate::data::Packed> {
    /// As [`TrainingData::load`], the graphs packed: the scene models'
    /// millions of graphs, each unpacked once to be encoded.
    pub(crate) fn load_packed(config: &crate::config::Config) -> Result<Self> {
        let file = training_file(config)?;
        let data = crate::data::load_packed(
            &file,
            crate::data::LabelPolicy::Required,
            config.camera()?.as_ref(),
            config.data.limits(),
        )?;
        Ok(Self {
            objects: crate::data::Vocabulary::from_names(data.objects()),
            labels: crate::data::Vocabulary::from_names(data.labels()),
            file,
            data,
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
