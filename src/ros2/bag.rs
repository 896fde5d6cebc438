//! `hoi import rosbag`: a ROS 2 recording (rosbag2, MCAP storage) as
//! canonical rows, with no ROS installation. Each
//! `vision_msgs/msg/Detection3DArray` message is one graph: the sample is the
//! bag and the message's header stamp, each detection a node (its top
//! hypothesis's class, or the name `--class ID=NAME` gives it, at
//! `bbox.center.position` in the header's frame), the label the latest
//! `std_msgs/msg/String` on the label topic (the seed labelled by speech), and
//! the bag the `group`, so that a split keeps a recording whole. The anchor
//! (the person) is a detection like any other. Messages that cannot be used are
//! counted by reason, never dropped without a word.
//!
//! The messages are CDR (XCDR1, the ROS 2 default): a 4-byte encapsulation
//! header, then each field little- or big-endian as the header says, aligned
//! to its own size from the end of the header.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};

use super::{Graph, Node};

pub const DETECTIONS: &str = "vision_msgs/msg/Detection3DArray";
pub const STRING: &str = "std_msgs/msg/String";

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
}

/// What an import read and wrote.
#[derive(Debug, Default, PartialEq)]
pub struct Imported {
    pub graphs: Vec<Graph>,
    /// The recording each graph came from (the `group` column).
    pub group: String,
    /// Messages not used, by reason.
    pub skipped: BTreeMap<&'static str, usize>,
}

/// A little CDR reader: positions are counted from the end of the 4-byte
/// encapsulation header, as alignment is.
struct Cdr<'a> {
    data: &'a [u8],
    pos: usize,
    little: bool,
}

impl<'a> Cdr<'a> {
    fn new(message: &'a [u8]) -> Result<Self> {
        let Some((header, data)) = message.split_at_checked(4) else {
            bail!("shorter than a CDR header");
        };
        let little = match header[1] {
            0x00 => false,
            0x01 => true,
            other => bail!("CDR encapsulation {other:#04x}: expected plain CDR (0x00 or 0x01)"),
        };
        Ok(Self {
            data,
            pos: 0,
            little,
        })
    }

    fn take(&mut self, n: usize, align: usize) -> Result<&'a [u8]> {
        self.pos = self.pos.div_ceil(align) * align;
        let end = self.pos.checked_add(n).context("length overflow")?;
        let bytes = self
            .data
            .get(self.pos..end)
            .with_context(|| format!("truncated at byte {} of {}", self.pos, self.data.len()))?;
        self.pos = end;
        Ok(bytes)
    }

    fn u32(&mut self) -> Result<u32> {
        let b: [u8; 4] = self.take(4, 4)?.try_into().expect("4 bytes");
        Ok(if self.little {
            u32::from_le_bytes(b)
        } else {
            u32::from_be_bytes(b)
        })
    }

    fn f64(&mut self) -> Result<f64> {
        let b: [u8; 8] = self.take(8, 8)?.try_into().expect("8 bytes");
        Ok(if self.little {
            f64::from_le_bytes(b)
        } else {
            f64::from_be_bytes(b)
        })
    }

    fn string(&mut self) -> Result<String> {
        let n = self.u32()? as usize;
        let bytes = self.take(n, 1)?;
        // The length counts the terminating NUL.
        let text = bytes.strip_suffix(&[0]).unwrap_or(bytes);
        Ok(String::from_utf8_lossy(text).into_owned())
    }

    /// A sequence length, bounded by the bytes left (each element takes at
    /// least `min_size` bytes), so that a lying length cannot allocate.
    fn count(&mut self, min_size: usize) -> Result<usize> {
        let n = self.u32()? as usize;
        let left = self.data.len().saturating_sub(self.pos);
        if n.saturating_mul(min_size.max(1)) > left {
            bail!("a sequence of {n} elements in {left} bytes");
        }
        Ok(n)
    }

    /// std_msgs/Header: (sec, nanosec, frame_id).
    fn header(&mut self) -> Result<(i32, u32, String)> {
        let sec = self.u32()? as i32;
        let nanosec = self.u32()?;
        Ok((sec, nanosec, self.string()?))
    }
}

/// One decoded Detection3DArray (vision_msgs 4.x, ROS 2 Humble and later):
/// the header's stamp and frame, and its detections.
#[derive(Debug, Clone, PartialEq)]
pub struct Detections {
    pub stamp: (i32, u32),
    pub frame_id: String,
    pub detections: Vec<Detection>,
}

/// One detection: its hypotheses (class id, score) and its box centre.
#[derive(Debug, Clone, PartialEq)]
pub struct Detection {
    pub hypotheses: Vec<(String, f64)>,
    pub centre: [f64; 3],
}

pub fn decode_detections(message: &[u8]) -> Result<Detections> {
    let mut c = Cdr::new(message)?;
    let (sec, nanosec, frame_id) = c.header()?;
    let n = c.count(4)?;
    let mut detections = Vec::with_capacity(n);
    for _ in 0..n {
        let _ = c.header()?;
        let k = c.count(4)?;
        let mut hypotheses = Vec::with_capacity(k);
        for _ in 0..k {
            // ObjectHypothesisWithPose: hypothesis (class_id, score), then a
            // PoseWithCovariance (7 + 36 doubles) that hoi does not use.
            let class_id = c.string()?;
            let score = c.f64()?;
            for _ in 0..7 + 36 {
                c.f64()?;
            }
            hypotheses.push((class_id, score));
        }
        // BoundingBox3D: centre pose (position, orientation), size.
        let position = [c.f64()?, c.f64()?, c.f64()?];
        for _ in 0..4 + 3 {
            c.f64()?;
        }
        let _id = c.string()?;
        detections.push(Detection {
            hypotheses,
            centre: position,
        });
    }
    Ok(Detections {
        stamp: (sec, nanosec),
        frame_id,
        detections,
    })
}

pub fn decode_string(message: &[u8]) -> Result<String> {
    Cdr::new(message)?.string()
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
    let names: BTreeMap<String, String> = opts
        .classes
        .iter()
        .map(|c| {
            c.split_once('=')
                .map(|(id, name)| (id.trim().to_string(), name.trim().to_string()))
                .with_context(|| {
                    format!("--class {c:?}: expected ID=NAME, for example --class 47=cup")
                })
        })
        .collect::<Result<_>>()?;
    let mut out = Imported {
        group: opts
            .bag
            .file_stem()
            .map_or("bag".into(), |s| s.to_string_lossy().into_owned()),
        ..Imported::default()
    };
    let mut topics_seen = 0usize;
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
        let mut label: Option<String> = None;
        for m in &messages {
            topics_seen += usize::from(take(m, opts, &names, &mut label, &mut out));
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
    opts: &ImportOptions,
    names: &BTreeMap<String, String>,
    label: &mut Option<String>,
    out: &mut Imported,
) -> bool {
    let ch = &m.channel;
    let schema = ch.schema.as_ref().map_or("", |s| s.name.as_str());
    if opts.label_topic.as_deref() == Some(ch.topic.as_str()) {
        if schema != STRING {
            *out.skipped
                .entry("a label message that is not std_msgs/String")
                .or_default() += 1;
            return false;
        }
        match decode_string(&m.data) {
            Ok(l) => *label = Some(l),
            Err(_) => {
                *out.skipped
                    .entry("an undecodable label message")
                    .or_default() += 1
            }
        }
        return false;
    }
    let wanted = match &opts.topic {
        Some(t) => t == &ch.topic,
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
    let d = match decode_detections(&m.data) {
        Ok(d) => d,
        Err(_) => {
            *out.skipped.entry("undecodable").or_default() += 1;
            return true;
        }
    };
    if opts.label_topic.is_some() && label.is_none() {
        *out.skipped.entry("before the first label").or_default() += 1;
        return true;
    }
    let nodes = nodes_of(&d, names, &mut out.skipped);
    if nodes.is_empty() {
        *out.skipped.entry("no usable detection").or_default() += 1;
        return true;
    }
    out.graphs.push(Graph {
        sample: format!("{}:{}.{:09}", out.group, d.stamp.0, d.stamp.1),
        frame: 0,
        robot: "0".into(),
        label: label.clone(),
        nodes,
    });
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

/// The nodes of one message: each detection's top hypothesis (renamed by
/// `names`) at its box centre; detections that cannot be a node are counted.
fn nodes_of(
    d: &Detections,
    names: &BTreeMap<String, String>,
    skipped: &mut BTreeMap<&'static str, usize>,
) -> Vec<Node> {
    let mut nodes = Vec::new();
    for Detection { hypotheses, centre } in &d.detections {
        let Some((class, _)) = hypotheses.iter().max_by(|a, b| a.1.total_cmp(&b.1)) else {
            *skipped
                .entry("detections without a hypothesis")
                .or_default() += 1;
            continue;
        };
        if centre.iter().any(|v| !v.is_finite()) {
            *skipped
                .entry("detections at a non-finite position")
                .or_default() += 1;
            continue;
        }
        nodes.push(Node {
            object: names.get(class).cloned().unwrap_or_else(|| class.clone()),
            pos: centre.map(|v| v as f32),
            line: 0,
            ..Node::default()
        });
    }
    nodes
}

/// `hoi import rosbag`: imports and writes the canonical file, and says what
/// it skipped.
pub fn run(opts: &ImportOptions) -> Result<()> {
    let imported = import(opts)?;
    let mut bytes = Vec::new();
    let group = imported.group.clone();
    super::write_canonical_grouped(&mut bytes, &imported.graphs, &|_| group.clone())?;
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
