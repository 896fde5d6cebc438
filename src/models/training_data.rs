//! What every family's learner reads first: the training file, its
//! vocabularies and the checks on them.

use std::path::Path;

use anyhow::Result;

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
