//! Augmentation by removing objects, as if the camera had missed them: at random
//! during training (`[augment]` in the config), or exhaustively as the homecare
//! seed did (`hoi augment`: every combination of removable objects).

use std::path::PathBuf;

use anyhow::{Result, bail};

use crate::data::{self, Dataset, Graph, Vocabulary};

/// More removable objects than this in one graph is a limit error for
/// `hoi augment` (2^n variants).
pub const MAX_REMOVABLE: usize = 16;

/// Which objects may be removed, and how many nodes a variant keeps
/// (a config's `removal()`: `data.anchor`, `augment.removable`,
/// `data.min_nodes`).
#[derive(Debug, Clone, PartialEq)]
pub struct Removal {
    /// Never removed: the person the graph is about.
    pub anchor: String,
    /// Classes that may be removed; empty = every class but the anchor.
    pub removable: Vec<String>,
    /// A variant keeps at least this many nodes (and 2).
    pub min_nodes: usize,
}

impl Removal {
    /// Whether an object of this class may be removed: a configured one, or
    /// any but the anchor.
    pub fn allows(&self, object: &str) -> bool {
        object != self.anchor
            && (self.removable.is_empty() || self.removable.iter().any(|r| r == object))
    }
}

/// Per vocabulary index, whether that class may be removed.
pub fn removable_classes(removal: &Removal, objects: &Vocabulary) -> Vec<bool> {
    objects.names().iter().map(|o| removal.allows(o)).collect()
}

/// Rows of the variants [`combinations`] makes of a graph of `n` nodes, `k`
/// of them removable: Σ over r removed (keeping `floor`) of C(k, r) · (n − r).
fn variant_rows(n: usize, k: usize, floor: usize) -> u128 {
    let mut binomial: u128 = 1; // C(k, r)
    let mut rows = 0;
    for r in 0..=k {
        if n >= r + floor {
            rows += binomial * (n - r) as u128;
        }
        binomial = binomial * (k - r) as u128 / (r as u128 + 1);
    }
    rows
}

/// The graph and every variant with a subset of its removable objects removed,
/// keeping at least `min_nodes` (and 2) nodes. The original comes first.
pub fn combinations(g: &Graph, removal: &Removal) -> Result<Vec<Graph>> {
    let removable: Vec<usize> = (0..g.nodes.len())
        .filter(|&i| removal.allows(&g.nodes[i].object))
        .collect();
    if removable.len() > MAX_REMOVABLE {
        bail!(
            "sample {:?} has {} removable objects: more than {MAX_REMOVABLE} would make 2^{} variants",
            g.sample,
            removable.len(),
            removable.len()
        );
    }
    let floor = removal.min_nodes.max(2);
    let mut out = Vec::new();
    for mask in 0u32..(1 << removable.len()) {
        let removed = mask.count_ones() as usize;
        if g.nodes.len() - removed < floor {
            continue;
        }
        let gone = |i: usize| {
            removable
                .iter()
                .enumerate()
                .any(|(b, &r)| r == i && mask & (1 << b) != 0)
        };
        let mut v = g.clone();
        v.nodes = g
            .nodes
            .iter()
            .enumerate()
            .filter(|(i, _)| !gone(*i))
            .map(|(_, n)| n.clone())
            .collect();
        if mask != 0 {
            v.sample = format!("{}~{mask}", g.sample);
        }
        out.push(v);
    }
    Ok(out)
}

/// What `hoi augment` runs with, as plain values (`cli/augment.rs` reads
/// the config and the data).
#[derive(Debug, Clone)]
pub struct AugmentOptions {
    /// Where the data came from (a canonical CSV file or a seed wide-format
    /// folder), for messages.
    pub input: PathBuf,
    /// The expanded canonical CSV.
    pub out: PathBuf,
    /// What may be removed.
    pub removal: Removal,
    /// `data.max_rows`: the augmented file must stay loadable.
    pub max_rows: usize,
    /// Whether the removal rules are the defaults (no `--config`): the
    /// missing-anchor warning then says so.
    pub defaults: bool,
}

pub fn run(dataset: &Dataset, opts: &AugmentOptions) -> Result<()> {
    let anchor = &opts.removal.anchor;
    if !dataset
        .graphs
        .iter()
        .any(|g| g.nodes.iter().any(|n| &n.object == anchor))
    {
        // Every object is then removable, the person included.
        eprintln!(
            "warning: no object of {} is the anchor {anchor:?} (data.anchor{}), so the variants remove people too: pass --config with the data's anchor (for factory data, data.anchor = \"person\")",
            opts.input.display(),
            if opts.defaults {
                ", the default without --config"
            } else {
                ""
            }
        );
    }
    let mut out = Vec::new();
    // Each variant keeps its source's recording (the source itself where the
    // input names none), so that a split keeps a scene's variants together
    // and, for a wide folder, a pattern file's frames in time order.
    let mut groups: std::collections::HashMap<String, String> = Default::default();
    // The file must be one `hoi train` can load: its rows are counted before
    // each graph's variants are built, so memory stays within the limit too.
    let mut rows: u128 = 0;
    let floor = opts.removal.min_nodes.max(2);
    for g in &dataset.graphs {
        let k = g
            .nodes
            .iter()
            .filter(|n| opts.removal.allows(&n.object))
            .count();
        rows += variant_rows(g.nodes.len(), k.min(MAX_REMOVABLE), floor);
        if rows > opts.max_rows as u128 {
            bail!(
                "the augmented file would hold more than {} rows (data.max_rows) by sample {:?}: hoi train could not load it; augment fewer graphs, name fewer augment.removable classes, or raise data.max_rows",
                opts.max_rows,
                g.sample
            );
        }
        let group = dataset.groups.of(&g.sample).to_string();
        for v in combinations(g, &opts.removal)? {
            groups.insert(v.sample.clone(), group.clone());
            out.push(v);
        }
    }
    let mut bytes = Vec::new();
    data::write_canonical_grouped(&mut bytes, &out, &|g| groups[&g.sample].clone())?;
    crate::files::write_data(&opts.out, &bytes)?;
    eprintln!(
        "wrote {} graphs ({} originals and {} variants) to {}",
        out.len(),
        dataset.graphs.len(),
        out.len() - dataset.graphs.len(),
        opts.out.display()
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::Node;

    #[test]
    fn variant_rows_count_what_combinations_write() {
        let config = crate::config::Config::default().removal();
        let node = |o: &str| Node {
            object: o.into(),
            pos: [0.0; 3],
            line: 1,
            ..Node::default()
        };
        for extra in 0..6 {
            let mut nodes = vec![node("face")];
            nodes.extend((0..extra).map(|_| node("cup")));
            let g = Graph {
                sample: "s".into(),
                frame: 0,
                robot: "0".into(),
                label: Some("a".into()),
                nodes,
            };
            let written: usize = combinations(&g, &config)
                .unwrap()
                .iter()
                .map(|v| v.nodes.len())
                .sum();
            assert_eq!(
                variant_rows(extra + 1, extra, 2),
                written as u128,
                "{extra} cups"
            );
        }
    }

    fn graph(objects: &[&str]) -> Graph {
        Graph {
            sample: "s".into(),
            frame: 0,
            robot: "0".into(),
            label: Some("eat".into()),
            nodes: objects
                .iter()
                .map(|o| Node {
                    object: o.to_string(),
                    pos: [0.0; 3],
                    line: 1,
                    ..Node::default()
                })
                .collect(),
        }
    }

    #[test]
    fn every_combination_by_hand() {
        // face + 3 removable objects, at least 2 nodes left: remove none (1),
        // one (3) or two (3) of them; removing all three would leave the face alone.
        let config = crate::config::Config::default().removal();
        let all = combinations(&graph(&["face", "cup", "book", "salad"]), &config).unwrap();
        assert_eq!(all.len(), 7);
        assert_eq!(all[0].sample, "s");
        assert!(
            all.iter()
                .all(|g| g.nodes[0].object == "face" && g.nodes.len() >= 2)
        );
        let mut sets: Vec<Vec<String>> = all
            .iter()
            .map(|g| g.nodes.iter().map(|n| n.object.clone()).collect())
            .collect();
        sets.sort();
        sets.dedup();
        assert_eq!(sets.len(), 7, "all different");
        // Only the configured classes are removable.
        let mut config = crate::config::Config::default().removal();
        config.removable = vec!["cup".into()];
        assert_eq!(
            combinations(&graph(&["face", "cup", "book", "salad"]), &config)
                .unwrap()
                .len(),
            2
        );
    }
}
