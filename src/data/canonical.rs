//! The canonical long CSV: one row per detected node, columns found by name
//! in the header (`sample`, `label`, `object`, `x, y, z` or `u, v, depth`,
//! and optional `frame`, `robot`, `group`, `confidence`, `pose_*`, `feat_*`).
//! See `docs/data-format.md`.

use std::collections::HashMap;
use std::hash::BuildHasher;
use std::io::Read;
use std::path::{Path, PathBuf};

use anyhow::Result;

use super::camera::Camera;
use super::error::{DataError, csv_error, err};
use super::fasthash::{FastBuild, FastMap};
use super::limits::{GRAPH_END, Limits, LineGuard};
use super::{Dataset, Graph, Grouping, Node};

/// What the reader demands of each row.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LabelPolicy {
    /// Training and evaluation: every row needs a non-empty label.
    Required,
    /// Inference: labels may be absent or empty.
    Optional,
}

/// Reads a whole canonical CSV from `input` (`path` names it in errors).
pub fn read_canonical(
    input: impl Read,
    path: &Path,
    labels: LabelPolicy,
    camera: Option<&Camera>,
    limits: Limits,
) -> Result<Dataset> {
    let (graphs, rest) = gather(input, path, labels, camera, limits, Vec::<Graph>::new())?;
    Ok(Dataset { graphs, ..rest })
}

/// Where [`gather`] keeps the graphs it reads: a `Vec<Graph>` for a
/// [`Dataset`], a [`Packed`](super::Packed) set for training.
pub(super) trait Gathered {
    fn count(&self) -> usize;
    /// Whether graph `i` is the graph of (`sample`, `frame`, `robot`).
    fn is(&self, i: usize, sample: &str, frame: u64, robot: &str) -> bool;
    fn sample(&self, i: usize) -> &str;
    fn label(&self, i: usize) -> Option<&str>;
    /// The line of graph `i`'s first row.
    fn line(&self, i: usize) -> u64;
    /// A new graph, without nodes, of `row`'s sample, frame, robot and label;
    /// `sample` is the sample's number, in order of first appearance.
    fn start(&mut self, row: &RowRef<'_>, sample: usize);
    /// `row` as the next node of graph `i`.
    fn push(&mut self, i: usize, row: RowRef<'_>);
    /// Graph `i` is most likely complete: its spare capacity can go back.
    fn shrink(&mut self, i: usize);
}

impl Gathered for Vec<Graph> {
    fn count(&self) -> usize {
        self.len()
    }

    fn is(&self, i: usize, sample: &str, frame: u64, robot: &str) -> bool {
        let g = &self[i];
        g.frame == frame && g.sample == sample && g.robot == robot
    }

    fn sample(&self, i: usize) -> &str {
        &self[i].sample
    }

    fn label(&self, i: usize) -> Option<&str> {
        self[i].label.as_deref()
    }

    fn line(&self, i: usize) -> u64 {
        self[i].line()
    }

    fn start(&mut self, row: &RowRef<'_>, _: usize) {
        self.push(Graph {
            sample: row.sample.to_string(),
            frame: row.frame,
            robot: row.robot.to_string(),
            label: row.label.map(str::to_string),
            nodes: Vec::new(),
        });
    }

    fn push(&mut self, i: usize, row: RowRef<'_>) {
        self[i].nodes.push(row.into_node());
    }

    fn shrink(&mut self, i: usize) {
        self[i].nodes.shrink_to_fit();
    }
}

/// Reads a whole canonical CSV into `graphs`; returns them and the dataset's
/// other fields (its `graphs` left empty).
pub(super) fn gather<G: Gathered>(
    input: impl Read,
    path: &Path,
    labels: LabelPolicy,
    camera: Option<&Camera>,
    limits: Limits,
    mut graphs: G,
) -> Result<(G, Dataset)> {
    let mut reader = CanonicalReader::new(input, path, labels, camera, limits)?;
    let mut rows = 0usize;
    // Rows of one graph need not be adjacent in a file: group by key, (sample,
    // frame, robot), indexed by its hash: the last graph of each hash, and for
    // each graph the one before it of the same hash (`usize::MAX`: none), so
    // that no key is copied. Rows mostly are adjacent, so a row of the graph
    // before it skips the lookups: its sample's label and group were checked
    // on that graph's rows.
    let mut index: FastMap<u64, usize> = FastMap::default();
    let mut next_of_hash: Vec<usize> = Vec::new();
    let keys = FastBuild::default();
    // A sample's label is its first graph's, found the same way.
    let mut samples = FirstGraphs::default();
    let mut groups = PerSample::new("group");
    let (label_column, group_column) = (reader.label_column(), reader.group_column());
    // The graph of the row before, and that row's group.
    let mut last: Option<usize> = None;
    let mut last_group: Option<String> = None;
    let mut masked = 0;
    loop {
        let row = match reader.parse_record()? {
            Parsed::Row(row) => row,
            Parsed::GraphEnd => continue,
            Parsed::Masked => {
                masked += 1;
                continue;
            }
            Parsed::End => break,
        };
        rows += 1;
        if rows > limits.max_rows {
            return Err(err(
                path,
                row.line,
                0,
                format!(
                    "more than {} rows (data.max_rows): raise the limit in the config, or stream the file to `hoi infer` on stdin",
                    limits.max_rows
                ),
            )
            .into());
        }
        let same = last.filter(|&i| graphs.is(i, row.sample, row.frame, row.robot));
        // The row's sample's number, found where its graph may be new.
        let mut sample = None;
        // The graph's label is its first row's, which is the sample's.
        if same.is_none_or(|i| graphs.label(i) != row.label) {
            let hash = keys.hash_one(row.sample);
            sample = Some(match samples.find(hash, row.sample, &graphs) {
                Some(s) if graphs.label(samples.first[s]) != row.label => {
                    let first = samples.first[s];
                    return Err(differs(
                        ("label", label_column),
                        row.sample,
                        (row.label, row.line),
                        (graphs.label(first), graphs.line(first)),
                        path,
                    )
                    .into());
                }
                Some(s) => s,
                // A new sample: its first graph is the one this row starts.
                None => samples.add(hash, graphs.count()),
            });
        }
        if row.group.is_some() && (same.is_none() || last_group.as_deref() != row.group) {
            groups.check(row.sample, row.group, row.line, group_column, path)?;
        }
        let slot = match same {
            Some(i) => i,
            None => {
                let hash = keys.hash_one((row.sample, row.frame, row.robot));
                let mut found = index.get(&hash).copied().unwrap_or(usize::MAX);
                while found != usize::MAX && !graphs.is(found, row.sample, row.frame, row.robot) {
                    found = next_of_hash[found];
                }
                if found == usize::MAX {
                    // The newest graph, left for a new one, is most likely
                    // complete: its spare capacity (a vector of nodes grows
                    // to 8 for 5 nodes, 300 B to spare) goes back to the
                    // allocator for the graphs after it. Once a graph: a
                    // graph read again later grows as any vector does.
                    if let Some(prev) = last.filter(|&p| p + 1 == graphs.count()) {
                        graphs.shrink(prev);
                    }
                    found = graphs.count();
                    next_of_hash.push(index.insert(hash, found).unwrap_or(usize::MAX));
                    // A row that is not its graph's before it had its sample found.
                    graphs.start(&row, sample.expect("the sample of a new graph's row"));
                }
                found
            }
        };
        last = Some(slot);
        if last_group.as_deref() != row.group {
            last_group = row.group.map(str::to_string);
        }
        graphs.push(slot, row);
    }
    reader.masked += masked;
    if graphs.count() == 0 {
        return Err(err(path, 0, 0, "no data rows after the header").into());
    }
    let groups = if reader.has_group() {
        let every = samples.first.iter().map(|&g| graphs.sample(g));
        Grouping::Column(groups.every_sample(every, path, reader.group_column())?)
    } else {
        Grouping::None
    };
    let rest = Dataset {
        graphs: Vec::new(),
        skipped_rows: 0,
        masked_rows: reader.masked_rows(),
        has_frame: reader.has_frame(),
        has_robot: reader.has_robot(),
        pose_dim: reader.pose_dim(),
        feat_dim: reader.feat_dim(),
        groups,
    };
    Ok((graphs, rest))
}

/// The samples read so far, numbered in order of first appearance, each by
/// its first graph (whose label and first line are the sample's first
/// row's), found by the sample's hash through a chain of the samples that
/// share it: no sample's name is copied.
#[derive(Default)]
struct FirstGraphs {
    /// The last sample of each hash (an index into `first`).
    by_hash: FastMap<u64, usize>,
    /// Each sample's first graph, in order of first appearance.
    first: Vec<usize>,
    /// For each sample, the one before it of the same hash (`usize::MAX`: none).
    next_of_hash: Vec<usize>,
}

impl FirstGraphs {
    /// The number of `sample` (whose hash is `hash`), if it was read.
    fn find(&self, hash: u64, sample: &str, graphs: &impl Gathered) -> Option<usize> {
        let mut s = self.by_hash.get(&hash).copied().unwrap_or(usize::MAX);
        while s != usize::MAX {
            if graphs.sample(self.first[s]) == sample {
                return Some(s);
            }
            s = self.next_of_hash[s];
        }
        None
    }

    /// A new sample of hash `hash` whose first graph is `graph`: its number.
    fn add(&mut self, hash: u64, graph: usize) -> usize {
        let s = self.first.len();
        self.first.push(graph);
        self.next_of_hash
            .push(self.by_hash.insert(hash, s).unwrap_or(usize::MAX));
        s
    }
}

/// The error of a row whose `what` (in `column`) is not its sample's: the
/// row's value and line, then the sample's first.
fn differs(
    (what, column): (&str, usize),
    sample: &str,
    (value, line): (Option<&str>, u64),
    (first, first_line): (Option<&str>, u64),
    path: &Path,
) -> DataError {
    err(
        path,
        line,
        column,
        format!(
            "{what} {:?} of sample {sample:?} differs from {:?} on line {first_line}: all rows of a sample share one {what}",
            value.unwrap_or(""),
            first.unwrap_or(""),
        ),
    )
}

/// A value every row of a sample shares where it gives one (its group): the
/// first such row's value and line are kept, and a row that differs is an
/// error naming both lines.
struct PerSample {
    what: &'static str,
    first: FastMap<String, (Option<String>, u64)>,
}

impl PerSample {
    fn new(what: &'static str) -> Self {
        Self {
            what,
            first: FastMap::default(),
        }
    }

    fn check(
        &mut self,
        sample: &str,
        value: Option<&str>,
        line: u64,
        column: usize,
        path: &Path,
    ) -> Result<(), DataError> {
        match self.first.get(sample) {
            Some((first, first_line)) if first.as_deref() != value => Err(differs(
                (self.what, column),
                sample,
                (value, line),
                (first.as_deref(), *first_line),
                path,
            )),
            Some(_) => Ok(()),
            None => {
                self.first
                    .insert(sample.to_string(), (value.map(str::to_string), line));
                Ok(())
            }
        }
    }

    /// The group of every sample of `all` (the file's, in order of first
    /// appearance): a sample whose every row left the group empty is an
    /// error, the first such named.
    fn every_sample<'a>(
        self,
        mut all: impl Iterator<Item = &'a str>,
        path: &Path,
        column: usize,
    ) -> Result<HashMap<String, String>, DataError> {
        if let Some(missing) = all.find(|s| !self.first.contains_key(*s)) {
            return Err(err(
                path,
                0,
                column,
                format!(
                    "sample {missing:?} has an empty `group` on every row: give each sample its recording, or drop the column"
                ),
            ));
        }
        Ok((self.first.into_iter())
            .filter_map(|(s, (g, _))| Some((s, g?)))
            .collect())
    }
}

/// What a stream reader gives: a row, or the end of the graph being read.
// A row is moved once, straight into its graph: boxing it would cost an
// allocation a row for no memory saved (one item lives at a time).
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone)]
pub enum Item {
    Row(Row),
    GraphEnd,
}

/// One parsed canonical row.
#[derive(Debug, Clone)]
pub struct Row {
    pub sample: String,
    pub frame: u64,
    pub robot: String,
    pub label: Option<String>,
    /// The `group` column (a recording or session), when the file has one.
    pub group: Option<String>,
    pub node: Node,
}

/// Column positions of the canonical format, found by name in the header.
#[derive(Debug, Clone)]
struct Columns {
    sample: usize,
    label: Option<usize>,
    object: usize,
    position: Position,
    frame: Option<usize>,
    robot: Option<usize>,
    group: Option<usize>,
    /// The detector's or pose estimator's score of the row, in [0, 1].
    confidence: Option<usize>,
    /// `pose_0` … `pose_K`, in index order.
    pose: Vec<usize>,
    /// `feat_0` … `feat_K`, in index order.
    feat: Vec<usize>,
}

/// The columns `{prefix}0` … `{prefix}K` of a header, in index order. Gaps and
/// duplicates are an error at line 1: a vector's length is its column count.
fn numbered_columns(
    header: &csv::StringRecord,
    prefix: &str,
    file: &Path,
) -> Result<Vec<usize>, DataError> {
    let mut found: Vec<(usize, usize)> = Vec::new();
    for (col, name) in header.iter().enumerate() {
        let Some(rest) = name.strip_prefix(prefix) else {
            continue;
        };
        let Ok(k) = rest.parse::<usize>() else {
            continue;
        };
        if found.iter().any(|&(j, _)| j == k) {
            return Err(err(
                file,
                1,
                col + 1,
                format!("column `{name}` appears twice in the header"),
            ));
        }
        found.push((k, col));
    }
    found.sort_unstable();
    for (expected, &(k, _)) in found.iter().enumerate() {
        if k != expected {
            return Err(err(
                file,
                1,
                0,
                format!(
                    "columns {prefix}0 … {prefix}{}: `{prefix}{expected}` is missing (a vector's columns are numbered from 0 without gaps)",
                    found.last().map_or(0, |l| l.0)
                ),
            ));
        }
    }
    Ok(found.into_iter().map(|(_, col)| col).collect())
}

/// A header hoi can read: comma-separated (a header that is one field holding
/// `;`, tabs or `|` is another separator's), and each column named once (hoi
/// would otherwise read the first and ignore the other without a word).
fn check_header(header: &csv::StringRecord, file: &Path) -> Result<(), DataError> {
    if header.len() == 1 {
        let only = &header[0];
        let separator = [(';', "`;`"), ('\t', "tab"), ('|', "`|`")]
            .into_iter()
            .find(|(c, _)| only.contains(*c));
        if let Some((_, name)) = separator {
            return Err(err(
                file,
                1,
                0,
                format!(
                    "the header looks {name}-separated ({only:?}), but hoi reads comma-separated files: convert it (for example, `tr ';' ','`)"
                ),
            ));
        }
    }
    for (col, name) in header.iter().enumerate() {
        if name.is_empty() {
            continue;
        }
        if let Some(first) = header.iter().position(|h| h == name)
            && first < col
        {
            return Err(err(
                file,
                1,
                col + 1,
                format!(
                    "column `{name}` appears twice in the header (columns {} and {}): name each column once",
                    first + 1,
                    col + 1
                ),
            ));
        }
    }
    Ok(())
}

/// Where a row's position comes from.
#[derive(Debug, Clone)]
enum Position {
    /// Columns `x`, `y`, `z`: metres.
    Xyz([usize; 3]),
    /// Columns `u`, `v`, `depth`: a pixel and its depth, lifted with the camera.
    Pixel([usize; 3], Camera),
}

/// What one record of the input gives [`CanonicalReader::next_item`].
#[allow(clippy::large_enum_variant)] // as `Item`: one lives at a time
enum Record {
    Item(Item),
    /// A row below `data.min_keypoint_confidence`, dropped.
    Masked,
    End,
}

/// A record as [`CanonicalReader::parse_record`] gives it.
enum Parsed<'a> {
    Row(RowRef<'a>),
    GraphEnd,
    /// A row below `data.min_keypoint_confidence`, dropped.
    Masked,
    End,
}

/// A [`Row`] whose names are borrowed from the reader's record.
pub(super) struct RowRef<'a> {
    pub(super) sample: &'a str,
    pub(super) frame: u64,
    pub(super) robot: &'a str,
    pub(super) label: Option<&'a str>,
    pub(super) group: Option<&'a str>,
    pub(super) object: &'a str,
    pub(super) pos: [f32; 3],
    pub(super) line: u64,
    pub(super) pose: Vec<f32>,
    pub(super) feat: Vec<f32>,
    pub(super) confidence: Option<f32>,
}

impl RowRef<'_> {
    fn into_row(self) -> Row {
        Row {
            sample: self.sample.to_string(),
            frame: self.frame,
            robot: self.robot.to_string(),
            label: self.label.map(str::to_string),
            group: self.group.map(str::to_string),
            node: self.into_node(),
        }
    }

    fn into_node(self) -> Node {
        Node {
            object: self.object.to_string(),
            pos: self.pos,
            line: self.line,
            pose: self.pose,
            feat: self.feat,
            confidence: self.confidence,
        }
    }
}

/// A streaming reader of canonical rows: memory stays bounded whatever the file size.
pub struct CanonicalReader<R: Read> {
    csv: csv::Reader<LineGuard<R>>,
    pub(super) file: PathBuf,
    columns: Columns,
    record: csv::StringRecord,
    /// Fields in the header: every row must have as many.
    header_len: usize,
    labels_required: bool,
    pub(super) limits: Limits,
    /// Rows dropped for a confidence below `limits.min_confidence`.
    masked: usize,
}

impl<R: Read> CanonicalReader<R> {
    /// `camera` lifts `u, v, depth` rows to 3-D points (config `[camera]`).
    pub fn new(
        input: R,
        file: &Path,
        labels: LabelPolicy,
        camera: Option<&Camera>,
        limits: Limits,
    ) -> Result<Self, DataError> {
        let mut csv = csv::ReaderBuilder::new()
            .has_headers(true)
            .flexible(true)
            .trim(csv::Trim::All)
            .from_reader(LineGuard::with_graph_ends(input, limits.max_line_bytes));
        let header = match csv.headers() {
            Ok(h) => h.clone(),
            Err(e) => return Err(csv_error(file, e)),
        };
        if header.is_empty() || (header.len() == 1 && header[0].is_empty()) {
            return Err(err(
                file,
                0,
                0,
                "the file is empty: expected a header row naming sample,label,object,x,y,z",
            ));
        }
        check_header(&header, file)?;
        let find = |name: &str| header.iter().position(|h| h == name);
        let require = |name: &str| {
            find(name).ok_or_else(|| {
                err(
                    file,
                    1,
                    0,
                    format!(
                        "missing column `{name}` in the header (found: {}); required: sample, object, x, y, z{}",
                        header.iter().collect::<Vec<_>>().join(","),
                        if labels == LabelPolicy::Required { ", label" } else { "" }
                    ),
                )
            })
        };
        let columns = Columns {
            sample: require("sample")?,
            label: if labels == LabelPolicy::Required {
                Some(require("label")?)
            } else {
                find("label")
            },
            object: require("object")?,
            position: match (find("x"), find("u"), camera) {
                // Without x but with u, v, depth: a pixel detection to lift.
                (None, Some(_), Some(cam)) => Position::Pixel(
                    [require("u")?, require("v")?, require("depth")?],
                    cam.clone(),
                ),
                (None, Some(_), None) => {
                    return Err(err(
                        file,
                        1,
                        0,
                        "columns u, v, depth need the camera intrinsics: add a [camera] section (fx, fy, cx, cy) to the config",
                    ));
                }
                _ => Position::Xyz([require("x")?, require("y")?, require("z")?]),
            },
            frame: find("frame"),
            robot: find("robot"),
            group: find("group"),
            confidence: find("confidence"),
            pose: numbered_columns(&header, "pose_", file)?,
            feat: numbered_columns(&header, "feat_", file)?,
        };
        Ok(Self {
            csv,
            file: file.to_path_buf(),
            header_len: header.len(),
            columns,
            record: csv::StringRecord::new(),
            labels_required: labels == LabelPolicy::Required,
            limits,
            masked: 0,
        })
    }

    pub fn has_frame(&self) -> bool {
        self.columns.frame.is_some()
    }

    pub fn has_robot(&self) -> bool {
        self.columns.robot.is_some()
    }

    pub fn has_group(&self) -> bool {
        self.columns.group.is_some()
    }

    fn group_column(&self) -> usize {
        self.columns.group.map_or(0, |c| c + 1)
    }

    pub fn pose_dim(&self) -> usize {
        self.columns.pose.len()
    }

    pub fn feat_dim(&self) -> usize {
        self.columns.feat.len()
    }

    /// Rows read so far and dropped for a `confidence` below
    /// `data.min_keypoint_confidence`.
    pub fn masked_rows(&self) -> usize {
        self.masked
    }

    /// The row's `confidence`: `None` without the column or with the field
    /// empty (a detection that gives none), else a number in [0, 1].
    fn confidence(&self, line: u64) -> Result<Option<f32>, DataError> {
        let Some(i) = self.columns.confidence else {
            return Ok(None);
        };
        let v = self.record.get(i).unwrap_or("");
        if v.is_empty() {
            return Ok(None);
        }
        match v.parse::<f32>() {
            Ok(c) if (0.0..=1.0).contains(&c) => Ok(Some(c)),
            _ => Err(err(
                &self.file,
                line,
                i + 1,
                format!("column `confidence`: expected a number from 0 to 1, found {v:?}"),
            )),
        }
    }

    /// A vector given by numbered columns: all empty (none, an empty `Vec`) or all
    /// finite numbers; anything in between is an error at the first bad field.
    fn vector(&self, columns: &[usize], name: &str, line: u64) -> Result<Vec<f32>, DataError> {
        let field = |i: usize| self.record.get(i).unwrap_or("");
        let given = columns.iter().filter(|&&i| !field(i).is_empty()).count();
        if given == 0 {
            return Ok(Vec::new());
        }
        let mut out = Vec::with_capacity(columns.len());
        for (k, &i) in columns.iter().enumerate() {
            let v = field(i);
            if v.is_empty() {
                return Err(err(
                    &self.file,
                    line,
                    i + 1,
                    format!(
                        "{name} vector of the wrong length: {given} of {} values given ({name}_{k} is empty); a row has all of {name}_0 … {name}_{} or none",
                        columns.len(),
                        columns.len() - 1
                    ),
                ));
            }
            match v.parse::<f32>() {
                Ok(x) if x.is_finite() => out.push(x),
                _ => {
                    return Err(err(
                        &self.file,
                        line,
                        i + 1,
                        format!("column `{name}_{k}`: expected a finite number, found {v:?}"),
                    ));
                }
            }
        }
        Ok(out)
    }

    fn label_column(&self) -> usize {
        self.columns.label.map_or(0, |c| c + 1)
    }

    /// The next row, or `None` at the end of the input.
    /// The next row, skipping end-of-graph marks (whole-file readers).
    pub fn next_row(&mut self) -> Result<Option<Row>, DataError> {
        loop {
            match self.next_item()? {
                Some(Item::Row(r)) => return Ok(Some(r)),
                Some(Item::GraphEnd) => {}
                None => return Ok(None),
            }
        }
    }

    /// The next row, or an end-of-graph mark (an empty line of the input).
    pub fn next_item(&mut self) -> Result<Option<Item>, DataError> {
        loop {
            match self.read_item()? {
                Record::Masked => self.masked += 1,
                Record::Item(item) => return Ok(Some(item)),
                Record::End => return Ok(None),
            }
        }
    }

    /// One record of the input: an item, a row masked for its confidence, or the end.
    fn read_item(&mut self) -> Result<Record, DataError> {
        Ok(match self.parse_record()? {
            Parsed::Row(r) => Record::Item(Item::Row(r.into_row())),
            Parsed::GraphEnd => Record::Item(Item::GraphEnd),
            Parsed::Masked => Record::Masked,
            Parsed::End => Record::End,
        })
    }

    /// One record of the input, its names borrowed from the reader's record
    /// (a whole-file reader copies only what a new graph keeps). A masked
    /// row is not counted here: the caller counts it.
    fn parse_record(&mut self) -> Result<Parsed<'_>, DataError> {
        match self.csv.read_record(&mut self.record) {
            Ok(false) => return Ok(Parsed::End),
            Ok(true) => {}
            Err(e) => return Err(csv_error(&self.file, e)),
        }
        if self.record.len() == 1 && &self.record[0] == GRAPH_END {
            return Ok(Parsed::GraphEnd);
        }
        let line = self.record.position().map_or(0, |p| p.line());
        if self.record.len() != self.header_len {
            return Err(err(
                &self.file,
                line,
                0,
                format!(
                    "the row has {} fields and the header {}: every row needs one field per header column (an empty one is written `,,`)",
                    self.record.len(),
                    self.header_len
                ),
            ));
        }
        // A keypoint the estimator is unsure of (or missed, written with a
        // confidence of 0 and often at the origin) is no node: checked before
        // the position, which such a row may leave empty.
        let confidence = self.confidence(line)?;
        if confidence.is_some_and(|c| c < self.limits.min_confidence) {
            return Ok(Parsed::Masked);
        }
        let this: &Self = self;
        let c = &this.columns;
        let field = |i: usize| this.record.get(i).unwrap_or("");
        let text = |i: usize, name: &str| -> Result<&str, DataError> {
            let v = field(i);
            if v.is_empty() {
                Err(err(
                    &this.file,
                    line,
                    i + 1,
                    format!("column `{name}` is empty: expected a name"),
                ))
            } else {
                Ok(v)
            }
        };
        let sample = text(c.sample, "sample")?;
        let object = text(c.object, "object")?;
        let label = match c.label {
            Some(i) if this.labels_required => Some(text(i, "label")?),
            Some(i) if !field(i).is_empty() => Some(field(i)),
            _ => None,
        };
        let pos = this.position(line)?;
        let frame = match c.frame {
            Some(i) if !field(i).is_empty() => field(i).parse::<u64>().map_err(|_| {
                err(
                    &this.file,
                    line,
                    i + 1,
                    format!(
                        "column `frame`: expected an integer >= 0, found {:?}",
                        field(i)
                    ),
                )
            })?,
            _ => 0,
        };
        let robot = match c.robot {
            Some(i) if !field(i).is_empty() => field(i),
            _ => "0",
        };
        let group = c.group.map(field).filter(|g| !g.is_empty());
        let pose = this.vector(&c.pose, "pose", line)?;
        let feat = this.vector(&c.feat, "feat", line)?;
        Ok(Parsed::Row(RowRef {
            sample,
            frame,
            robot,
            label,
            group,
            object,
            pos,
            line,
            pose,
            feat,
            confidence,
        }))
    }

    /// The row's position: `x, y, z`, or `u, v, depth` lifted by the camera.
    fn position(&self, line: u64) -> Result<[f32; 3], DataError> {
        let (columns, names) = match &self.columns.position {
            Position::Xyz(cols) => (cols, ["x", "y", "z"]),
            Position::Pixel(cols, _) => (cols, ["u", "v", "depth"]),
        };
        let mut raw = [0f64; 3];
        for (axis, (&i, name)) in columns.iter().zip(names).enumerate() {
            let v = self.record.get(i).unwrap_or("");
            raw[axis] = match v.parse::<f64>() {
                Ok(x) if x.is_finite() && (name != "depth" || x > 0.0) => x,
                _ => {
                    let what = if name == "depth" {
                        "a positive number of metres"
                    } else {
                        "a finite number"
                    };
                    return Err(err(
                        &self.file,
                        line,
                        i + 1,
                        format!("column `{name}`: expected {what}, found {v:?}"),
                    ));
                }
            };
        }
        let pos = match &self.columns.position {
            Position::Xyz(_) => raw.map(|v| v as f32),
            Position::Pixel(_, cam) => cam.lift(raw[0], raw[1], raw[2]),
        };
        if pos.iter().any(|v| !v.is_finite()) {
            return Err(err(
                &self.file,
                line,
                0,
                "the position is beyond the range of f32",
            ));
        }
        Ok(pos)
    }
}

#[cfg(test)]
pub(super) mod tests {
    use super::*;
    use crate::data::load;

    pub(in crate::data) fn read(text: &str, labels: LabelPolicy) -> Result<Dataset> {
        let dir = crate::testutil::tempdir();
        let path = dir.path().join("d.csv");
        std::fs::write(&path, text).unwrap();
        load(&path, labels, None, Limits::default())
    }

    fn error_of(text: &str) -> DataError {
        read(text, LabelPolicy::Required)
            .unwrap_err()
            .downcast::<DataError>()
            .unwrap()
    }

    #[test]
    fn a_row_with_a_million_fields_is_refused_before_it_is_held() {
        let mut text = String::from("sample,label,object,x,y,z\ns,eat,face,0,0,1\ns,eat");
        text.push_str(&",1".repeat(1_000_000));
        text.push('\n');
        let e = error_of(&text);
        assert_eq!(e.line, 3);
        assert!(
            e.message
                .contains("longer than 1048576 bytes (data.max_line_bytes)"),
            "{e}"
        );
        // The header is a line like any other.
        let header = format!("sample,label,object,x,y,z{}\n", ",pose_0".repeat(200_000));
        assert_eq!(error_of(&header).line, 1);
    }

    #[test]
    fn more_rows_than_data_max_rows_is_a_limit_error() {
        let dir = crate::testutil::tempdir();
        let path = dir.path().join("d.csv");
        let rows: String = (0..50).map(|i| format!("s{i},eat,face,0,0,1\n")).collect();
        std::fs::write(&path, format!("sample,label,object,x,y,z\n{rows}")).unwrap();
        let limits = Limits {
            max_rows: 40,
            ..Limits::default()
        };
        let e = load(&path, LabelPolicy::Required, None, limits).unwrap_err();
        let e = e.downcast::<DataError>().unwrap();
        assert_eq!(e.line, 42, "the 41st row");
        assert!(
            e.message.contains("more than 40 rows (data.max_rows)"),
            "{e}"
        );
        let all = Limits {
            max_rows: 50,
            ..Limits::default()
        };
        assert_eq!(
            load(&path, LabelPolicy::Required, None, all)
                .unwrap()
                .graphs
                .len(),
            50
        );
    }

    #[test]
    fn groups_rows_by_sample_frame_robot_in_any_order() {
        let d = read(
            "object,sample,label,x,y,z,frame\nface,a,eat,0,0,1,0\nface,b,read,0,0,1,0\ncup,a,eat,1,0,1,0\nface,a,eat,0,0,1,1\n",
            LabelPolicy::Required,
        )
        .unwrap();
        assert_eq!(d.graphs.len(), 3);
        assert_eq!(d.graphs[0].nodes.len(), 2);
        assert_eq!(d.graphs[0].nodes[1].object, "cup");
        assert_eq!(d.graphs[2].frame, 1);
        assert_eq!(d.graphs[0].nodes[1].line, 4);
    }

    #[test]
    fn utf8_labels_and_objects() {
        let d = read(
            "sample,label,object,x,y,z\ns,読書,本,0,0,1\ns,読書,顔,0,1,1\n",
            LabelPolicy::Required,
        )
        .unwrap();
        assert_eq!(d.graphs[0].label.as_deref(), Some("読書"));
        assert_eq!(d.graphs[0].nodes[0].object, "本");
    }

    #[test]
    fn bad_coordinate_points_at_line_and_column() {
        let e = error_of("sample,label,object,x,y,z\ns,a,face,0,0,1\ns,a,cup,0,zz,1\n");
        assert_eq!((e.line, e.column), (3, 5));
        assert!(e.message.contains("`y`"), "{e}");
        let e = error_of("sample,label,object,x,y,z\ns,a,face,0,0,inf\n");
        assert_eq!((e.line, e.column), (2, 6));
    }

    #[test]
    fn missing_column_and_empty_file() {
        let e = error_of("sample,label,object,x,y\n");
        assert_eq!(e.line, 1);
        assert!(e.message.contains("`z`"), "{e}");
        let e = error_of("");
        assert!(e.message.contains("empty"), "{e}");
    }

    #[test]
    fn label_change_inside_a_sample() {
        let e = error_of("sample,label,object,x,y,z\ns,a,face,0,0,1\ns,b,cup,0,0,1\n");
        assert_eq!((e.line, e.column), (3, 2));
        assert!(e.message.contains("line 2"), "{e}");
    }

    /// Rows of the graph before skip the label and group checks they passed:
    /// a change is still found inside a graph, in a later frame, and after
    /// another sample's rows, naming the sample's first line.
    #[test]
    fn a_sample_keeps_its_label_and_group_across_graphs_and_gaps() {
        let head = "sample,label,object,x,y,z,frame,group\n";
        let e = error_of(&format!(
            "{head}s,a,face,0,0,1,0,g\nt,b,face,0,0,1,0,h\ns,b,cup,0,0,1,0,g\n"
        ));
        assert_eq!((e.line, e.column), (4, 2));
        assert!(e.message.contains("line 2"), "{e}");
        let e = error_of(&format!(
            "{head}s,a,face,0,0,1,0,g\ns,a,cup,0,0,1,1,g\ns,a,cup,0,0,1,1,k\n"
        ));
        assert_eq!((e.line, e.column), (4, 8));
        assert!(
            e.message.starts_with("group") && e.message.contains("line 2"),
            "{e}"
        );
        let e = error_of(&format!(
            "{head}s,a,face,0,0,1,0,\ns,a,cup,0,0,1,0,g\ns,a,cup,0,0,1,0,k\n"
        ));
        assert_eq!((e.line, e.column), (4, 8));
        assert!(e.message.contains("line 3"), "{e}");
        let e = error_of(&format!("{head}s,a,face,0,0,1,0,g\ns,b,cup,0,0,1,0,g\n"));
        assert_eq!((e.line, e.column), (3, 2));
    }

    #[test]
    fn pose_and_feature_vectors() {
        let d = read(
            "sample,label,frame,robot,object,x,y,z,pose_1,pose_0,feat_0\ns,a,0,r1,person,0,0,1,0.5,0.25,1\ns,a,0,r1,desk,1,0,1,,,2\n",
            LabelPolicy::Required,
        )
        .unwrap();
        assert_eq!((d.pose_dim, d.feat_dim), (2, 1));
        let g = &d.graphs[0];
        assert_eq!(g.nodes[0].pose, vec![0.25, 0.5]);
        assert!(g.nodes[1].pose.is_empty());
        assert_eq!(g.nodes[1].feat, vec![2.0]);
        // A pose with a value missing is the wrong length.
        let e = error_of("sample,label,object,x,y,z,pose_0,pose_1\ns,a,person,0,0,1,0.1,\n");
        assert_eq!((e.line, e.column), (2, 8));
        assert!(e.message.contains("wrong length: 1 of 2"), "{e}");
        // A gap in the numbering.
        let e = error_of("sample,label,object,x,y,z,pose_0,pose_2\n");
        assert_eq!(e.line, 1);
        assert!(e.message.contains("`pose_1` is missing"), "{e}");
    }

    #[test]
    fn low_confidence_rows_are_masked_not_placed_at_the_origin() {
        // A pose estimator writes a missed keypoint with confidence 0, at the
        // origin or with no position at all: neither becomes a node.
        let d = read(
            "sample,label,object,x,y,z,confidence\ns,a,face,0,0,1,\ns,a,nose,0.1,0,1,0.95\ns,a,left_wrist,0,0,0,0\ns,a,left_ankle,,,,0.1\ns,a,book,0,1,1,0.3\n",
            LabelPolicy::Required,
        )
        .unwrap();
        let names: Vec<&str> = d.graphs[0]
            .nodes
            .iter()
            .map(|n| n.object.as_str())
            .collect();
        assert_eq!(
            names,
            ["face", "nose", "book"],
            "0.3 is kept: below it is masked"
        );
        assert_eq!(d.masked_rows, 2);
        assert_eq!(d.graphs[0].nodes[0].confidence, None);
        assert_eq!(d.graphs[0].nodes[1].confidence, Some(0.95));
        assert_eq!(d.graphs[0].nodes[1].line, 3, "lines count masked rows");
        // A threshold of 0 keeps every row that has a position.
        let dir = crate::testutil::tempdir();
        let path = dir.path().join("d.csv");
        std::fs::write(
            &path,
            "sample,label,object,x,y,z,confidence\ns,a,face,0,0,1,\ns,a,nose,0,0,0,0\n",
        )
        .unwrap();
        let all = Limits {
            min_confidence: 0.0,
            ..Limits::default()
        };
        let d = load(&path, LabelPolicy::Required, None, all).unwrap();
        assert_eq!((d.graphs[0].nodes.len(), d.masked_rows), (2, 0));
    }

    #[test]
    fn a_bad_confidence_names_line_and_column() {
        for bad in ["high", "1.5", "-0.1", "NaN", "inf"] {
            let e = error_of(&format!(
                "sample,label,object,x,y,z,confidence\ns,a,face,0,0,1,\ns,a,nose,0,0,1,{bad}\n"
            ));
            assert_eq!((e.line, e.column), (3, 7), "{bad}: {e}");
            assert!(e.message.contains("`confidence`"), "{e}");
            assert!(e.message.contains(&format!("{bad:?}")), "{e}");
            assert!(e.to_string().contains("d.csv:3:7"), "{e}");
        }
    }

    #[test]
    fn labels_optional_for_inference() {
        let d = read("sample,object,x,y,z\ns,face,0,0,1\n", LabelPolicy::Optional).unwrap();
        assert_eq!(d.graphs[0].label, None);
    }
}
