//! Vocabularies: the object classes and activity labels a model knows, each a
//! sorted list of names with their indices (sorted, so that a model's outputs
//! do not depend on the order of rows in a file).

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::Graph;

/// A sorted list of names (object classes or activity labels) and their indices.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(from = "Vec<String>", into = "Vec<String>")]
pub struct Vocabulary {
    names: Vec<String>,
    index: super::fasthash::FastMap<String, usize>,
}

impl From<Vec<String>> for Vocabulary {
    fn from(names: Vec<String>) -> Self {
        let index = names
            .iter()
            .enumerate()
            .map(|(i, n)| (n.clone(), i))
            .collect();
        Self { names, index }
    }
}

impl From<Vocabulary> for Vec<String> {
    fn from(v: Vocabulary) -> Self {
        v.names
    }
}

impl Vocabulary {
    /// The sorted set of names, so that the order does not depend on the file's.
    pub fn from_names<'a>(names: impl IntoIterator<Item = &'a str>) -> Self {
        // A hash set then a sort: a file's millions of names are a handful of
        // distinct ones, each found at the cost of one hash, not a tree's
        // string comparisons.
        let set: super::fasthash::FastSet<&str> = names.into_iter().collect();
        let mut names: Vec<&str> = set.into_iter().collect();
        names.sort_unstable();
        Self::from(names.into_iter().map(str::to_string).collect::<Vec<_>>())
    }

    /// Appends a name (inference-time classes from word vectors); returns its index.
    pub fn push(&mut self, name: &str) -> usize {
        if let Some(i) = self.get(name) {
            return i;
        }
        self.names.push(name.to_string());
        self.index.insert(name.to_string(), self.names.len() - 1);
        self.names.len() - 1
    }

    pub fn get(&self, name: &str) -> Option<usize> {
        self.index.get(name).copied()
    }

    pub fn name(&self, i: usize) -> &str {
        &self.names[i]
    }

    pub fn names(&self) -> &[String] {
        &self.names
    }

    pub fn len(&self) -> usize {
        self.names.len()
    }

    pub fn is_empty(&self) -> bool {
        self.names.is_empty()
    }
}

/// The nodes whose object a model never saw, counted by name, for the note that
/// `data.unknown_object` was applied: mapping a person or a crate to `book`
/// changes answers, so it is reported, never silent.
#[derive(Debug, Default, Clone, PartialEq)]
pub struct UnseenObjects {
    counts: BTreeMap<String, usize>,
}

impl UnseenObjects {
    /// Counts the nodes of `g` whose object `known` lacks.
    pub fn count(&mut self, g: &Graph, known: &Vocabulary) {
        for n in g.nodes.iter().filter(|n| known.get(&n.object).is_none()) {
            *self.counts.entry(n.object.clone()).or_default() += 1;
        }
    }

    /// `note: …` naming what was mapped to `mapped_to`, or `None` if nothing was.
    pub fn note(&self, mapped_to: &str) -> Option<String> {
        if self.counts.is_empty() {
            return None;
        }
        let nodes: usize = self.counts.values().sum();
        let which: Vec<String> = self
            .counts
            .iter()
            .map(|(o, n)| format!("{o} ×{n}"))
            .collect();
        Some(format!(
            "note: data.unknown_object = {mapped_to:?}: {nodes} node{} of objects the model never saw {} read as {mapped_to}: {}",
            if nodes == 1 { "" } else { "s" },
            if nodes == 1 { "was" } else { "were" },
            which.join(", ")
        ))
    }
}

/// Prints (stderr) which objects of `graphs` were read as `mapped_to`, the
/// run's `data.unknown_object`, if it has one and anything was.
pub fn note_unseen<'a>(
    graphs: impl IntoIterator<Item = &'a Graph>,
    known: &Vocabulary,
    mapped_to: Option<&str>,
) {
    let Some(to) = mapped_to else { return };
    let mut unseen = UnseenObjects::default();
    for g in graphs {
        unseen.count(g, known);
    }
    if let Some(note) = unseen.note(to) {
        eprintln!("{note}");
    }
}

/// The error of a node whose object class the model does not know, for
/// either model's encoder.
pub fn unknown_object(object: &str, known: &Vocabulary) -> String {
    format!(
        "unknown object class {object:?}: the model knows {} ({UNKNOWN_OBJECT_HINT})",
        known.names().join(", ")
    )
}

/// What an unknown-object error adds: the way out, and that it is decided at
/// training time (eval and infer use the run's setting).
pub const UNKNOWN_OBJECT_HINT: &str = "to read unseen objects as a known class, train with data.unknown_object set: \
     it is a training setting, which eval and infer take from the run";

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::Node;

    #[test]
    fn unseen_objects_are_counted_by_name_and_reported_once() {
        let known = Vocabulary::from_names(["book", "face"]);
        let node = |o: &str| Node {
            object: o.into(),
            pos: [0.0; 3],
            line: 1,
            pose: vec![],
            feat: vec![],
            confidence: None,
        };
        let g = Graph {
            sample: "s".into(),
            frame: 0,
            robot: "0".into(),
            label: None,
            nodes: vec![node("face"), node("person"), node("crate"), node("person")],
        };
        let mut unseen = UnseenObjects::default();
        assert_eq!(unseen.note("book"), None);
        unseen.count(&g, &known);
        assert_eq!(
            unseen.note("book").unwrap(),
            "note: data.unknown_object = \"book\": 3 nodes of objects the model never saw were read as book: crate ×1, person ×2"
        );
    }
}
