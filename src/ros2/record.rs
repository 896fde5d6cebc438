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

use std::io::{Read, Seek, Write};
use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Context, Result, bail};

use super::Ros2Config;
use super::mapping::{Mapping, Skipped};
use super::msgs::{DETECTIONS, Detection3DArray, STRING};
use super::node::{self, NodeArgs, RosNode};

#[derive(clap::Args, Debug)]
pub struct RecordOptions {
    /// The canonical CSV to write, or to resume.
    #[arg(long)]
    pub out: PathBuf,
    /// A config whose `[ros2]` section gives the topics, class names and
    /// frame transform (the flags go over it).
    #[arg(long)]
    pub config: Option<PathBuf>,
    #[command(flatten)]
    pub node: NodeArgs,
    /// std_msgs/String topic of labels [config: ros2.label_topic]; without
    /// one the rows have no label.
    #[arg(long)]
    pub label_topic: Option<String>,
    /// Name a class id (`--class 47=cup`) over the config's `[ros2] classes`.
    #[arg(long = "class", value_name = "ID=NAME")]
    pub classes: Vec<String>,
    /// Stop after recording this many graphs [default: until SIGINT / SIGTERM].
    #[arg(long, value_parser = crate::cli::at_least_one_u64)]
    pub max_graphs: Option<u64>,
}

/// The canonical columns of a recording (no frame, robot, pose or features).
const HEADER: &str = "sample,label,group,object,x,y,z\n";

pub fn run(opts: &RecordOptions) -> Result<()> {
    let file_config = match &opts.config {
        Some(path) => crate::config::Config::load(path)?.ros2,
        None => Ros2Config::default(),
    };
    let mut config = opts.node.over(&file_config)?;
    if opts.label_topic.is_some() {
        config.label_topic = opts.label_topic.clone();
        config
            .validate()
            .map_err(|e| anyhow::anyhow!("--label-topic: {e}"))?;
    }
    let mapping = Mapping::new(&config, &opts.classes)?;
    let group = opts
        .out
        .file_stem()
        .map_or("recording".into(), |s| s.to_string_lossy().into_owned());
    let (file, resumed) = open(&opts.out)?;
    let stop = node::stop_flag()?;
    let mut ros = RosNode::start(config, opts.node.localhost_only())?;
    let topic = ros.config.detections_topic.clone();
    let mut detections = ros.subscribe::<Detection3DArray>(&topic, DETECTIONS)?;
    let label_topic = ros.config.label_topic.clone();
    let mut labels = match &label_topic {
        Some(t) => Some(ros.subscribe::<String>(t, STRING)?),
        None => None,
    };
    let mut poll = mio::Poll::new()?;
    poll.registry()
        .register(&mut detections, mio::Token(0), mio::Interest::READABLE)?;
    if let Some(l) = &mut labels {
        poll.registry()
            .register(l, mio::Token(1), mio::Interest::READABLE)?;
    }
    let mut events = mio::Events::with_capacity(8);
    eprintln!(
        "hoi record: {} {} from {topic}{} (domain {})",
        if resumed { "resuming" } else { "recording to" },
        opts.out.display(),
        label_topic.map_or(String::new(), |t| format!(", labels from {t}")),
        ros.node.domain_id()
    );
    let mut recorder = Recorder {
        file,
        out: &opts.out,
        group,
        mapping,
        labelled: labels.is_some(),
        label: None,
        recorded: 0,
        skipped: Skipped::new(),
    };
    let done = |recorded: u64| opts.max_graphs.is_some_and(|m| recorded >= m);
    while !node::stopped(&stop) && !done(recorder.recorded) {
        node::wait(&mut poll, &mut events, Duration::from_millis(200))?;
        // Labels first: a label and the detections after it may arrive in
        // the same wake-up.
        if let Some(l) = &labels {
            recorder.take_labels(l);
        }
        while !done(recorder.recorded) {
            match detections.take() {
                Ok(None) => break,
                Ok(Some((m, _))) => recorder.record(&m)?,
                Err(_) => *recorder.skipped.entry("undecodable messages").or_default() += 1,
            }
        }
    }
    recorder.finish()
}

/// The recording being written and what it has counted.
struct Recorder<'a> {
    file: std::fs::File,
    out: &'a std::path::Path,
    group: String,
    mapping: Mapping,
    /// Whether a label topic is read (then graphs before the first label
    /// are skipped).
    labelled: bool,
    label: Option<String>,
    recorded: u64,
    skipped: Skipped,
}

impl Recorder<'_> {
    fn take_labels(&mut self, labels: &ros2_client::Subscription<String>) {
        loop {
            match labels.take() {
                Ok(None) => break,
                Ok(Some((text, _))) => self.label = Some(text),
                Err(_) => {
                    *self
                        .skipped
                        .entry("undecodable label messages")
                        .or_default() += 1
                }
            }
        }
    }

    /// One message's graph appended (one write, flushed) and announced.
    fn record(&mut self, msg: &Detection3DArray) -> Result<()> {
        if self.labelled && self.label.is_none() {
            *self.skipped.entry("before the first label").or_default() += 1;
            return Ok(());
        }
        let sample = format!("{}:{}", self.group, msg.header.stamp.label());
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
        println!(
            "recorded {} ({} objects{})",
            g.sample,
            g.nodes.len(),
            g.label.as_ref().map_or(String::new(), |l| format!(", {l}"))
        );
        Ok(())
    }

    fn finish(self) -> Result<()> {
        self.file.sync_data()?;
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

/// The recording, positioned after its last complete row: created with its
/// header, or resumed (a torn last row cut off). Whether it was resumed.
fn open(path: &std::path::Path) -> Result<(std::fs::File, bool)> {
    let (mut file, existed) = crate::files::append_data(path)?;
    let mut text = Vec::new();
    std::fs::File::open(path)?.read_to_end(&mut text)?;
    if text.is_empty() {
        file.write_all(HEADER.as_bytes())?;
        file.flush()?;
        return Ok((file, existed));
    }
    if !text.starts_with(HEADER.as_bytes()) {
        bail!(
            "{}: not a recording of hoi record (its first line is not {:?}): choose another --out",
            path.display(),
            HEADER.trim_end()
        );
    }
    let complete = text.iter().rposition(|&b| b == b'\n').map_or(0, |i| i + 1);
    if complete < text.len() {
        eprintln!(
            "hoi record: {}: cut off a torn last row ({} bytes) left by an interrupted write",
            path.display(),
            text.len() - complete
        );
        let f = std::fs::OpenOptions::new().write(true).open(path)?;
        f.set_len(complete as u64)?;
        f.sync_data()?;
        file.seek(std::io::SeekFrom::End(0))?;
    }
    Ok((file, true))
}
