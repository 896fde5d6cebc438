//! Augmentation by removing objects, as if the camera had missed them: at random
//! during training (`[augment]` in the config), or exhaustively as the homecare
//! seed did (`hoi augment`: every combination of removable objects).

use std::path::PathBuf;

use anyhow::{Result, bail};

use crate::config::Config;
use crate::data::Vocabulary;
use crate::data::{self, Graph, LabelPolicy};

/// More removable objects than this in one graph is a limit error for
/// `hoi augment` (2^n variants).
pub const MAX_REMOVABLE: usize = 16;

/// Which object classes may be removed: the configured ones, or all but the anchor.
pub fn is_removable(config: &Config, object: &str) -> bool {
    object != config.data.anchor
        && (config.augment.removable.is_empty()
            || config.augment.removable.iter().any(|r| r == object))
}

/// Per vocabulary index, whether that class may be removed.
pub fn removable_classes(config: &Config, objects: &Vocabulary) -> Vec<bool> {
    objects
        .names()
        .iter()
        .map(|o| is_removable(config, o))
        .collect()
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
pub fn combinations(g: &Graph, config: &Config) -> Result<Vec<Graph>> {
    let removable: Vec<usize> = (0..g.nodes.len())
        .filter(|&i| is_removable(config, &g.nodes[i].object))
        .collect();
    if removable.len() > MAX_REMOVABLE {
        bail!(
            "sample {:?} has {} removable objects: more than {MAX_REMOVABLE} would make 2^{} variants",
            g.sample,
            removable.len(),
            removable.len()
        );
    }
    let floor = config.data.min_nodes.max(2);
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

/// What `hoi augment` runs with: its flags as plain values (`cli/augment.rs`).
#[derive(Debug, Clone)]
pub struct AugmentOptions {
    /// A canonical CSV file or a seed wide-format folder.
    pub input: PathBuf,
    /// The expanded canonical CSV.
    pub out: PathBuf,
    /// Config giving data.anchor, augment.removable and data.min_nodes.
    pub config: Option<PathBuf>,
}

pub fn run(opts: &AugmentOptions) -> Result<()> {
    let config = match &opts.config {
        Some(p) => Config::load(p)?,
        None => Config::default(),
    };
    let dataset = config.load_data(&opts.input, LabelPolicy::Required)?;
    let anchor = &config.data.anchor;
    if !dataset
        .graphs
        .iter()
        .any(|g| g.nodes.iter().any(|n| &n.object == anchor))
    {
        // Every object is then removable, the person included.
        eprintln!(
            "warning: no object of {} is the anchor {anchor:?} (data.anchor{}), so the variants remove people too: pass --config with the data's anchor (for factory data, data.anchor = \"person\")",
            opts.input.display(),
            if opts.config.is_none() {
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
    let floor = config.data.min_nodes.max(2);
    for g in &dataset.graphs {
        let k = g
            .nodes
            .iter()
            .filter(|n| is_removable(&config, &n.object))
            .count();
        rows += variant_rows(g.nodes.len(), k.min(MAX_REMOVABLE), floor);
        if rows > config.data.max_rows as u128 {
            bail!(
                "the augmented file would hold more than {} rows (data.max_rows) by sample {:?}: hoi train could not load it; augment fewer graphs, name fewer augment.removable classes, or raise data.max_rows",
                config.data.max_rows,
                g.sample
            );
        }
        let group = dataset.groups.of(&g.sample).to_string();
        for v in combinations(g, &config)? {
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
        let config = Config::default();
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
        let config = Config::default();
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
        let mut config = Config::default();
        config.augment.removable = vec!["cup".into()];
        assert_eq!(
            combinations(&graph(&["face", "cup", "book", "salad"]), &config)
                .unwrap()
                .len(),
            2
        );
    }
}
