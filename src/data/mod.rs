//! Positional data: the canonical long CSV (one row per detected node) and the
//! homecare seed's "wide" folder format. See `docs/data-format.md`.
//!
//! Everything here is backend-free: rows become [`Graph`]s of named objects at
//! 3-D positions. Turning names into indices is each model's encoding (`models/*/`); the
//! vocabularies it uses ([`Vocabulary`]) live here.

use std::collections::HashMap;
use std::fmt;
use std::io::Read;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};

use camera::Camera;

pub mod augment;
pub mod camera;
pub mod fingerprint;
pub mod live;
pub mod room;
mod vocabulary;
pub mod wordvec;

pub use vocabulary::{UnseenObjects, Vocabulary, note_unseen};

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

/// One detected object.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Node {
    pub object: String,
    pub pos: [f32; 3],
    /// 1-based line of the row that gave this node (for error messages).
    pub line: u64,
    /// The human pose vector (`pose_*` columns) when this row carries one: the
    /// anchor row of a frame, in sequence data. Empty otherwise.
    pub pose: Vec<f32>,
    /// Appearance features (`feat_*` columns), empty when the file has none.
    pub feat: Vec<f32>,
}

/// The rows that share (`sample`, `frame`, `robot`): one scene graph.
#[derive(Debug, Clone, PartialEq)]
pub struct Graph {
    pub sample: String,
    pub frame: u64,
    pub robot: String,
    /// `None` when the input has no label (inference).
    pub label: Option<String>,
    pub nodes: Vec<Node>,
}

impl Graph {
    /// The line of the graph's first row.
    pub fn line(&self) -> u64 {
        self.nodes.first().map_or(0, |n| n.line)
    }

    /// The graph in a message: `graph (sample "s", frame 3, robot "r1")`, or
    /// `graph (sample "s")` for data without frame / robot columns (whose
    /// graphs read as frame 0 of robot "0"), so that a message names nothing
    /// the data does not have.
    pub fn described(&self) -> String {
        if self.frame == 0 && self.robot == "0" {
            format!("graph (sample {:?})", self.sample)
        } else {
            format!(
                "graph (sample {:?}, frame {}, robot {:?})",
                self.sample, self.frame, self.robot
            )
        }
    }
}

/// A data error that points at a place in a file, as an editor shows it.
#[derive(Debug, Clone, PartialEq)]
pub struct DataError {
    pub file: PathBuf,
    /// 1-based line; 0 when the error concerns the file as a whole.
    pub line: u64,
    /// 1-based column (field index); 0 when not about one field.
    pub column: usize,
    pub message: String,
}

impl fmt::Display for DataError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.file.display())?;
        if self.line > 0 {
            write!(f, ":{}", self.line)?;
            if self.column > 0 {
                write!(f, ":{}", self.column)?;
            }
        }
        write!(f, ": {}", self.message)
    }
}

impl std::error::Error for DataError {}

fn err(file: &Path, line: u64, column: usize, message: impl Into<String>) -> DataError {
    DataError {
        file: file.to_path_buf(),
        line,
        column,
        message: message.into(),
    }
}

/// How much one read may take in. Past a limit the reader stops with an error
/// naming the limit and the config key that raises it, so memory is bounded by
/// these figures, not by the size of the input.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    /// Bytes in one physical line (`data.max_line_bytes`): a row with a million
    /// fields is refused before it is held.
    pub max_line_bytes: usize,
    /// Rows a loaded dataset may hold (`data.max_rows`); streams hold one graph.
    pub max_rows: usize,
    /// Nodes in one graph (`data.max_nodes`).
    pub max_nodes: usize,
    /// The largest |x|, |y| or |z| a node may have, in metres
    /// (`data.max_position`; see [`room`]).
    pub max_position: f32,
}

impl Limits {
    pub fn of(config: &crate::config::DataConfig) -> Self {
        Self {
            max_line_bytes: config.max_line_bytes,
            max_rows: config.max_rows,
            max_nodes: config.max_nodes,
            max_position: config.max_position,
        }
    }
}

impl Default for Limits {
    fn default() -> Self {
        Self::of(&crate::config::DataConfig::default())
    }
}

/// A reader that fails once a line grows past `max` bytes. It sits under the CSV
/// parser, which would otherwise buffer a whole line however long it is. For a
/// canonical reader it also turns each empty line after the header into an
/// end-of-graph mark (a one-field record [`GRAPH_END`]), which a live source
/// writes to have a graph answered at once (`live.rs`); the line count, and so
/// every error's line number, is unchanged.
struct LineGuard<R> {
    inner: R,
    max: usize,
    line: u64,
    since_newline: usize,
    /// Whether empty lines are marks (canonical rows) or nothing (wide rows).
    marks: bool,
    /// Whether the current line holds anything but whitespace, and whether a
    /// line with content (the header) has ended.
    content: bool,
    started: bool,
    scratch: Vec<u8>,
}

/// The field of the record an empty line becomes (see [`LineGuard`]).
const GRAPH_END: &str = "\u{1}";

/// The error a [`LineGuard`] returns, found again in [`csv_error`].
#[derive(Debug)]
struct LineTooLong {
    line: u64,
    max: usize,
}

impl fmt::Display for LineTooLong {
    fn fmt(&self, f: &mut fmt::Formatter) -> fmt::Result {
        write!(
            f,
            "the line is longer than {} bytes (data.max_line_bytes): a row that long is not positional data; raise the limit in the config if it is",
            self.max
        )
    }
}

impl std::error::Error for LineTooLong {}

impl<R: Read> LineGuard<R> {
    fn new(inner: R, max: usize) -> Self {
        Self {
            inner,
            max,
            line: 1,
            since_newline: 0,
            marks: false,
            content: false,
            started: false,
            scratch: Vec::new(),
        }
    }

    fn with_graph_ends(inner: R, max: usize) -> Self {
        Self {
            marks: true,
            ..Self::new(inner, max)
        }
    }
}

impl<R: Read> Read for LineGuard<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        if !self.marks {
            return self.check(buf);
        }
        // Each input byte gives at most two (a mark before an empty line's end).
        let want = (buf.len() / 2).max(1);
        let mut scratch = std::mem::take(&mut self.scratch);
        scratch.resize(want, 0);
        let n = self.check(&mut scratch)?;
        let mut out = 0;
        for &b in &scratch[..n] {
            if b == b'\n' {
                if self.started && !self.content {
                    buf[out] = GRAPH_END.as_bytes()[0];
                    out += 1;
                }
                self.started |= self.content;
                self.content = false;
            } else if !matches!(b, b'\r' | b' ' | b'\t') {
                self.content = true;
            }
            buf[out] = b;
            out += 1;
        }
        self.scratch = scratch;
        Ok(out)
    }
}

impl<R: Read> LineGuard<R> {
    /// Reads, counting lines and failing on one longer than `max`.
    fn check(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.inner.read(buf)?;
        for &b in &buf[..n] {
            if b == b'\n' {
                self.line += 1;
                self.since_newline = 0;
            } else {
                self.since_newline += 1;
                if self.since_newline > self.max {
                    return Err(std::io::Error::new(
                        std::io::ErrorKind::InvalidData,
                        LineTooLong {
                            line: self.line,
                            max: self.max,
                        },
                    ));
                }
            }
        }
        Ok(n)
    }
}

/// A loaded dataset: graphs in order of first appearance, and what was skipped.
#[derive(Debug, Clone, Default)]
pub struct Dataset {
    pub graphs: Vec<Graph>,
    /// Rows the seed's wide format says to skip (empty fields, fewer than two nodes).
    pub skipped_rows: usize,
    /// Whether the input had `frame` / `robot` columns (inference echoes them).
    pub has_frame: bool,
    pub has_robot: bool,
    /// Number of `pose_*` / `feat_*` columns (0 when absent).
    pub pose_dim: usize,
    pub feat_dim: usize,
    /// Which recording each sample comes from, where the input says.
    pub groups: Grouping,
}

/// Which recording (session, scene) each sample comes from, where the input
/// says: a split keeps a recording's samples on one side (`train::split`).
#[derive(Debug, Clone, Default, PartialEq)]
pub enum Grouping {
    /// The input names none: every sample stands alone.
    #[default]
    None,
    /// A `group` column: sample → group.
    Column(HashMap<String, String>),
    /// A wide folder: each row is a sample `<stem>:<line>`, and the rows of a
    /// pattern file are consecutive frames of one recording, named by its stem.
    PatternFiles,
}

impl Grouping {
    /// The group of `sample` (the sample itself where the input names none).
    pub fn of<'a>(&'a self, sample: &'a str) -> &'a str {
        match self {
            Grouping::None => sample,
            Grouping::Column(m) => m.get(sample).map_or(sample, String::as_str),
            Grouping::PatternFiles => sample.rsplit_once(':').map_or(sample, |(stem, _)| stem),
        }
    }
}

/// What the reader demands of each row.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LabelPolicy {
    /// Training and evaluation: every row needs a non-empty label.
    Required,
    /// Inference: labels may be absent or empty.
    Optional,
}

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

/// Reads a whole canonical CSV from `input` (`path` names it in errors).
pub fn read_canonical(
    input: impl Read,
    path: &Path,
    labels: LabelPolicy,
    camera: Option<&Camera>,
    limits: Limits,
) -> Result<Dataset> {
    let mut graphs = Vec::new();
    let mut reader = CanonicalReader::new(input, path, labels, camera, limits)?;
    let mut rows = 0usize;
    // Rows of one graph need not be adjacent in a file: group by key.
    let mut index: HashMap<(String, u64, String), usize> = HashMap::new();
    let mut sample_labels = PerSample::new("label");
    let mut groups = PerSample::new("group");
    while let Some(row) = reader.next_row()? {
        rows += 1;
        if rows > limits.max_rows {
            return Err(err(
                path,
                row.node.line,
                0,
                format!(
                    "more than {} rows (data.max_rows): raise the limit in the config, or stream the file to `hoi infer` on stdin",
                    limits.max_rows
                ),
            )
            .into());
        }
        sample_labels.check(
            &row.sample,
            &row.label,
            row.node.line,
            reader.label_column(),
            path,
        )?;
        if row.group.is_some() {
            groups.check(
                &row.sample,
                &row.group,
                row.node.line,
                reader.group_column(),
                path,
            )?;
        }
        let key = (row.sample.clone(), row.frame, row.robot.clone());
        let slot = *index.entry(key).or_insert_with(|| {
            graphs.push(Graph {
                sample: row.sample.clone(),
                frame: row.frame,
                robot: row.robot.clone(),
                label: row.label.clone(),
                nodes: Vec::new(),
            });
            graphs.len() - 1
        });
        graphs[slot].nodes.push(row.node);
    }
    if graphs.is_empty() {
        return Err(err(path, 0, 0, "no data rows after the header").into());
    }
    let groups = if reader.has_group() {
        Grouping::Column(groups.every_sample(&sample_labels, path, reader.group_column())?)
    } else {
        Grouping::None
    };
    Ok(Dataset {
        graphs,
        skipped_rows: 0,
        has_frame: reader.has_frame(),
        has_robot: reader.has_robot(),
        pose_dim: reader.pose_dim(),
        feat_dim: reader.feat_dim(),
        groups,
    })
}

/// A value every row of a sample shares (its label, its group): the first
/// row's value and line are kept, and a row that differs is an error naming
/// both lines.
struct PerSample {
    what: &'static str,
    first: HashMap<String, (Option<String>, u64)>,
}

impl PerSample {
    fn new(what: &'static str) -> Self {
        Self {
            what,
            first: HashMap::new(),
        }
    }

    fn check(
        &mut self,
        sample: &str,
        value: &Option<String>,
        line: u64,
        column: usize,
        path: &Path,
    ) -> Result<(), DataError> {
        match self.first.get(sample) {
            Some((first, first_line)) if first != value => Err(err(
                path,
                line,
                column,
                format!(
                    "{what} {:?} of sample {sample:?} differs from {:?} on line {first_line}: all rows of a sample share one {what}",
                    value.as_deref().unwrap_or(""),
                    first.as_deref().unwrap_or(""),
                    what = self.what,
                ),
            )),
            Some(_) => Ok(()),
            None => {
                self.first.insert(sample.to_string(), (value.clone(), line));
                Ok(())
            }
        }
    }
}

impl PerSample {
    /// The group of every sample `all` has seen: a sample whose every row
    /// left the group empty is an error.
    fn every_sample(
        self,
        all: &PerSample,
        path: &Path,
        column: usize,
    ) -> Result<HashMap<String, String>, DataError> {
        if let Some(missing) = all.first.keys().find(|s| !self.first.contains_key(*s)) {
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

/// A streaming reader of canonical rows: memory stays bounded whatever the file size.
pub struct CanonicalReader<R: Read> {
    csv: csv::Reader<LineGuard<R>>,
    file: PathBuf,
    columns: Columns,
    record: csv::StringRecord,
    /// Fields in the header: every row must have as many.
    header_len: usize,
    labels_required: bool,
    limits: Limits,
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
        match self.csv.read_record(&mut self.record) {
            Ok(false) => return Ok(None),
            Ok(true) => {}
            Err(e) => return Err(csv_error(&self.file, e)),
        }
        if self.record.len() == 1 && &self.record[0] == GRAPH_END {
            return Ok(Some(Item::GraphEnd));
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
        let c = &self.columns;
        let field = |i: usize| self.record.get(i).unwrap_or("");
        let text = |i: usize, name: &str| -> Result<String, DataError> {
            let v = field(i);
            if v.is_empty() {
                Err(err(
                    &self.file,
                    line,
                    i + 1,
                    format!("column `{name}` is empty: expected a name"),
                ))
            } else {
                Ok(v.to_string())
            }
        };
        let sample = text(c.sample, "sample")?;
        let object = text(c.object, "object")?;
        let label = match c.label {
            Some(i) if self.labels_required => Some(text(i, "label")?),
            Some(i) if !field(i).is_empty() => Some(field(i).to_string()),
            _ => None,
        };
        let pos = self.position(line)?;
        let frame = match c.frame {
            Some(i) if !field(i).is_empty() => field(i).parse::<u64>().map_err(|_| {
                err(
                    &self.file,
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
            Some(i) if !field(i).is_empty() => field(i).to_string(),
            _ => "0".to_string(),
        };
        let group = c
            .group
            .map(field)
            .filter(|g| !g.is_empty())
            .map(str::to_string);
        let pose = self.vector(&c.pose, "pose", line)?;
        let feat = self.vector(&c.feat, "feat", line)?;
        Ok(Some(Item::Row(Row {
            sample,
            frame,
            robot,
            label,
            group,
            node: Node {
                object,
                pos,
                line,
                pose,
                feat,
            },
        })))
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

/// Graphs from a stream of rows, each as soon as it is complete: when a row of
/// another (sample, frame, robot) arrives, or the input ends.
pub struct GraphStream<R: Read> {
    pub reader: CanonicalReader<R>,
    pending: Option<Graph>,
    /// Whether the graph last returned was ended by a mark (not by a row of
    /// the next graph or the end of input).
    marked: bool,
}

impl<R: Read> GraphStream<R> {
    pub fn new(reader: CanonicalReader<R>) -> Self {
        Self {
            reader,
            pending: None,
            marked: false,
        }
    }

    /// Whether the graph last returned ended at a mark: the source said its
    /// frame is complete (an empty line, or `--graph-timeout-ms`).
    pub fn ended_by_mark(&self) -> bool {
        self.marked
    }

    /// The next complete graph, or `None` at the end of the input. A graph is
    /// complete when a row of another graph arrives, at an end-of-graph mark,
    /// or at the end of the input.
    pub fn next_graph(&mut self) -> Result<Option<Graph>, DataError> {
        self.marked = false;
        loop {
            let r = match self.reader.next_item()? {
                None => return Ok(self.pending.take()),
                Some(Item::GraphEnd) => match self.pending.take() {
                    Some(g) => {
                        self.marked = true;
                        return Ok(Some(g));
                    }
                    None => continue,
                },
                Some(Item::Row(r)) => r,
            };
            match &mut self.pending {
                Some(g) if g.sample == r.sample && g.frame == r.frame && g.robot == r.robot => {
                    room_for_a_node(g, self.reader.limits, &self.reader.file, r.node.line)?;
                    g.nodes.push(r.node);
                }
                _ => {
                    let next = Graph {
                        sample: r.sample,
                        frame: r.frame,
                        robot: r.robot,
                        label: r.label,
                        nodes: vec![r.node],
                    };
                    if let Some(done) = self.pending.replace(next) {
                        return Ok(Some(done));
                    }
                }
            }
        }
    }
}

/// Whether a graph being read may take one more node (`line` is the node's):
/// readers that gather a graph row by row call it so that a stream of one
/// endless graph stops at `data.max_nodes`.
pub fn room_for_a_node(g: &Graph, limits: Limits, file: &Path, line: u64) -> Result<(), DataError> {
    let max = limits.max_nodes;
    if g.nodes.len() < max {
        return Ok(());
    }
    Err(err(
        file,
        line,
        0,
        format!(
            "{} has more than {max} nodes (data.max_nodes): raise the limit in the config",
            g.described()
        ),
    ))
}

fn csv_error(file: &Path, e: csv::Error) -> DataError {
    let line = e.position().map_or(0, |p| p.line());
    match e.kind() {
        csv::ErrorKind::Utf8 { .. } => err(file, line, 0, "invalid UTF-8: expected UTF-8 text"),
        csv::ErrorKind::Io(io) => {
            match io.get_ref().and_then(|e| e.downcast_ref::<LineTooLong>()) {
                Some(long) => err(file, long.line, 0, long.to_string()),
                None => err(file, line, 0, format!("read error: {io}")),
            }
        }
        _ => err(file, line, 0, format!("malformed CSV: {e}")),
    }
}

/// The seed repository's default id-to-name map (its `names.json`).
pub const SEED_ID_MAP: [&str; 11] = [
    "face",
    "tvmonitor",
    "laptop",
    "mouse",
    "keyboard",
    "book",
    "banana",
    "apple",
    "orange",
    "pizza",
    "cup",
];

/// Where a graph's rows came from, for an error message: `file` and `line` for
/// a canonical file; for a wide folder, the pattern file the graph's sample
/// (`<stem>:<line>`) was read from, or, for its label, `state.csv`, which gave
/// the label (line 0: the file as a whole).
pub fn source_of(file: &Path, g: &Graph, line: u64, about_label: bool) -> (PathBuf, u64) {
    if file.is_dir()
        && let Some((stem, _)) = g.sample.rsplit_once(':')
    {
        let state = file.join("state.csv");
        if about_label && state.is_file() {
            return (state, 0);
        }
        return (file.join(format!("{stem}.csv")), line);
    }
    (file.to_path_buf(), line)
}

/// Reads a folder of `pattern*.csv` files (one activity each, no header, rows of
/// `timestamp, id, x, y, z, id, x, y, z, ...`), with optional `state.csv` (activity
/// names in pattern order) and one optional `*.json` id-to-name map.
pub fn load_wide_folder(dir: &Path, limits: Limits) -> Result<Dataset> {
    let (patterns, maps) = wide_folder_files(dir)?;
    let names = id_map(dir, &maps)?;
    let states = read_states(&dir.join("state.csv"))?;
    if let Some(states) = &states
        && states.len() < patterns.len()
    {
        return Err(err(
            &dir.join("state.csv"),
            0,
            0,
            format!(
                "{} activity names for {} pattern files: expected one per pattern, in pattern order",
                states.len(),
                patterns.len()
            ),
        )
        .into());
    }
    let mut data = Dataset {
        groups: Grouping::PatternFiles,
        ..Dataset::default()
    };
    for (order, (_, path)) in patterns.iter().enumerate() {
        let stem = path
            .file_stem()
            .and_then(|s| s.to_str())
            .unwrap_or("pattern")
            .to_string();
        let label = states.as_ref().map_or(stem.clone(), |s| s[order].clone());
        let file =
            std::fs::File::open(path).with_context(|| format!("cannot open {}", path.display()))?;
        let wide = WideFile {
            path,
            stem: &stem,
            label: &label,
            names: &names,
        };
        read_wide(file, &wide, limits, &mut data)?;
    }
    if data.graphs.is_empty() {
        return Err(err(
            dir,
            0,
            0,
            format!("no usable rows ({} skipped)", data.skipped_rows),
        )
        .into());
    }
    Ok(data)
}

/// A pattern file and its number (`pattern_12.csv`: 12).
type NumberedFile = (u64, PathBuf);

/// A wide folder's pattern files (sorted by number) and its JSON id maps.
fn wide_folder_files(dir: &Path) -> Result<(Vec<NumberedFile>, Vec<PathBuf>)> {
    let mut patterns: Vec<NumberedFile> = Vec::new();
    let mut maps: Vec<PathBuf> = Vec::new();
    for entry in
        std::fs::read_dir(dir).with_context(|| format!("cannot read folder {}", dir.display()))?
    {
        let path = entry?.path();
        let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("");
        if let Some(rest) = name
            .strip_prefix("pattern")
            .and_then(|r| r.strip_suffix(".csv"))
        {
            let digits = rest.trim_start_matches('_');
            if let Ok(n) = digits.parse::<u64>() {
                patterns.push((n, path));
            }
        } else if name.ends_with(".json") {
            maps.push(path);
        }
    }
    if patterns.is_empty() {
        return Err(err(
            dir,
            0,
            0,
            "no pattern*.csv files: expected a canonical CSV file or a folder in the seed's wide format",
        )
        .into());
    }
    patterns.sort();
    Ok((patterns, maps))
}

/// The folder's id-to-name map: its one JSON file, or the seed's map.
fn id_map(dir: &Path, maps: &[PathBuf]) -> Result<HashMap<u64, String>> {
    Ok(match maps {
        [] => SEED_ID_MAP
            .iter()
            .enumerate()
            .map(|(i, s)| (i as u64, s.to_string()))
            .collect(),
        [one] => read_id_map(one)?,
        many => {
            return Err(err(
                dir,
                0,
                0,
                format!(
                    "{} id-to-name JSON files ({}): expected at most one",
                    many.len(),
                    many.iter()
                        .map(|p| p.display().to_string())
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            )
            .into());
        }
    })
}

fn read_id_map(path: &Path) -> Result<HashMap<u64, String>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let raw: HashMap<String, String> = serde_json::from_str(&text).map_err(|e| {
        err(
            path,
            e.line() as u64,
            e.column(),
            format!("expected a JSON object of id -> name strings: {e}"),
        )
    })?;
    raw.into_iter()
        .map(|(k, v)| {
            k.trim()
                .parse::<u64>()
                .map(|id| (id, v))
                .map_err(|_| err(path, 0, 0, format!("key {k:?}: expected an integer id")).into())
        })
        .collect()
}

fn read_states(path: &Path) -> Result<Option<Vec<String>>> {
    if !path.exists() {
        return Ok(None);
    }
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let mut lines = text.lines().map(str::trim);
    if lines.next() != Some("state") {
        return Err(err(path, 1, 1, "expected the header `state`").into());
    }
    Ok(Some(
        lines
            .filter(|l| !l.is_empty())
            .map(str::to_string)
            .collect(),
    ))
}

/// One pattern file of the wide format: where it is, what its rows are.
pub struct WideFile<'a> {
    pub path: &'a Path,
    /// Sample names are `<stem>:<line>`.
    pub stem: &'a str,
    pub label: &'a str,
    pub names: &'a HashMap<u64, String>,
}

/// Appends the graphs of one wide-format pattern file, read from `input`.
pub fn read_wide(
    input: impl Read,
    file: &WideFile,
    limits: Limits,
    data: &mut Dataset,
) -> Result<()> {
    let WideFile {
        path,
        stem,
        label,
        names,
    } = *file;
    let mut csv = csv::ReaderBuilder::new()
        .has_headers(false)
        .flexible(true)
        .trim(csv::Trim::All)
        .from_reader(LineGuard::new(input, limits.max_line_bytes));
    let mut record = csv::StringRecord::new();
    let mut rows = 0usize;
    loop {
        match csv.read_record(&mut record) {
            Ok(false) => break,
            Ok(true) => {}
            Err(e) => return Err(csv_error(path, e).into()),
        }
        rows += 1;
        let line = record.position().map_or(0, |p| p.line());
        // Trailing commas leave empty fields at the end; they carry nothing.
        let mut fields: Vec<&str> = record.iter().collect();
        while fields.last() == Some(&"") && fields.len() > 1 {
            fields.pop();
        }
        if !fields.len().saturating_sub(1).is_multiple_of(4) || fields.len() < 2 {
            return Err(err(
                path,
                line,
                fields.len(),
                format!(
                    "ragged row: {} fields; expected a timestamp then groups of 4 (id, x, y, z)",
                    fields.len()
                ),
            )
            .into());
        }
        if fields.iter().any(|f| f.is_empty()) {
            data.skipped_rows += 1;
            continue;
        }
        let nodes = wide_nodes(&fields[1..], names, path, line)?;
        if nodes.len() < 2 {
            data.skipped_rows += 1;
            continue;
        }
        if data.graphs.len() >= limits.max_rows {
            return Err(err(
                path,
                line,
                0,
                format!(
                    "more than {} rows (data.max_rows): raise the limit in the config",
                    limits.max_rows
                ),
            )
            .into());
        }
        data.graphs.push(Graph {
            sample: format!("{stem}:{line}"),
            frame: 0,
            robot: "0".into(),
            label: Some(label.to_string()),
            nodes,
        });
    }
    if rows == 0 {
        return Err(err(
            path,
            0,
            0,
            "the file is empty: expected rows of timestamp, id, x, y, z, ...",
        )
        .into());
    }
    Ok(())
}

/// The nodes of one wide row's `id, x, y, z` groups (after the timestamp),
/// named by the id-to-name map.
fn wide_nodes(
    groups: &[&str],
    names: &HashMap<u64, String>,
    path: &Path,
    line: u64,
) -> Result<Vec<Node>, DataError> {
    let mut nodes = Vec::new();
    for (g, group) in groups.chunks(4).enumerate() {
        let col = 2 + g * 4;
        let id = group[0]
            .parse::<f64>()
            .ok()
            .filter(|v| v.fract() == 0.0 && *v >= 0.0)
            .ok_or_else(|| {
                err(
                    path,
                    line,
                    col,
                    format!("expected an integer object id, found {:?}", group[0]),
                )
            })?;
        let object = names.get(&(id as u64)).ok_or_else(|| {
            err(
                path,
                line,
                col,
                format!("object id {id} is not in the id-to-name map"),
            )
        })?;
        let mut pos = [0f32; 3];
        for a in 0..3 {
            pos[a] = group[1 + a]
                .parse::<f32>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| {
                    err(
                        path,
                        line,
                        col + 1 + a,
                        format!("expected a finite number, found {:?}", group[1 + a]),
                    )
                })?;
        }
        nodes.push(Node {
            object: object.clone(),
            pos,
            line,
            ..Node::default()
        });
    }
    Ok(nodes)
}

/// Writes graphs as canonical CSV (used by `synth`). `frame` and `robot` are
/// written when some graph has them; `pose_*` / `feat_*` when some node has them.
pub fn write_canonical<W: std::io::Write>(out: W, graphs: &[Graph]) -> Result<()> {
    write_rows(out, graphs, None)
}

/// As [`write_canonical`], with a `group` column: each graph's recording, as
/// `group_of` names it (augmented variants keep their source's group).
pub fn write_canonical_grouped<W: std::io::Write>(
    out: W,
    graphs: &[Graph],
    group_of: &dyn Fn(&Graph) -> String,
) -> Result<()> {
    write_rows(out, graphs, Some(group_of))
}

fn write_rows<W: std::io::Write>(
    out: W,
    graphs: &[Graph],
    group_of: Option<&dyn Fn(&Graph) -> String>,
) -> Result<()> {
    let sequence = graphs.iter().any(|g| g.frame != 0 || g.robot != "0");
    let nodes = || graphs.iter().flat_map(|g| g.nodes.iter());
    let pose_dim = nodes().map(|n| n.pose.len()).max().unwrap_or(0);
    let feat_dim = nodes().map(|n| n.feat.len()).max().unwrap_or(0);
    let mut header: Vec<String> = ["sample", "label"].map(String::from).to_vec();
    if group_of.is_some() {
        header.push("group".to_string());
    }
    if sequence {
        header.extend(["frame".to_string(), "robot".to_string()]);
    }
    header.extend(["object", "x", "y", "z"].map(String::from));
    header.extend((0..pose_dim).map(|k| format!("pose_{k}")));
    header.extend((0..feat_dim).map(|k| format!("feat_{k}")));
    let mut w = csv::Writer::from_writer(out);
    w.write_record(&header)?;
    let mut record: Vec<String> = Vec::with_capacity(header.len());
    let pad = |record: &mut Vec<String>, values: &[f32], dim: usize| {
        for k in 0..dim {
            record.push(values.get(k).map_or(String::new(), |v| format!("{v:.4}")));
        }
    };
    for g in graphs {
        for n in &g.nodes {
            record.clear();
            record.push(g.sample.clone());
            record.push(g.label.clone().unwrap_or_default());
            if let Some(group_of) = group_of {
                record.push(group_of(g));
            }
            if sequence {
                record.push(g.frame.to_string());
                record.push(g.robot.clone());
            }
            record.push(n.object.clone());
            record.extend(n.pos.iter().map(|v| format!("{v:.4}")));
            pad(&mut record, &n.pose, pose_dim);
            pad(&mut record, &n.feat, feat_dim);
            w.write_record(&record)?;
        }
    }
    w.flush()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn read(text: &str, labels: LabelPolicy) -> Result<Dataset> {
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
    fn a_stream_never_holds_a_graph_above_data_max_nodes() {
        let rows: String = (0..10).map(|_| "s,eat,cup,0,0,1\n").collect();
        let text = format!("sample,label,object,x,y,z\n{rows}");
        let limits = Limits {
            max_nodes: 4,
            ..Limits::default()
        };
        let reader = CanonicalReader::new(
            text.as_bytes(),
            Path::new("<stdin>"),
            LabelPolicy::Required,
            None,
            limits,
        )
        .unwrap();
        let e = GraphStream::new(reader).next_graph().unwrap_err();
        assert_eq!(e.line, 6, "the fifth node");
        assert!(
            e.message.contains("more than 4 nodes (data.max_nodes)"),
            "{e}"
        );
    }

    #[test]
    fn wide_rows_have_the_same_line_limit() {
        let names: HashMap<u64, String> = [(0, "face".to_string())].into();
        let file = WideFile {
            path: Path::new("pattern1.csv"),
            stem: "pattern1",
            label: "eat",
            names: &names,
        };
        let row = format!("1{}\n", ",0,0.1,0.2,0.3".repeat(100_000));
        let mut data = Dataset::default();
        let e = read_wide(row.as_bytes(), &file, Limits::default(), &mut data).unwrap_err();
        let e = e.downcast::<DataError>().unwrap();
        assert!(e.message.contains("(data.max_line_bytes)"), "{e}");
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

    /// An empty line is nothing to a file and the end of a graph to a stream,
    /// without shifting any line number.
    #[test]
    fn empty_lines_end_graphs_on_a_stream_only() {
        let text = "\nsample,label,object,x,y,z\na,l,face,0,0,1\n\r\na,l,cup,0,0,1\nb,l,face,0,0,1\n \nb,l,cup,0,zz,1\n";
        let e = read(text, LabelPolicy::Required).unwrap_err();
        let e = e.downcast::<DataError>().unwrap();
        assert_eq!((e.line, e.column), (8, 5), "{e}");
        let ok = text.replace("zz", "0");
        let d = read(&ok, LabelPolicy::Required).unwrap();
        let sizes: Vec<usize> = d.graphs.iter().map(|g| g.nodes.len()).collect();
        assert_eq!(sizes, [2, 2]);
        let file = std::path::Path::new("<stdin>");
        let reader = CanonicalReader::new(
            ok.as_bytes(),
            file,
            LabelPolicy::Required,
            None,
            Limits::default(),
        )
        .unwrap();
        let mut stream = GraphStream::new(reader);
        let mut got = Vec::new();
        while let Some(g) = stream.next_graph().unwrap() {
            got.push((g.sample.clone(), g.nodes.len(), stream.ended_by_mark()));
        }
        assert_eq!(
            got,
            [
                ("a".to_string(), 1, true),
                ("a".to_string(), 1, false),
                ("b".to_string(), 1, true),
                ("b".to_string(), 1, false),
            ]
        );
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
    fn writes_what_it_reads() {
        let d = read(
            "sample,label,frame,robot,object,x,y,z,pose_0\ns,a,3,r1,person,0,0,1,0.5\ns,a,3,r1,desk,1,0,1,\n",
            LabelPolicy::Required,
        )
        .unwrap();
        let mut bytes = Vec::new();
        write_canonical(&mut bytes, &d.graphs).unwrap();
        let back = read(std::str::from_utf8(&bytes).unwrap(), LabelPolicy::Required).unwrap();
        assert_eq!(back.graphs, d.graphs);
    }

    #[test]
    fn labels_optional_for_inference() {
        let d = read("sample,object,x,y,z\ns,face,0,0,1\n", LabelPolicy::Optional).unwrap();
        assert_eq!(d.graphs[0].label, None);
    }
}
