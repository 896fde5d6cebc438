//! `hoi import rosbag`: a ROS 2 recording (rosbag2, MCAP or sqlite3 storage)
//! as canonical rows, with no ROS installation. Each
//! `vision_msgs/msg/Detection3DArray` message is one graph: the sample is the
//! bag and the message's header stamp, each detection a node (its top
//! hypothesis's class, or the name `--class ID=NAME` gives it, at
//! `bbox.center.position`, see [`super::mapping`]), the label the latest
//! `std_msgs/msg/String` on the label topic (the seed labelled by speech), and
//! the bag the `group`, so that a split keeps a recording whole. The anchor
//! (the person) is a detection like any other. Messages that cannot be used are
//! counted by reason, never dropped without a word.
//!
//! Bags of any size: files are streamed (MCAP a chunk at a time, sqlite3 a
//! row at a time), only the messages of the detections and label topics are
//! kept and decoded, so a bag that also holds camera images reads in the
//! memory of its detections. A split bag is read in `metadata.yaml`'s file
//! order (else by the files' index numbers, `_2` before `_10`), its label
//! carrying from file to file.

use std::collections::BTreeMap;
use std::io::Read;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};

use super::mapping::{Mapping, Skipped, usable_name};
use super::msgs::{self, DETECTIONS, Detection3DArray, STRING};
use crate::data::Graph;

/// A record longer than this is refused, not held (a detections message is
/// kilobytes; a camera image some megabytes).
const MAX_RECORD_BYTES: usize = 256 << 20;

/// What `hoi import rosbag` runs with: its flags as plain values
/// (`cli/import.rs`).
#[derive(Debug, Clone)]
pub struct ImportOptions {
    /// A rosbag2 folder (metadata.yaml and .mcap or .db3 files) or one .mcap
    /// or .db3 file (`*.mcap.zstd` too: a file-compressed bag).
    pub bag: PathBuf,
    /// The canonical CSV to write.
    pub out: PathBuf,
    /// Detections topic [default: every Detection3DArray topic of the bag].
    pub topic: Option<String>,
    /// A std_msgs/String topic whose latest message labels the detections
    /// after it (detections before the first label are counted and skipped).
    pub label_topic: Option<String>,
    /// Name a class id (`--class 47=cup`); ids without a name keep their id.
    pub classes: Vec<String>,
    /// A config whose `[ros2]` section gives the class names, the frame
    /// transform and the label topic (the flags above go over it).
    pub config: Option<PathBuf>,
}

/// What an import read and wrote.
#[derive(Debug, Default, PartialEq)]
pub struct Imported {
    pub graphs: Vec<Graph>,
    /// The recording each graph came from (the `group` column).
    pub group: String,
    /// Messages not used, by reason.
    pub skipped: Skipped,
}

/// How a bag file stores its messages.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Storage {
    Mcap,
    /// An MCAP file compressed whole (rosbag2's `--compression-mode file`).
    McapZstd,
    Sqlite,
}

impl Storage {
    fn of(file: &Path) -> Option<Self> {
        let name = file.file_name()?.to_str()?;
        if name.ends_with(".mcap") {
            Some(Self::Mcap)
        } else if name.ends_with(".mcap.zstd") {
            Some(Self::McapZstd)
        } else if name.ends_with(".db3") {
            Some(Self::Sqlite)
        } else {
            None
        }
    }
}

/// One message of a bag, as any storage gives it.
struct BagMessage {
    log_time: u64,
    topic: String,
    schema: String,
    encoding: String,
    data: Vec<u8>,
}

/// Which messages an import keeps: the detections topic (or every
/// Detection3DArray topic) and the label topic.
struct Wanted<'a> {
    topic: Option<&'a str>,
    label_topic: Option<&'a str>,
}

impl Wanted<'_> {
    fn keeps(&self, topic: &str, schema: &str) -> bool {
        self.label_topic == Some(topic)
            || match self.topic {
                Some(t) => t == topic,
                None => schema == DETECTIONS,
            }
    }
}

/// The bag's files in recording order: `metadata.yaml`'s
/// `relative_file_paths` where the folder has one, else the storage files by
/// the index number before their extension (`kitchen_2` before
/// `kitchen_10`), or the file itself.
fn bag_files(bag: &Path) -> Result<Vec<PathBuf>> {
    if bag.is_file() {
        return Ok(vec![bag.to_path_buf()]);
    }
    let metadata = bag.join("metadata.yaml");
    if let Ok(text) = std::fs::read_to_string(&metadata) {
        let listed = relative_file_paths(&text);
        if !listed.is_empty() {
            let files: Vec<PathBuf> = listed.iter().map(|f| bag.join(f)).collect();
            if let Some(missing) = files.iter().find(|f| !f.is_file()) {
                bail!(
                    "{}: metadata.yaml lists {}, which is not there",
                    bag.display(),
                    missing.display()
                );
            }
            return Ok(files);
        }
    }
    let mut files: Vec<PathBuf> = std::fs::read_dir(bag)
        .with_context(|| format!("cannot read the bag {}", bag.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| Storage::of(p).is_some())
        .collect();
    files.sort_by_key(|p| (index_number(p), p.clone()));
    if files.is_empty() {
        bail!(
            "{}: no .mcap or .db3 file, and no metadata.yaml that lists the bag's files",
            bag.display()
        );
    }
    Ok(files)
}

/// The number after the last `_` of a file's name before its extensions
/// (`kitchen_10.mcap` → 10), which rosbag2 gives the files of a split bag.
fn index_number(file: &Path) -> Option<u64> {
    let name = file.file_name()?.to_str()?;
    let stem = name.split('.').next()?;
    stem.rsplit_once('_')?.1.parse().ok()
}

/// The `relative_file_paths` list of a rosbag2 `metadata.yaml`: its items in
/// order (block style, as rosbag2 writes it; quotes removed).
fn relative_file_paths(yaml: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut lines = yaml
        .lines()
        .skip_while(|l| l.trim() != "relative_file_paths:");
    lines.next();
    for line in lines {
        let Some(item) = line.trim().strip_prefix("- ") else {
            break;
        };
        out.push(
            item.trim()
                .trim_matches(|c| c == '"' || c == '\'')
                .to_string(),
        );
    }
    out
}

/// The messages of one file that `wanted` keeps, in log time order (a label
/// applies to the detections after it); every topic the file has goes into
/// `topics` (name → type), for the messages that say what a bag holds.
fn read_file(
    file: &Path,
    wanted: &Wanted,
    topics: &mut BTreeMap<String, String>,
) -> Result<Vec<BagMessage>> {
    let storage = Storage::of(file).or_else(|| {
        // A single file named otherwise: by its first bytes.
        let mut magic = [0u8; 16];
        let n = std::fs::File::open(file).ok()?.read(&mut magic).ok()?;
        if magic[..n].starts_with(b"\x89MCAP0\r\n") {
            Some(Storage::Mcap)
        } else if magic[..n].starts_with(b"SQLite format 3\0") {
            Some(Storage::Sqlite)
        } else {
            None
        }
    });
    let mut messages = match storage {
        Some(Storage::Mcap) => {
            let f = std::fs::File::open(file)
                .with_context(|| format!("cannot open {}", file.display()))?;
            read_mcap(f, file, wanted, topics)?
        }
        Some(Storage::McapZstd) => {
            let f = std::fs::File::open(file)
                .with_context(|| format!("cannot open {}", file.display()))?;
            let decoder = zstd::Decoder::new(f)
                .with_context(|| format!("{}: not a zstd file", file.display()))?;
            read_mcap(decoder, file, wanted, topics)?
        }
        Some(Storage::Sqlite) => read_sqlite(file, wanted, topics)?,
        None => bail!(
            "{}: not an MCAP file (no MCAP magic at its start) nor a rosbag2 sqlite3 file",
            file.display()
        ),
    };
    // Stable: messages of equal time keep the file's order.
    messages.sort_by_key(|m| m.log_time);
    Ok(messages)
}

/// An MCAP stream, a chunk at a time.
fn read_mcap(
    input: impl Read,
    file: &Path,
    wanted: &Wanted,
    topics: &mut BTreeMap<String, String>,
) -> Result<Vec<BagMessage>> {
    let mut input = std::io::BufReader::new(input);
    let mut magic = [0u8; 8];
    if input.read_exact(&mut magic).is_err() || &magic != b"\x89MCAP0\r\n" {
        bail!(
            "{}: not an MCAP file (no MCAP magic at its start)",
            file.display()
        );
    }
    let options = mcap::sans_io::LinearReaderOptions::default()
        .with_skip_start_magic(true)
        .with_record_length_limit(MAX_RECORD_BYTES);
    let mut out = Vec::new();
    for m in mcap::io::MessageReader::new_with_options(input, options) {
        let m = m.with_context(|| format!("{}: a damaged MCAP record", file.display()))?;
        let ch = &m.channel;
        let schema = ch.schema.as_ref().map_or("", |s| s.name.as_str());
        if !topics.contains_key(&ch.topic) {
            topics.insert(ch.topic.clone(), schema.to_string());
        }
        if wanted.keeps(&ch.topic, schema) {
            out.push(BagMessage {
                log_time: m.log_time,
                topic: ch.topic.clone(),
                schema: schema.to_string(),
                encoding: ch.message_encoding.clone(),
                data: m.data.into_owned(),
            });
        }
    }
    Ok(out)
}

/// A rosbag2 sqlite3 file (`.db3`, Humble's default storage): its `topics`
/// and `messages` tables, as every rosbag2 version since Foxy writes them.
/// Only the wanted topics' rows are read.
fn read_sqlite(
    file: &Path,
    wanted: &Wanted,
    topics: &mut BTreeMap<String, String>,
) -> Result<Vec<BagMessage>> {
    use rusqlite::{Connection, OpenFlags};
    let not_a_bag = || format!("{}: not a rosbag2 sqlite3 file", file.display());
    let db = Connection::open_with_flags(
        file,
        OpenFlags::SQLITE_OPEN_READ_ONLY | OpenFlags::SQLITE_OPEN_NO_MUTEX,
    )
    .with_context(not_a_bag)?;
    let mut by_id: BTreeMap<i64, (String, String, String)> = BTreeMap::new();
    {
        let mut q = db
            .prepare("SELECT id, name, type, serialization_format FROM topics")
            .with_context(not_a_bag)?;
        let rows = q
            .query_map([], |r| {
                Ok((
                    r.get::<_, i64>(0)?,
                    r.get::<_, String>(1)?,
                    r.get::<_, String>(2)?,
                    r.get::<_, String>(3)?,
                ))
            })
            .with_context(not_a_bag)?;
        for row in rows {
            let (id, name, kind, format) = row.with_context(not_a_bag)?;
            topics.entry(name.clone()).or_insert_with(|| kind.clone());
            if wanted.keeps(&name, &kind) {
                by_id.insert(id, (name, kind, format));
            }
        }
    }
    let mut out = Vec::new();
    if by_id.is_empty() {
        return Ok(out);
    }
    let ids: Vec<String> = by_id.keys().map(i64::to_string).collect();
    let mut q = db
        .prepare(&format!(
            "SELECT topic_id, timestamp, data FROM messages WHERE topic_id IN ({}) ORDER BY timestamp, id",
            ids.join(",")
        ))
        .with_context(not_a_bag)?;
    let mut rows = q.query([]).with_context(not_a_bag)?;
    while let Some(row) = rows.next().with_context(not_a_bag)? {
        let id: i64 = row.get(0).with_context(not_a_bag)?;
        let time: i64 = row.get(1).with_context(not_a_bag)?;
        let data: Vec<u8> = row.get(2).with_context(not_a_bag)?;
        let (topic, schema, encoding) = &by_id[&id];
        out.push(BagMessage {
            log_time: u64::try_from(time).unwrap_or(0),
            topic: topic.clone(),
            schema: schema.clone(),
            encoding: encoding.clone(),
            data,
        });
    }
    Ok(out)
}

/// `names` of `topics` as a list for a message, or `none`.
fn listed(topics: &BTreeMap<String, String>, of_type: Option<&str>) -> String {
    let names: Vec<String> = topics
        .iter()
        .filter(|(_, t)| of_type.is_none_or(|want| t.as_str() == want))
        .map(|(n, t)| {
            if of_type.is_some() {
                n.clone()
            } else {
                format!("{n} ({t})")
            }
        })
        .collect();
    if names.is_empty() {
        "none".into()
    } else {
        names.join(", ")
    }
}

/// The recording's name (the `group` column): a bag folder's name, or a
/// file's without its storage extensions.
fn recording_name(bag: &Path) -> String {
    let name = bag
        .file_name()
        .map_or("bag".into(), |s| s.to_string_lossy().into_owned());
    if bag.is_dir() {
        return name;
    }
    let mut stem = name.as_str();
    for ext in [".zstd", ".mcap", ".db3"] {
        stem = stem.strip_suffix(ext).unwrap_or(stem);
    }
    stem.to_string()
}

/// Reads a bag into graphs (see the module documentation).
pub fn import(opts: &ImportOptions) -> Result<Imported> {
    let full = match &opts.config {
        Some(path) => crate::config::Config::load(path)?,
        None => crate::config::Config::default(),
    };
    let config = full.ros2;
    let mapping = Mapping::new(&config, &opts.classes, full.data.max_nodes)?
        .with_min_keypoint_confidence(full.data.min_keypoint_confidence);
    let label_topic = opts.label_topic.clone().or(config.label_topic);
    let mut out = Imported {
        group: recording_name(&opts.bag),
        ..Imported::default()
    };
    let wanted = Wanted {
        topic: opts.topic.as_deref(),
        label_topic: label_topic.as_deref(),
    };
    let mut topics_seen = 0usize;
    let mut topics = BTreeMap::new();
    // A bag split into several files is one recording: its label and its
    // samples carry from file to file.
    let mut label: Option<String> = None;
    let mut samples = std::collections::HashSet::new();
    for file in bag_files(&opts.bag)? {
        for m in read_file(&file, &wanted, &mut topics)? {
            topics_seen += usize::from(take(
                &m,
                opts.topic.as_deref(),
                label_topic.as_deref(),
                &mapping,
                (&mut label, &mut samples),
                &mut out,
            ));
        }
    }
    if let Some(t) = &label_topic
        && !topics.contains_key(t)
    {
        bail!(
            "{}: no topic {t} in the bag, so nothing can be labelled; its std_msgs/msg/String topics: {}",
            opts.bag.display(),
            listed(&topics, Some(STRING))
        );
    }
    if topics_seen == 0 {
        match &opts.topic {
            Some(t) => bail!(
                "{}: no message on {t}; the bag's {DETECTIONS} topics: {} (every topic: {})",
                opts.bag.display(),
                listed(&topics, Some(DETECTIONS)),
                listed(&topics, None)
            ),
            None => bail!(
                "{}: no {DETECTIONS} message on any topic (the bag's topics: {})",
                opts.bag.display(),
                listed(&topics, None)
            ),
        }
    }
    Ok(out)
}

/// Takes one message into `out`: a label, or a graph from a detections
/// message, or a count of why not. Whether it was a detections message the
/// import asked for.
fn take(
    m: &BagMessage,
    topic: Option<&str>,
    label_topic: Option<&str>,
    mapping: &Mapping,
    (label, samples): (&mut Option<String>, &mut std::collections::HashSet<String>),
    out: &mut Imported,
) -> bool {
    let schema = m.schema.as_str();
    if label_topic == Some(m.topic.as_str()) {
        if schema != STRING {
            *out.skipped
                .entry("a label message that is not std_msgs/String")
                .or_default() += 1;
            return false;
        }
        // An unreadable label labels nothing after it.
        *label = None;
        match msgs::from_cdr::<String>(&m.data) {
            Ok(l) if usable_name(&l) => *label = Some(l),
            Ok(_) => {
                *out.skipped
                    .entry("a label that is empty, over 256 bytes or has control characters")
                    .or_default() += 1
            }
            Err(_) => {
                *out.skipped
                    .entry("an undecodable label message")
                    .or_default() += 1
            }
        }
        return false;
    }
    let wanted = match topic {
        Some(t) => t == m.topic,
        None => schema == DETECTIONS,
    };
    if !wanted {
        return false;
    }
    if schema != DETECTIONS || m.encoding != "cdr" {
        *out.skipped
            .entry("not a CDR vision_msgs/Detection3DArray")
            .or_default() += 1;
        return true;
    }
    let Ok(d) = msgs::from_cdr::<Detection3DArray>(&m.data) else {
        *out.skipped.entry("undecodable").or_default() += 1;
        return true;
    };
    if label_topic.is_some() && label.is_none() {
        *out.skipped
            .entry("before the first usable label")
            .or_default() += 1;
        return true;
    }
    let sample = format!("{}:{}", out.group, d.header.stamp.label());
    // Rows of one sample are one graph: a second message with the same stamp
    // would merge into the first.
    if samples.contains(&sample) {
        *out.skipped
            .entry("messages stamped as an earlier one")
            .or_default() += 1;
        return true;
    }
    if let Some(g) = mapping.graph(&d, sample, label.clone(), &mut out.skipped) {
        samples.insert(g.sample.clone());
        out.graphs.push(g);
    }
    true
}

/// `hoi import rosbag`: imports and writes the canonical file, and says what
/// it skipped.
pub fn run(opts: &ImportOptions) -> Result<()> {
    let imported = import(opts)?;
    let mut bytes = Vec::new();
    let group = imported.group.clone();
    crate::data::write_canonical_grouped(&mut bytes, &imported.graphs, &|_| group.clone())?;
    crate::files::write_data(&opts.out, &bytes)?;
    let nodes: usize = imported.graphs.iter().map(|g| g.nodes.len()).sum();
    eprintln!(
        "wrote {} ({} detections) from {} to {}",
        crate::report::plural(imported.graphs.len(), "graph"),
        nodes,
        opts.bag.display(),
        opts.out.display()
    );
    for (why, n) in &imported.skipped {
        eprintln!("skipped {n}: {why}");
    }
    Ok(())
}
