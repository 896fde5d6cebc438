//! Train / validation / test splits that respect how the data was recorded.
//!
//! Neighbouring frames of one recording are near copies (the seed's wide
//! files hold one row every half second of a scene held still), and `hoi
//! augment`'s variants of a scene share all but one object. A split that puts
//! either on both sides scores the model's memory. So the unit of a split is a
//! *scene* (a sample with its augmented variants `<sample>~<mask>`), and scenes
//! are assigned
//!
//! - `sample`: at random (the samples are independent episodes);
//! - `group`: by recording (the `group` column), whole recordings at random,
//!   stratified by label;
//! - `time`: within each recording, in contiguous blocks in recording order
//!   (train, then validation, then test), the first `data.split_gap` scenes
//!   after each border left out, so no two neighbouring frames sit on two sides.
//!
//! `auto` (the default) takes `time` for a wide folder, `group` for a file with
//! a `group` column when every label has recordings enough for a test share
//! (`time` otherwise, when each recording is one activity), `sample` otherwise.

use std::collections::{BTreeMap, HashMap};

use anyhow::{Result, bail};
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::config::{DataConfig, SplitRule};
pub use crate::data::Names;
use crate::data::fasthash::FastMap;
use crate::data::{Dataset, Graph, Grouping};

/// Graph indices per side, and the rule that put them there.
#[derive(Debug, Clone, PartialEq)]
pub struct Split {
    pub train: Vec<usize>,
    pub val: Vec<usize>,
    pub test: Vec<usize>,
    /// Graphs on no side: the borders of a `time` split.
    pub left_out: Vec<usize>,
    /// What was done, for `split.json` and the first line of `hoi train`.
    pub rule: String,
}

/// Where each sample went (`split.json`): each name once, in order of first
/// appearance.
#[derive(Debug, Clone, Serialize)]
pub struct SplitSamples {
    pub rule: String,
    pub train: Names,
    pub val: Names,
    pub test: Names,
    pub left_out: Names,
    /// The content fingerprint of every training and validation sample
    /// ([`crate::data::fingerprint`]), so that `hoi eval` recognises them in
    /// any file.
    pub seen: Seen,
}

/// Samples' fingerprints by name, in name order (`split.json` writes them
/// as a map from name to 16 hex digits).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Seen {
    names: Names,
    fingerprints: Vec<u64>,
}

impl Seen {
    /// `samples` (name, fingerprint), each name once.
    fn of(mut samples: Vec<(&str, u64)>) -> Self {
        samples.sort_unstable_by(|a, b| a.0.cmp(b.0));
        Self {
            names: samples.iter().map(|s| s.0).collect(),
            fingerprints: samples.iter().map(|s| s.1).collect(),
        }
    }

    pub fn len(&self) -> usize {
        self.fingerprints.len()
    }

    pub fn is_empty(&self) -> bool {
        self.fingerprints.is_empty()
    }

    /// Each name and its fingerprint, in name order.
    pub fn iter(&self) -> impl Iterator<Item = (&str, u64)> {
        self.names.iter().zip(self.fingerprints.iter().copied())
    }
}

impl Serialize for Seen {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_map(
            self.iter()
                .map(|(name, f)| (name, crate::data::fingerprint::hex(f))),
        )
    }
}

/// What a split reads of a graph: its sample (the name, and its number in
/// order of first appearance, which indexes the split's tables where a map
/// of millions of names would) and its label.
#[derive(Debug, Clone, Copy)]
pub struct Member<'a> {
    pub sample: &'a str,
    pub number: usize,
    pub label: Option<&'a str>,
}

/// The members of `graphs`, their samples numbered.
pub fn members(graphs: &[Graph]) -> Vec<Member<'_>> {
    let mut numbers: FastMap<&str, usize> = FastMap::default();
    graphs
        .iter()
        .map(|g| {
            let next = numbers.len();
            Member {
                sample: &g.sample,
                number: *numbers.entry(&g.sample).or_insert(next),
                label: g.label.as_deref(),
            }
        })
        .collect()
}

/// The members of the samples of `members` that come first, in order.
fn firsts<'m, 'a>(
    members: impl Iterator<Item = &'m Member<'a>>,
) -> impl Iterator<Item = &'m Member<'a>>
where
    'a: 'm,
{
    let mut seen: Vec<bool> = Vec::new();
    members.filter(move |g| {
        if seen.len() <= g.number {
            seen.resize(g.number + 1, false);
        }
        !std::mem::replace(&mut seen[g.number], true)
    })
}

/// The samples of `members` in order of first appearance, each once.
fn names<'m, 'a: 'm>(members: impl Iterator<Item = &'m Member<'a>>) -> Names {
    firsts(members).map(|g| g.sample).collect()
}

impl Split {
    /// The names of the samples on each side; `test_file`, when given, is the
    /// separate test data (all of it is the test side).
    pub fn samples(&self, graphs: &[Graph], test_file: Option<&[Graph]>) -> SplitSamples {
        use crate::data::fingerprint::{chain, of_graph};
        let of_graphs = members(graphs);
        let mut fingerprints = Vec::new();
        for (m, g) in of_graphs.iter().zip(graphs) {
            if fingerprints.len() <= m.number {
                fingerprints.resize(m.number + 1, 0);
            }
            fingerprints[m.number] = chain(fingerprints[m.number], of_graph(g));
        }
        let test_file = test_file.map(members);
        self.samples_of(&of_graphs, &fingerprints, test_file.as_deref())
    }

    /// As [`Split::samples`], of the graphs' members, each sample's
    /// fingerprint given by its number.
    pub fn samples_of(
        &self,
        graphs: &[Member],
        fingerprints: &[u64],
        test_file: Option<&[Member]>,
    ) -> SplitSamples {
        let of = |idx: &[usize]| names(idx.iter().map(|&i| &graphs[i]));
        let trained = self.train.iter().chain(&self.val).map(|&i| &graphs[i]);
        let seen = Seen::of(
            firsts(trained)
                .map(|g| (g.sample, fingerprints[g.number]))
                .collect(),
        );
        SplitSamples {
            seen,
            rule: self.rule.clone(),
            train: of(&self.train),
            val: of(&self.val),
            test: match test_file {
                Some(t) => names(t.iter()),
                None => of(&self.test),
            },
            left_out: of(&self.left_out),
        }
    }
}

/// The split of `data` that `cfg.split` asks for; `test_fraction` is 0 when a
/// separate test file is given. Deterministic for a seed.
pub fn split(data: &Dataset, cfg: &DataConfig, test_fraction: f64, seed: u64) -> Result<Split> {
    split_of(
        &members(&data.graphs),
        &data.groups,
        cfg,
        test_fraction,
        seed,
    )
}

/// As [`split`], of the graphs' members and the data's recordings.
pub fn split_of(
    graphs: &[Member],
    groups: &Grouping,
    cfg: &DataConfig,
    test_fraction: f64,
    seed: u64,
) -> Result<Split> {
    let data = Members { graphs, groups };
    let scenes = Scenes::of(graphs);
    let fractions = (test_fraction, cfg.val_fraction);
    let rule = choose_rule(&data, cfg, &scenes, fractions);
    let folds = Folds::of(cfg);
    let (side, rule_text, units) = sides(rule, &data, cfg, &scenes, fractions, seed)?;
    let rule_text = match folds {
        Some(f) => {
            // Every fold must test something: more folds than units would
            // train the same model again and again on empty test folds.
            if f.folds > units.count {
                bail!(
                    "data.folds = {}: the data has only {} {} to deal into folds, and each fold tests at least one: choose at most {} folds",
                    f.folds,
                    units.count,
                    units.what,
                    units.count
                );
            }
            format!(
                "{rule_text}; fold {} of {} tested, {}",
                f.fold + 1,
                f.folds,
                if f.validate {
                    format!(
                        "{} % of the other folds' units validate",
                        100.0 * cfg.val_fraction
                    )
                } else {
                    "no validation".to_string()
                }
            )
        }
        None => rule_text,
    };
    let mut split = Split {
        train: vec![],
        val: vec![],
        test: vec![],
        left_out: vec![],
        rule: rule_text,
    };
    for (i, g) in graphs.iter().enumerate() {
        match side[scenes.of[g.number]] {
            Side::Test => split.test.push(i),
            Side::Val => split.val.push(i),
            Side::Train => split.train.push(i),
            Side::Out => split.left_out.push(i),
        }
    }
    Ok(split)
}

/// The data a split reads: each graph's member, and the recordings.
struct Members<'a> {
    graphs: &'a [Member<'a>],
    groups: &'a Grouping,
}

/// The rule `data.split` names, with `auto` made concrete by the data's
/// recordings; warns when a split by sample would scatter recordings.
fn choose_rule(
    data: &Members,
    cfg: &DataConfig,
    scenes: &Scenes,
    fractions: (f64, f64),
) -> SplitRule {
    // Whether recordings are enough for strata: for a test fold's share in
    // cross-validation, for the test fraction otherwise.
    let strata = match Folds::of(cfg) {
        Some(f) => (1.0 / f.folds as f64, 0.0),
        None => fractions,
    };
    let rule = match cfg.split {
        SplitRule::Auto => match data.groups {
            Grouping::PatternFiles => SplitRule::Time,
            Grouping::Column(_) if groups_allow_strata(data, scenes, strata) => SplitRule::Group,
            Grouping::Column(_) => SplitRule::Time,
            Grouping::None => SplitRule::Sample,
        },
        rule => rule,
    };
    if rule == SplitRule::Sample && *data.groups != Grouping::None {
        eprintln!(
            "warning: data.split = \"sample\" on data with recordings ({}): neighbouring frames of one recording land on both sides, \
             so the test accuracy measures memory of near copies and overstates accuracy on a new recording; \
             leave data.split unset for a split by recording",
            match data.groups {
                Grouping::PatternFiles => "the pattern files of a wide folder",
                _ => "a `group` column",
            }
        );
    }
    rule
}

/// What a split deals out, for the check that every fold tests something:
/// how many of them the busiest stratum has, and what they are.
struct Units {
    count: usize,
    what: &'static str,
}

/// Each scene's side under `rule`, the rule in words for the run's split
/// note, and the units it deals out.
fn sides(
    rule: SplitRule,
    data: &Members,
    cfg: &DataConfig,
    scenes: &Scenes,
    fractions: (f64, f64),
    seed: u64,
) -> Result<(Vec<Side>, String, Units)> {
    let folds = Folds::of(cfg);
    Ok(match rule {
        SplitRule::Sample | SplitRule::Auto => (
            by_scene(&scenes.order, fractions, folds, seed),
            describe("sample", scenes, "at random"),
            Units {
                count: scenes.order.len(),
                what: "scenes (samples with their augmented variants)",
            },
        ),
        SplitRule::Group => {
            if *data.groups == Grouping::None {
                bail!(
                    "data.split = \"group\" needs recordings: a `group` column in the CSV (or a wide folder, one recording per pattern file)"
                );
            }
            let (side, groups, busiest) = by_group(data, scenes, fractions, folds, seed);
            (
                side,
                format!(
                    "group: {groups} recordings at random, stratified by label ({} scenes)",
                    scenes.order.len()
                ),
                Units {
                    count: busiest,
                    what: "recordings of any one label (a group split deals each label's recordings)",
                },
            )
        }
        SplitRule::Time => {
            let (side, groups, longest) = by_time(data, scenes, fractions, folds, cfg.split_gap);
            (
                side,
                format!(
                    "time: contiguous blocks within each of {groups} recording{} ({}), {} scene{} left out after each border",
                    if groups == 1 { "" } else { "s" },
                    if folds.is_some() {
                        "one block a fold; validation the last stretch of the training blocks"
                    } else {
                        "train, val, test in recording order"
                    },
                    cfg.split_gap,
                    if cfg.split_gap == 1 { "" } else { "s" }
                ),
                Units {
                    count: longest,
                    what: "scenes in the longest recording (a time split cuts each recording into blocks)",
                },
            )
        }
    })
}

fn describe(rule: &str, scenes: &Scenes, how: &str) -> String {
    let variants = scenes.samples - scenes.order.len();
    if variants == 0 {
        format!("{rule}: {} samples {how}", scenes.order.len())
    } else {
        format!(
            "{rule}: {} scenes {how}, each with its {variants} augmented variant(s) on its side",
            scenes.order.len()
        )
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Side {
    Train,
    Val,
    Test,
    Out,
}

/// Samples folded into scenes: `s~5` is a variant of `s` when `s` is a sample
/// of the same data (`hoi augment` writes the original beside its variants).
struct Scenes<'a> {
    /// Scene names in order of first appearance.
    order: Vec<&'a str>,
    /// Sample (by number) → index into `order`.
    of: Vec<usize>,
    samples: usize,
}

impl<'a> Scenes<'a> {
    fn of(graphs: &[Member<'a>]) -> Self {
        let variant_of = |s: &'a str| -> Option<&'a str> {
            s.rsplit_once('~')
                .filter(|(_, mask)| !mask.is_empty() && mask.bytes().all(|b| b.is_ascii_digit()))
                .map(|(base, _)| base)
        };
        // Names by number, only where some sample may be a variant.
        let numbers: FastMap<&str, usize> = if graphs.iter().any(|g| variant_of(g.sample).is_some())
        {
            graphs.iter().map(|g| (g.sample, g.number)).collect()
        } else {
            FastMap::default()
        };
        let samples = graphs.iter().map(|g| g.number + 1).max().unwrap_or(0);
        let mut order = Vec::new();
        let mut of = vec![usize::MAX; samples];
        // By the number of the sample that names it: a scene's index into `order`.
        let mut index = vec![usize::MAX; samples];
        for g in graphs {
            if of[g.number] != usize::MAX {
                continue;
            }
            let (scene, name) = variant_of(g.sample)
                .and_then(|base| numbers.get(base).map(|&n| (n, base)))
                .unwrap_or((g.number, g.sample));
            if index[scene] == usize::MAX {
                order.push(name);
                index[scene] = order.len() - 1;
            }
            of[g.number] = index[scene];
        }
        Self { order, of, samples }
    }
}

/// Cross-validation: fold `fold` of `folds` is the test side; the other
/// folds train, `data.val_fraction` of their units held out for validation
/// (as an ordinary split takes it from what the test side leaves), so that
/// each fold trains on about (K − 1)/K of the data, not (K − 2)/K.
#[derive(Debug, Clone, Copy)]
struct Folds {
    folds: usize,
    fold: usize,
    validate: bool,
}

impl Folds {
    fn of(cfg: &DataConfig) -> Option<Self> {
        (cfg.folds >= 2).then_some(Self {
            folds: cfg.folds,
            fold: cfg.fold,
            validate: cfg.val_fraction > 0.0,
        })
    }

    /// The side of the unit at `rank` of `n`: random orders deal folds
    /// round-robin, a recording (`contiguous`) is cut into K blocks.
    fn side(self, rank: usize, n: usize, val_fraction: f64, contiguous: bool) -> Side {
        let k = self.folds;
        let fold_of = |r: usize| if contiguous { r * k / n.max(1) } else { r % k };
        if fold_of(rank) == self.fold {
            return Side::Test;
        }
        if !self.validate {
            return Side::Train;
        }
        // Test units ranked below `r`, in closed form (the test fold is a
        // residue class, or one block [lo, hi)).
        let tested_below = |r: usize| {
            if contiguous {
                let lo = (self.fold * n).div_ceil(k);
                let hi = ((self.fold + 1) * n).div_ceil(k);
                r.clamp(lo, hi) - lo
            } else if r > self.fold {
                (r - self.fold).div_ceil(k)
            } else {
                0
            }
        };
        let training = n - tested_below(n);
        // At least one unit where there are two: a small stratum (a label's
        // few recordings) would otherwise round its validation away.
        let n_val = if training >= 2 {
            ((training as f64) * val_fraction).round().max(1.0) as usize
        } else {
            0
        };
        let index = rank - tested_below(rank);
        // A random order: its first units; a recording: its last stretch of
        // training frames, so that validation is one block (its borders get
        // the split gap like any other).
        let val = if contiguous {
            index >= training - n_val
        } else {
            index < n_val
        };
        if val { Side::Val } else { Side::Train }
    }
}

/// The side of the unit at `rank` of `n` (a shuffled order, or a recording's
/// order for `time`): by the fractions, or by fold.
fn side_of(
    rank: usize,
    n: usize,
    fractions: (f64, f64),
    folds: Option<Folds>,
    contiguous: bool,
) -> Side {
    if let Some(f) = folds {
        return f.side(rank, n, fractions.1, contiguous);
    }
    let (n_test, n_val) = sizes(n, fractions);
    let n_train = n - n_test - n_val;
    if contiguous {
        // In recording order: train, then validation, then test.
        if rank < n_train {
            Side::Train
        } else if rank < n_train + n_val {
            Side::Val
        } else {
            Side::Test
        }
    } else if rank < n_test {
        Side::Test
    } else if rank < n_test + n_val {
        Side::Val
    } else {
        Side::Train
    }
}

/// How many of `n` units go to test and to validation.
fn sizes(n: usize, (test_fraction, val_fraction): (f64, f64)) -> (usize, usize) {
    let n_test = ((n as f64) * test_fraction).round() as usize;
    let n_val = (((n - n_test) as f64) * val_fraction).round() as usize;
    (n_test, n_val)
}

/// Scenes at random. For data without variants this is the split hoi has always
/// made (samples shuffled in order of first appearance), so seeds keep their
/// meaning.
fn by_scene(order: &[&str], fractions: (f64, f64), folds: Option<Folds>, seed: u64) -> Vec<Side> {
    let mut shuffled: Vec<usize> = (0..order.len()).collect();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(1);
    shuffled.shuffle(&mut rng);
    let mut side = vec![Side::Train; order.len()];
    for (rank, &scene) in shuffled.iter().enumerate() {
        side[scene] = side_of(rank, order.len(), fractions, folds, false);
    }
    side
}

/// Each scene's recording and label (of its first graph), and the recordings
/// in order of first appearance.
fn recordings<'a>(
    data: &Members<'a>,
    scenes: &Scenes<'a>,
) -> (Vec<usize>, Vec<&'a str>, Vec<Option<&'a str>>) {
    let mut group_of_scene = vec![usize::MAX; scenes.order.len()];
    let mut label_of_group: Vec<Option<&str>> = Vec::new();
    let mut names: Vec<&str> = Vec::new();
    let mut index: HashMap<&str, usize> = HashMap::new();
    for g in data.graphs {
        let scene = scenes.of[g.number];
        if group_of_scene[scene] != usize::MAX {
            continue;
        }
        let name = data.groups.of(scenes.order[scene]);
        let k = *index.entry(name).or_insert_with(|| {
            names.push(name);
            label_of_group.push(g.label);
            names.len() - 1
        });
        group_of_scene[scene] = k;
    }
    (group_of_scene, names, label_of_group)
}

/// Whether a stratified group split gives every label a test share (or, with
/// a test file, a validation share).
fn groups_allow_strata(data: &Members, scenes: &Scenes, (tf, vf): (f64, f64)) -> bool {
    let (_, _, labels) = recordings(data, scenes);
    let mut per_label: BTreeMap<Option<&str>, usize> = BTreeMap::new();
    for l in labels {
        *per_label.entry(l).or_default() += 1;
    }
    let share = if tf > 0.0 { tf } else { vf };
    share == 0.0
        || per_label
            .values()
            .all(|&k| ((k as f64) * share).round() >= 1.0)
}

/// Whole recordings at random within each label (labels in name order, each
/// label's recordings shuffled by one seeded stream). Returns the sides and
/// the number of recordings.
fn by_group(
    data: &Members,
    scenes: &Scenes,
    fractions: (f64, f64),
    folds: Option<Folds>,
    seed: u64,
) -> (Vec<Side>, usize, usize) {
    let (group_of_scene, names, labels) = recordings(data, scenes);
    let mut per_label: BTreeMap<Option<&str>, Vec<usize>> = BTreeMap::new();
    for (k, l) in labels.iter().enumerate() {
        per_label.entry(*l).or_default().push(k);
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(2);
    let mut group_side = vec![Side::Train; names.len()];
    let busiest = per_label.values().map(Vec::len).max().unwrap_or(0);
    for groups in per_label.values_mut() {
        groups.shuffle(&mut rng);
        for (rank, &k) in groups.iter().enumerate() {
            group_side[k] = side_of(rank, groups.len(), fractions, folds, false);
        }
    }
    let side = group_of_scene.iter().map(|&k| group_side[k]).collect();
    (side, names.len(), busiest)
}

/// Within each recording, scenes in order: the first for training, then
/// validation, then test, the first `gap` scenes after each border left out. Returns
/// the sides, the number of recordings and the scenes of the longest.
fn by_time(
    data: &Members,
    scenes: &Scenes,
    fractions: (f64, f64),
    folds: Option<Folds>,
    gap: usize,
) -> (Vec<Side>, usize, usize) {
    let (group_of_scene, names, _) = recordings(data, scenes);
    let mut members: Vec<Vec<usize>> = vec![Vec::new(); names.len()];
    for (scene, &k) in group_of_scene.iter().enumerate() {
        members[k].push(scene);
    }
    let mut side = vec![Side::Train; scenes.order.len()];
    let longest = members.iter().map(Vec::len).max().unwrap_or(0);
    for list in &members {
        let n = list.len();
        let blocks: Vec<Side> = (0..n)
            .map(|pos| side_of(pos, n, fractions, folds, true))
            .collect();
        // Left out: the first `gap` scenes after each border between blocks.
        let mut since_border = usize::MAX;
        for (pos, &scene) in list.iter().enumerate() {
            if pos > 0 && blocks[pos] != blocks[pos - 1] {
                since_border = 0;
            }
            side[scene] = if since_border < gap {
                Side::Out
            } else {
                blocks[pos]
            };
            since_border = since_border.saturating_add(1);
        }
    }
    (side, names.len(), longest)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::Node;
    use std::collections::HashSet;

    fn graph(sample: &str, label: &str) -> Graph {
        Graph {
            sample: sample.into(),
            frame: 0,
            robot: "0".into(),
            label: Some(label.into()),
            nodes: vec![Node {
                object: "face".into(),
                pos: [0.0; 3],
                line: 1,
                ..Node::default()
            }],
        }
    }

    fn dataset(graphs: Vec<Graph>, groups: Grouping) -> Dataset {
        Dataset {
            graphs,
            groups,
            ..Dataset::default()
        }
    }

    fn config(rule: SplitRule) -> DataConfig {
        DataConfig {
            split: rule,
            ..DataConfig::default()
        }
    }

    fn samples(d: &Dataset, idx: &[usize]) -> HashSet<String> {
        idx.iter().map(|&i| d.graphs[i].sample.clone()).collect()
    }

    /// Two wide pattern files of 50 consecutive frames each.
    fn wide() -> Dataset {
        let graphs = (0..2)
            .flat_map(|p| {
                (1..=50).map(move |l| graph(&format!("pattern{p}:{l}"), &format!("a{p}")))
            })
            .collect();
        dataset(graphs, Grouping::PatternFiles)
    }

    #[test]
    fn a_wide_folder_splits_in_time_blocks_with_no_neighbours_across() {
        let d = wide();
        let s = split(&d, &config(SplitRule::Auto), 0.2, 7).unwrap();
        assert!(s.rule.starts_with("time:"), "{}", s.rule);
        let side_of = |sample: &str| {
            let i = d.graphs.iter().position(|g| g.sample == sample).unwrap();
            [&s.train, &s.val, &s.test, &s.left_out]
                .iter()
                .position(|v| v.contains(&i))
                .unwrap()
        };
        for p in 0..2 {
            for l in 1..50 {
                let (a, b) = (
                    side_of(&format!("pattern{p}:{l}")),
                    side_of(&format!("pattern{p}:{}", l + 1)),
                );
                // Neighbours share a side, or one of them is left out (3).
                assert!(
                    a == b || a == 3 || b == 3,
                    "frames {l}, {} of pattern{p}",
                    l + 1
                );
            }
        }
        // Each recording: 10 test frames at its end and 4 val frames, the first
        // 2 of each block left out.
        assert_eq!(s.test.len(), 2 * (10 - 2));
        assert_eq!(s.val.len(), 2 * (4 - 2));
        assert!(s.test.iter().all(|&i| {
            let line: usize = d.graphs[i]
                .sample
                .rsplit_once(':')
                .unwrap()
                .1
                .parse()
                .unwrap();
            line > 40
        }));
        assert_eq!(s.left_out.len(), 2 * 4);
        // And it is deterministic (no randomness at all).
        assert_eq!(s, split(&d, &config(SplitRule::Auto), 0.2, 8).unwrap());
    }

    #[test]
    fn augmented_variants_stay_with_their_scene() {
        let mut graphs = Vec::new();
        for s in 0..40 {
            graphs.push(graph(&format!("s{s}"), "a"));
            for m in 1..4 {
                graphs.push(graph(&format!("s{s}~{m}"), "a"));
            }
        }
        // A name with a tilde whose base is not a sample stands alone.
        graphs.push(graph("x~1", "a"));
        let d = dataset(graphs, Grouping::None);
        let s = split(&d, &config(SplitRule::Auto), 0.2, 3).unwrap();
        let scene = |name: &str| name.split('~').next().unwrap().to_string();
        let scenes = |idx: &[usize]| -> HashSet<String> {
            samples(&d, idx).iter().map(|n| scene(n)).collect()
        };
        assert!(scenes(&s.train).is_disjoint(&scenes(&s.test)));
        assert!(scenes(&s.train).is_disjoint(&scenes(&s.val)));
        assert!(scenes(&s.val).is_disjoint(&scenes(&s.test)));
        assert_eq!(s.test.len() % 4, 0, "whole scenes of 4 samples, x~1 aside");
        assert!(s.rule.contains("41 scenes"), "{}", s.rule);
    }

    #[test]
    fn groups_go_whole_and_stratified() {
        // 3 labels × 5 recordings × 6 samples.
        let mut graphs = Vec::new();
        let mut groups = HashMap::new();
        for l in 0..3 {
            for r in 0..5 {
                for k in 0..6 {
                    let name = format!("l{l}r{r}s{k}");
                    groups.insert(name.clone(), format!("rec{l}-{r}"));
                    graphs.push(graph(&name, &format!("label{l}")));
                }
            }
        }
        let d = dataset(graphs, Grouping::Column(groups));
        let s = split(&d, &config(SplitRule::Auto), 0.2, 5).unwrap();
        assert!(s.rule.starts_with("group:"), "{}", s.rule);
        let recs = |idx: &[usize]| -> HashSet<String> {
            idx.iter()
                .map(|&i| d.groups.of(&d.graphs[i].sample).to_string())
                .collect()
        };
        assert!(recs(&s.train).is_disjoint(&recs(&s.test)));
        assert!(recs(&s.train).is_disjoint(&recs(&s.val)));
        // One recording of each label in test (5 × 0.2).
        let labels: HashSet<String> = s
            .test
            .iter()
            .map(|&i| d.graphs[i].label.clone().unwrap())
            .collect();
        assert_eq!(labels.len(), 3);
        assert_eq!(recs(&s.test).len(), 3);
        assert_eq!(s, split(&d, &config(SplitRule::Auto), 0.2, 5).unwrap());
    }

    #[test]
    fn one_recording_per_label_falls_back_to_time_blocks() {
        let mut graphs = Vec::new();
        let mut groups = HashMap::new();
        for l in 0..3 {
            for k in 0..20 {
                let name = format!("l{l}s{k}");
                groups.insert(name.clone(), format!("rec{l}"));
                graphs.push(graph(&name, &format!("label{l}")));
            }
        }
        let d = dataset(graphs, Grouping::Column(groups));
        let s = split(&d, &config(SplitRule::Auto), 0.2, 5).unwrap();
        assert!(s.rule.starts_with("time:"), "{}", s.rule);
        let labels: HashSet<String> = s
            .test
            .iter()
            .map(|&i| d.graphs[i].label.clone().unwrap())
            .collect();
        assert_eq!(labels.len(), 3, "every label is tested");
    }

    /// K folds: every scene is tested exactly once, never beside its own
    /// recording's neighbours or variants, whatever the rule.
    #[test]
    fn each_fold_tests_a_different_part_and_all_parts_once() {
        let wide = wide();
        let mut groups = HashMap::new();
        let mut graphs = Vec::new();
        for l in 0..2 {
            for r in 0..6 {
                for k in 0..3 {
                    let name = format!("l{l}r{r}s{k}");
                    groups.insert(name.clone(), format!("rec{l}-{r}"));
                    graphs.push(graph(&name, &format!("label{l}")));
                }
            }
        }
        let grouped = dataset(graphs, Grouping::Column(groups));
        let plain = dataset(
            (0..30).map(|i| graph(&format!("s{i}"), "a")).collect(),
            Grouping::None,
        );
        for (d, prefix) in [(&wide, "time:"), (&grouped, "group:"), (&plain, "sample:")] {
            let mut tested: Vec<usize> = Vec::new();
            for fold in 0..3 {
                let cfg = DataConfig {
                    folds: 3,
                    fold,
                    ..DataConfig::default()
                };
                let s = split(d, &cfg, 0.0, 4).unwrap();
                assert!(s.rule.starts_with(prefix), "{}", s.rule);
                assert!(
                    s.rule.contains(&format!("fold {} of 3 tested", fold + 1)),
                    "{}",
                    s.rule
                );
                assert!(!s.test.is_empty() && !s.val.is_empty() && !s.train.is_empty());
                let (tr, te) = (samples(d, &s.train), samples(d, &s.test));
                assert!(tr.is_disjoint(&te));
                let recs = |idx: &[usize]| -> HashSet<String> {
                    idx.iter()
                        .map(|&i| d.groups.of(&d.graphs[i].sample).to_string())
                        .collect()
                };
                if prefix == "group:" {
                    assert!(recs(&s.train).is_disjoint(&recs(&s.test)));
                }
                tested.extend(&s.test);
            }
            tested.sort_unstable();
            let once = tested.windows(2).all(|w| w[0] != w[1]);
            assert!(once, "{prefix} a graph tested twice");
            if prefix != "time:" {
                assert_eq!(
                    tested.len(),
                    d.graphs.len(),
                    "{prefix} every graph tested once"
                );
            }
        }
    }

    #[test]
    fn group_without_recordings_is_an_error_naming_the_column() {
        let d = dataset(vec![graph("a", "x"), graph("b", "y")], Grouping::None);
        let e = split(&d, &config(SplitRule::Group), 0.2, 1).unwrap_err();
        assert!(e.to_string().contains("a `group` column"), "{e}");
    }

    fn graphs(samples: usize, frames: u64) -> Vec<Graph> {
        (0..samples)
            .flat_map(|s| {
                (0..frames).map(move |f| Graph {
                    sample: format!("s{s}"),
                    frame: f,
                    robot: "0".into(),
                    label: Some("a".into()),
                    nodes: vec![Node {
                        object: "face".into(),
                        pos: [0.0; 3],
                        line: 1,
                        ..Node::default()
                    }],
                })
            })
            .collect()
    }

    #[test]
    fn split_is_by_sample_seeded_and_sized() {
        let data = crate::data::Dataset {
            graphs: graphs(100, 3),
            ..Default::default()
        };
        let gs = &data.graphs;
        let cfg = crate::config::DataConfig::default();
        let s = split(&data, &cfg, 0.2, 7).unwrap();
        assert_eq!(s.test.len(), 20 * 3);
        assert_eq!(s.val.len(), 8 * 3);
        assert_eq!(s.train.len(), 72 * 3);
        assert_eq!(s.rule, "sample: 100 samples at random");
        let side = |idx: &[usize]| {
            idx.iter()
                .map(|&i| gs[i].sample.clone())
                .collect::<std::collections::HashSet<_>>()
        };
        assert!(side(&s.train).is_disjoint(&side(&s.test)));
        assert!(side(&s.train).is_disjoint(&side(&s.val)));
        assert_eq!(s, split(&data, &cfg, 0.2, 7).unwrap());
        assert_ne!(s, split(&data, &cfg, 0.2, 8).unwrap());
    }
}
