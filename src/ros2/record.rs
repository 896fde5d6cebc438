//! `hoi record`: the seed's data collection on a live robot. Subscribes to the
//! detections and (optionally) a label topic, and appends each
//! Detection3DArray as canonical rows, labelled by the latest label message,
//! with the file's name as the `group`, so a split keeps a recording whole.
//!
//! Each graph's rows go to the file in one write and are flushed before the
//! line saying so is printed: a kill leaves every announced graph intact. Run
//! again on the same file and the recording resumes after its last complete
//! row (a row torn by a kill mid-write is cut off, and said). A file hoi did
//! not create is never appended to.

use std::collections::HashSet;
use std::io::{BufRead, Seek, Write};
use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::{Context, Result, bail};

use super::mapping::{Mapping, Skipped, usable_name};
use super::msgs::{DETECTIONS, Detection3DArray, STRING};
use super::node::{self, NodeOptions, RosNode, Taken};

/// What `hoi record` runs with: its flags as plain values (`cli/record.rs`).
#[derive(Debug)]
pub struct RecordOptions {
    /// The canonical CSV to write, or to resume.
    pub out: PathBuf,
    /// A config whose `[ros2]` section gives the topics, class names and
    /// frame transform (the flags go over it).
    pub config: Option<PathBuf>,
    pub node: NodeOptions,
    /// std_msgs/String topic of labels [config: ros2.label_topic]; without
    /// one the rows have no label.
    pub label_topic: Option<String>,
    /// Name a class id (`--class 47=cup`) over the config's `[ros2] classes`.
    pub classes: Vec<String>,
    /// Stop after recording this many graphs [default: until SIGINT / SIGTERM].
    pub max_graphs: Option<u64>,
}

/// The canonical columns of a recording (no frame, robot, pose or features).
const HEADER: &str = "sample,label,group,object,x,y,z\n";

pub fn run(opts: &RecordOptions) -> Result<()> {
    let full = match &opts.config {
        Some(path) => crate::config::Config::load(path)?,
        None => crate::config::Config::default(),
    };
    let mut config = opts.node.over(&full.ros2)?;
    if opts.label_topic.is_some() {
        config.label_topic = opts.label_topic.clone();
        config
            .validate()
            .map_err(|e| anyhow::anyhow!("{}", super::node::as_flag(&e.to_string())))?;
    }
    let mapping = Mapping::new(&config, &opts.classes, full.data.max_nodes)?
        .with_min_keypoint_confidence(full.data.min_keypoint_confidence);
    let group = opts
        .out
        .file_stem()
        .map_or("recording".into(), |s| s.to_string_lossy().into_owned());
    let stop = node::stop_flag()?;
    let mut ros = RosNode::start(config, &opts.node)?;
    let topic = ros.config.detections_topic.clone();
    let label_topic = ros.config.label_topic.clone();
    let detections = ros.subscribe::<Detection3DArray>(&topic, DETECTIONS)?;
    let labels = match label_topic.as_deref() {
        Some(t) => Some(ros.subscribe::<String>(t, STRING)?),
        None => None,
    };
    let mut diagnostics = ros.diagnostics("hoi record")?;
    // Opened once the node is up, so a node that cannot start leaves no file.
    let (file, samples) = open(&opts.out)?;
    eprintln!(
        "hoi record: {} {} from {topic}{} ({})",
        if samples.is_empty() {
            "recording to".to_string()
        } else {
            format!("resuming ({} graphs) in", samples.len())
        },
        opts.out.display(),
        label_topic.map_or(String::new(), |t| format!(", labels from {t}")),
        ros.describe()
    );
    let mut recorder = Recorder {
        file,
        out: &opts.out,
        group,
        mapping,
        labelled: labels.is_some(),
        label: None,
        samples,
        recorded: 0,
        skipped: Skipped::new(),
    };
    let done = |recorded: u64| opts.max_graphs.is_some_and(|m| recorded >= m);
    let stdout = &mut std::io::stdout().lock();
    loop {
        let stopping = node::stopped(&stop);
        if !stopping {
            ros.wait(Duration::from_millis(200))?;
        }
        // Stopping, what has arrived is still recorded: a peer that saw its
        // messages acknowledged finds them in the file.
        for taken in node::take_both(&detections, labels.as_ref()) {
            if done(recorder.recorded) {
                break;
            }
            match taken {
                Taken::First(m) => recorder.record(&m, stdout)?,
                Taken::Second(text) => recorder.take_label(text),
                Taken::BadFirst => recorder.skip("undecodable messages"),
                Taken::BadSecond => {
                    // The label it replaced no longer holds.
                    recorder.label = None;
                    recorder.skip("undecodable label messages");
                }
            }
        }
        let end = stopping || done(recorder.recorded);
        diagnostics.tick(&[("recorded", recorder.recorded)], &recorder.skipped, end);
        if end {
            break;
        }
    }
    recorder.finish()
}

/// The recording being written and what it has counted.
struct Recorder<'a> {
    file: std::fs::File,
    out: &'a Path,
    group: String,
    mapping: Mapping,
    /// Whether a label topic is read (then graphs before the first label
    /// are skipped).
    labelled: bool,
    label: Option<String>,
    /// The samples in the file: a message stamped as one of them would merge
    /// into its graph, so it is skipped.
    samples: HashSet<String>,
    recorded: u64,
    skipped: Skipped,
}

impl Recorder<'_> {
    fn skip(&mut self, why: &'static str) {
        *self.skipped.entry(why).or_default() += 1;
    }

    fn take_label(&mut self, text: String) {
        if usable_name(&text) {
            self.label = Some(text);
        } else {
            // An empty or unreadable label labels nothing after it.
            self.label = None;
            self.skip("labels that are empty, over 256 bytes or have control characters");
        }
    }

    /// One message's graph appended (one write, flushed) and announced.
    fn record(&mut self, msg: &Detection3DArray, stdout: &mut dyn Write) -> Result<()> {
        if self.labelled && self.label.is_none() {
            self.skip("before the first usable label");
            return Ok(());
        }
        let sample = format!("{}:{}", self.group, msg.header.stamp.label());
        if self.samples.contains(&sample) {
            self.skip("messages stamped as an earlier one");
            return Ok(());
        }
        let Some(g) = self
            .mapping
            .graph(msg, sample, self.label.clone(), &mut self.skipped)
        else {
            return Ok(());
        };
        let mut rows = Vec::new();
        let group = self.group.clone();
        crate::data::write_canonical_grouped(&mut rows, std::slice::from_ref(&g), &|_| {
            group.clone()
        })?;
        // The rows without their header line: one write, then flushed.
        let Some(body) = rows.strip_prefix(HEADER.as_bytes()) else {
            bail!("a recorded graph's columns differ from {HEADER:?}");
        };
        self.file
            .write_all(body)
            .and_then(|()| self.file.flush())
            .with_context(|| format!("cannot write {}", self.out.display()))?;
        self.recorded += 1;
        writeln!(
            stdout,
            "recorded {} ({} objects{})",
            g.sample,
            g.nodes.len(),
            g.label.as_ref().map_or(String::new(), |l| format!(", {l}"))
        )
        .context("standard output is closed")?;
        self.samples.insert(g.sample);
        Ok(())
    }

    fn finish(self) -> Result<()> {
        self.file
            .sync_data()
            .with_context(|| format!("cannot sync {}", self.out.display()))?;
        eprintln!(
            "hoi record: {} to {}",
            crate::report::plural(self.recorded as usize, "graph"),
            self.out.display()
        );
        for (why, n) in &self.skipped {
            eprintln!("skipped {n}: {why}");
        }
        Ok(())
    }
}

/// The recording, locked for this process and positioned after its last
/// complete row: created with its header, or resumed (a torn last row cut
/// off and shown). The samples it holds come with it.
fn open(path: &Path) -> Result<(std::fs::File, HashSet<String>)> {
    let (mut file, _) = crate::files::append_data(path)?;
    let named = |what: &str| format!("{what} {}", path.display());
    file.try_lock().map_err(|_| {
        anyhow::anyhow!(
            "{}: another process (a second hoi record?) holds it: one recorder a file",
            path.display()
        )
    })?;
    let len = file.metadata().with_context(|| named("cannot read"))?.len();
    if len == 0 {
        file.write_all(HEADER.as_bytes())
            .and_then(|()| file.flush())
            .with_context(|| named("cannot write"))?;
        return Ok((file, HashSet::new()));
    }
    // Read line by line: what is held is the set of samples, not the file.
    let mut reader =
        std::io::BufReader::new(std::fs::File::open(path).with_context(|| named("cannot read"))?);
    let mut line = Vec::new();
    reader
        .read_until(b'\n', &mut line)
        .with_context(|| named("cannot read"))?;
    if line != HEADER.as_bytes() {
        bail!(
            "{}: not a recording of hoi record (its first line is not {:?}): choose another --out",
            path.display(),
            HEADER.trim_end()
        );
    }
    let mut samples = HashSet::new();
    let mut complete = line.len() as u64;
    loop {
        line.clear();
        let n = reader
            .read_until(b'\n', &mut line)
            .with_context(|| named("cannot read"))?;
        if n == 0 || !line.ends_with(b"\n") {
            break;
        }
        complete += n as u64;
        // The sample is the first field, quoted where it holds a comma.
        let mut row = csv::ReaderBuilder::new()
            .has_headers(false)
            .from_reader(line.as_slice());
        if let Some(Ok(record)) = row.records().next()
            && let Some(sample) = record.get(0)
        {
            samples.insert(sample.to_string());
        }
    }
    if complete < len {
        eprintln!(
            "hoi record: {}: cut off a torn last row left by an interrupted write ({} bytes): {:?}",
            path.display(),
            line.len(),
            String::from_utf8_lossy(&line[..line.len().min(200)])
        );
        file.set_len(complete)
            .with_context(|| named("cannot cut"))?;
        file.sync_data().with_context(|| named("cannot sync"))?;
    }
    file.seek(std::io::SeekFrom::End(0))
        .with_context(|| named("cannot seek in"))?;
    Ok((file, samples))
}
