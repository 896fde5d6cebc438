//! `hoi import rosbag`: a ROS 2 recording (rosbag2, MCAP storage) as
//! canonical rows, with no ROS installation. Each
//! `vision_msgs/msg/Detection3DArray` message is one graph: the sample is the
//! bag and the message's header stamp, each detection a node (its top
//! hypothesis's class, or the name `--class ID=NAME` gives it, at
//! `bbox.center.position`, see [`super::mapping`]), the label the latest
//! `std_msgs/msg/String` on the label topic (the seed labelled by speech), and
//! the bag the `group`, so that a split keeps a recording whole. The anchor
//! (the person) is a detection like any other. Messages that cannot be used are
//! counted by reason, never dropped without a word.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};

use super::mapping::{Mapping, Skipped, usable_name};
use super::msgs::{self, DETECTIONS, Detection3DArray, STRING};
use crate::data::Graph;

/// Bags are read whole; past this they are refused rather than held.
pub const MAX_BAG_BYTES: u64 = 4 << 30;

#[derive(clap::Args, Debug, Clone)]
pub struct ImportOptions {
    /// A rosbag2 folder (metadata.yaml and .mcap files) or one .mcap file.
    pub bag: PathBuf,
    /// The canonical CSV to write.
    #[arg(long)]
    pub out: PathBuf,
    /// Detections topic [default: every Detection3DArray topic of the bag].
    #[arg(long)]
    pub topic: Option<String>,
    /// A std_msgs/String topic whose latest message labels the detections
    /// after it (detections before the first label are counted and skipped).
    #[arg(long)]
    pub label_topic: Option<String>,
    /// Name a class id (`--class 47=cup`); ids without a name keep their id.
    #[arg(long = "class", value_name = "ID=NAME")]
    pub classes: Vec<String>,
    /// A config whose `[ros2]` section gives the class names, the frame
    /// transform and the label topic (the flags above go over it).
    #[arg(long)]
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

/// The .mcap files of a bag folder (sorted), or the file itself.
fn mcap_files(bag: &Path) -> Result<Vec<PathBuf>> {
    if bag.is_file() {
        return Ok(vec![bag.to_path_buf()]);
    }
    let mut files: Vec<PathBuf> = std::fs::read_dir(bag)
        .with_context(|| format!("cannot read the bag {}", bag.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "mcap"))
        .collect();
    files.sort();
    if files.is_empty() {
        let sqlite = bag
            .read_dir()
            .into_iter()
            .flatten()
            .flatten()
            .any(|e| e.path().extension().is_some_and(|x| x == "db3"));
        bail!(
            "{}: no .mcap file{}",
            bag.display(),
            if sqlite {
                " (this bag uses the sqlite3 storage: convert it with `ros2 bag convert` to MCAP, the default since Iron)"
            } else {
                ""
            }
        );
    }
    Ok(files)
}

/// Reads a bag into graphs (see the module documentation).
pub fn import(opts: &ImportOptions) -> Result<Imported> {
    let full = match &opts.config {
        Some(path) => crate::config::Config::load(path)?,
        None => crate::config::Config::default(),
    };
    let config = full.ros2;
    let mapping = Mapping::new(&config, &opts.classes, full.data.max_nodes)?;
    let label_topic = opts.label_topic.clone().or(config.label_topic);
    let mut out = Imported {
        group: opts
            .bag
            .file_stem()
            .map_or("bag".into(), |s| s.to_string_lossy().into_owned()),
        ..Imported::default()
    };
    let mut topics_seen = 0usize;
    // A bag split into several files is one recording: its label and its
    // samples carry from file to file.
    let mut label: Option<String> = None;
    let mut samples = std::collections::HashSet::new();
    for file in mcap_files(&opts.bag)? {
        let size = std::fs::metadata(&file)?.len();
        if size > MAX_BAG_BYTES {
            bail!(
                "{}: {size} bytes, above the {MAX_BAG_BYTES} hoi reads at once: split the bag (ros2 bag convert)",
                file.display()
            );
        }
        let bytes =
            std::fs::read(&file).with_context(|| format!("cannot read {}", file.display()))?;
        let messages = read_messages(&bytes, &file)?;
        for m in &messages {
            topics_seen += usize::from(take(
                m,
                opts.topic.as_deref(),
                label_topic.as_deref(),
                &mapping,
                (&mut label, &mut samples),
                &mut out,
            ));
        }
    }
    if topics_seen == 0 {
        bail!(
            "{}: no {} message{}",
            opts.bag.display(),
            opts.topic
                .as_deref()
                .map_or(DETECTIONS.to_string(), |t| format!("on {t}")),
            if opts.topic.is_some() {
                ""
            } else {
                " on any topic"
            }
        );
    }
    Ok(out)
}

/// Takes one message into `out`: a label, or a graph from a detections
/// message, or a count of why not. Whether it was a detections message the
/// import asked for.
fn take(
    m: &mcap::Message<'_>,
    topic: Option<&str>,
    label_topic: Option<&str>,
    mapping: &Mapping,
    (label, samples): (&mut Option<String>, &mut std::collections::HashSet<String>),
    out: &mut Imported,
) -> bool {
    let ch = &m.channel;
    let schema = ch.schema.as_ref().map_or("", |s| s.name.as_str());
    if label_topic == Some(ch.topic.as_str()) {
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
        Some(t) => t == ch.topic,
        None => schema == DETECTIONS,
    };
    if !wanted {
        return false;
    }
    if schema != DETECTIONS || ch.message_encoding != "cdr" {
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

/// The messages of one MCAP file, in log time order (a label applies to the
/// detections after it).
fn read_messages<'a>(bytes: &'a [u8], file: &Path) -> Result<Vec<mcap::Message<'a>>> {
    if !bytes.starts_with(b"\x89MCAP0\r\n") {
        bail!(
            "{}: not an MCAP file (no MCAP magic at its start)",
            file.display()
        );
    }
    let mut messages = Vec::new();
    for m in mcap::MessageStream::new(bytes)
        .with_context(|| format!("{}: not an MCAP file", file.display()))?
    {
        messages.push(m.with_context(|| format!("{}: a damaged MCAP record", file.display()))?);
    }
    messages.sort_by_key(|m| m.log_time);
    Ok(messages)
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
