//! Inference with a GCN-GRU model: evaluation on labelled sequences, and a
//! [`Tracker`] that follows streams of frames from several robots and predicts,
//! for each new frame once T past steps fit, the worker's goal from each robot's
//! point of view.
//!
//! A frame of a sample is complete when a graph of a later frame of that sample
//! arrives, or the input ends: rows of one frame from all robots come before the
//! next frame's (the frame order rule of `docs/data-format.md`).

use crate::models::gcn_gru::config::SequenceConfig;
use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::path::Path;

use anyhow::Result;
use burn::tensor::{Device, Tensor, TensorData};

use crate::checkpoint::weights;
use crate::checkpoint::{self, Checkpoint};
use crate::config::Backend;
use crate::config::families::{Answers, names_where};
use crate::data::Vocabulary;
use crate::data::{DataError, FrameOrder, Graph};
use crate::models::fused_ops;
use crate::models::gcn_gru::encoding::{
    Sequence, SequenceSet, SetOptions, StarBatch, StarEncoder, StarGraph, StepsBuilder, Window,
};
use crate::models::gcn_gru::fused::{self, FusedGcnGru};
use crate::models::gcn_gru::network::{GcnGru, GcnGruArchitecture};
use crate::models::windows::{
    Prediction, StepViews, View, WindowModel, WindowShape, WindowTracker,
};

/// A trained GCN-GRU model ready to answer.
pub struct GcnGruModel {
    pub checkpoint: Checkpoint,
    pub arch: GcnGruArchitecture,
    net: GcnGru,
    device: Device,
    /// On the CPU, windows, a robot's embeddings and its frames go through
    /// the fused forward pass (`fused.rs`, held to burn's forward pass by its
    /// tests): burn's dispatch per operation made one tracker frame cost
    /// about 600 µs.
    fused: Option<FusedGcnGru>,
    robots: Vocabulary,
    /// The robot slots the model answers for (`sequence.views`).
    views: Vec<usize>,
}

impl GcnGruModel {
    /// The model of a loaded checkpoint (see [`crate::models::load`]).
    pub fn from_checkpoint(checkpoint: Checkpoint, backend: Backend) -> Result<Self> {
        let device = crate::device::select(backend)?;
        let arch = GcnGruArchitecture::of_card(&checkpoint.card)?;
        let net = GcnGru::from_checkpoint(&checkpoint, &device)?;
        let fused = fused_forward(&arch, &net, backend)?;
        let robots = Vocabulary::from(arch.robots.clone());
        let views = crate::models::gcn_gru::encoding::view_slots(
            &robots,
            &checkpoint.card.config.section::<SequenceConfig>().views,
        )?;
        Ok(Self {
            checkpoint,
            arch,
            net,
            device,
            fused,
            robots,
            views,
        })
    }

    /// A model from its parts, without a checkpoint (benchmarks): `net` on
    /// `device`, which `backend` made.
    pub fn from_parts(
        config: crate::config::Config,
        arch: GcnGruArchitecture,
        objects: Vocabulary,
        labels: Vocabulary,
        net: GcnGru,
        device: Device,
        backend: Backend,
    ) -> Result<Self> {
        let fused = fused_forward(&arch, &net, backend)?;
        let robots = Vocabulary::from(arch.robots.clone());
        let views = (0..robots.len()).collect();
        let card = checkpoint::Card {
            format: String::new(),
            format_version: checkpoint::FORMAT_VERSION,
            hoi_version: env!("CARGO_PKG_VERSION").into(),
            config,
            architecture: checkpoint::Architecture::of(&arch),
            objects,
            labels,
            epoch: 0,
            adam_step: 0,
            history: vec![],
            best_epoch: None,
            tensors_sha256: String::new(),
            temperature: 1.0,
            feature_bound: None,
            card_sha256: None,
        };
        Ok(Self {
            checkpoint: Checkpoint {
                card,
                model: vec![],
                adam: vec![],
            },
            arch,
            net,
            device,
            fused,
            robots,
            views,
        })
    }

    /// The GCN embedding of one robot's view (what a robot shares).
    fn embed(&self, star: &StarGraph) -> Vec<f32> {
        if let Some(f) = &self.fused {
            return f.embed(star);
        }
        let batch = StarBatch::new(&[star], self.arch.extra_inputs(), &self.device);
        self.net
            .embed(&batch)
            .into_data()
            .try_to_vec::<f32>()
            .expect("f32 embeddings")
    }

    fn encoder(&self) -> StarEncoder<'_> {
        let card = &self.checkpoint.card;
        StarEncoder::new(&card.config, &card.objects, self.arch.feat_dim)
    }

    /// Builds sequences from `graphs`; robots the model does not know are an
    /// error unless the model was trained on a chosen subset (`sequence.robots`).
    pub fn sequences(&self, graphs: &[Graph], file: &Path, labelled: bool) -> Result<SequenceSet> {
        let encoder = self.encoder();
        let card = &self.checkpoint.card;
        let set = SequenceSet::build(
            graphs,
            file,
            &SetOptions {
                encoder: &encoder,
                robots: &self.robots,
                labels: &card.labels,
                labelled,
                strict_robots: card.config.section::<SequenceConfig>().robots == 0,
            },
        )?;
        Ok(set)
    }

    /// Probabilities (calibrated when the run fitted a temperature).
    pub fn predict(&self, set: &SequenceSet, windows: &[Window]) -> Vec<Vec<f32>> {
        let logits = match &self.fused {
            Some(f) if !windows.is_empty() => f.logits(set, windows, fused_ops::cores()),
            _ => self.net.logits_of(&self.arch, set, windows, &self.device),
        };
        self.checkpoint.card.probabilities(&logits)
    }
}

/// The fused forward pass of `net` where the CPU runs it (not on the GPU, and
/// where it covers the architecture).
fn fused_forward(
    arch: &GcnGruArchitecture,
    net: &GcnGru,
    backend: Backend,
) -> Result<Option<FusedGcnGru>> {
    if backend == Backend::Wgpu || fused::unsupported(arch, false).is_some() {
        return Ok(None);
    }
    Ok(Some(FusedGcnGru::new(arch, &weights::collect(net))?))
}

/// Samples followed at once: a stream that names more evicts the one least
/// recently heard (its pending frame is answered first), so a stream or a peer
/// cannot grow the tracker without bound.
pub const MAX_TRACKS: usize = 4096;

/// The frame being collected: one graph per robot (rows of a robot that come
/// back within the frame join its graph, under `data.max_nodes`), and whether
/// a robot the model leaves out saw the worker.
struct Pending {
    frame: u64,
    graphs: Vec<Graph>,
    others_saw: bool,
}

/// What the tracker keeps of one sample.
#[derive(Default)]
struct Track {
    pending: Option<Pending>,
    /// When the sample was last heard (a push counter), for eviction.
    heard: u64,
    /// Star graphs of recent frames per robot slot (only a window's span is kept).
    history: BTreeMap<u64, Vec<Option<StarGraph>>>,
    first: Option<u64>,
    /// Robot slots that have sent this sample anything: those of them among the
    /// model's views get answers.
    robots: BTreeSet<usize>,
}

/// Adds one robot's rows of the pending frame: to that robot's graph if it
/// has one (rows that alternate between robots within a frame), within
/// `data.max_nodes`; a robot the model leaves out only says whether it saw
/// the worker.
fn join(
    p: &mut Pending,
    g: Graph,
    known: bool,
    anchor: &str,
    limits: crate::data::Limits,
    file: &Path,
) -> Result<()> {
    if !known {
        p.others_saw |= g.nodes.iter().any(|n| n.object == anchor);
        return Ok(());
    }
    match p.graphs.iter_mut().find(|h| h.robot == g.robot) {
        Some(h) => {
            for n in g.nodes {
                crate::data::room_for_a_node(h, limits, file, n.line)?;
                h.nodes.push(n);
            }
        }
        None => p.graphs.push(g),
    }
    Ok(())
}

/// Follows samples frame by frame (see the module docs).
pub struct Tracker<'m> {
    model: &'m GcnGruModel,
    tracks: HashMap<String, Track>,
    /// Sample order of first appearance, so that `finish` is deterministic.
    order: Vec<String>,
    frame_order: FrameOrder,
    pushes: u64,
}

impl<'m> Tracker<'m> {
    pub fn new(model: &'m GcnGruModel) -> Self {
        Self {
            model,
            tracks: HashMap::new(),
            order: Vec::new(),
            frame_order: FrameOrder::default(),
            pushes: 0,
        }
    }

    /// Takes one graph (one robot's rows of one frame). Returns the predictions of
    /// the sample's previous frame when this graph starts a new one.
    pub fn push(&mut self, g: Graph, file: &Path) -> Result<Vec<Prediction>> {
        let robot = self.model.robots.get(&g.robot);
        if robot.is_none()
            && self
                .model
                .checkpoint
                .card
                .config
                .section::<SequenceConfig>()
                .robots
                == 0
        {
            return Err(DataError {
                file: file.to_path_buf(),
                line: g.line(),
                column: 0,
                message: format!(
                    "robot {:?} is not one the model was trained with ({})",
                    g.robot,
                    self.model.robots.names().join(", ")
                ),
            }
            .into());
        }
        let mut out = Vec::new();
        if !self.tracks.contains_key(&g.sample) {
            if self.tracks.len() >= MAX_TRACKS {
                out.extend(self.evict_oldest(file)?);
            }
            self.order.push(g.sample.clone());
        }
        self.frame_order.check(&g.sample, g.frame, g.line(), file)?;
        self.pushes += 1;
        let limits = self.model.checkpoint.card.config.data.limits();
        let anchor = &self.model.checkpoint.card.config.data.anchor;
        let track = self.tracks.entry(g.sample.clone()).or_default();
        track.heard = self.pushes;
        if let Some(p) = &mut track.pending
            && p.frame == g.frame
        {
            join(p, g, robot.is_some(), anchor, limits, file)?;
            return Ok(out);
        }
        let sample = g.sample.clone();
        let mut next = Pending {
            frame: g.frame,
            graphs: Vec::new(),
            others_saw: false,
        };
        join(&mut next, g, robot.is_some(), anchor, limits, file)?;
        if let Some(done) = track.pending.replace(next) {
            out.extend(self.complete(&sample, done, file)?);
        }
        Ok(out)
    }

    /// Answers and forgets the sample heard least recently.
    fn evict_oldest(&mut self, file: &Path) -> Result<Vec<Prediction>> {
        let Some(oldest) = self
            .tracks
            .iter()
            .min_by_key(|(_, t)| t.heard)
            .map(|(s, _)| s.clone())
        else {
            return Ok(Vec::new());
        };
        let pending = self.tracks.get_mut(&oldest).and_then(|t| t.pending.take());
        let out = match pending {
            Some(p) => self.complete(&oldest, p, file)?,
            None => Vec::new(),
        };
        self.tracks.remove(&oldest);
        self.order.retain(|s| *s != oldest);
        self.frame_order.forget(&oldest);
        Ok(out)
    }

    /// How many samples and pending graphs the tracker holds (tests).
    pub fn held(&self) -> (usize, usize) {
        let graphs = self
            .tracks
            .values()
            .filter_map(|t| t.pending.as_ref())
            .map(|p| p.graphs.len())
            .sum();
        (self.tracks.len(), graphs)
    }

    /// Completes every pending frame (the end of the input).
    pub fn finish(&mut self, file: &Path) -> Result<Vec<Prediction>> {
        let mut out = Vec::new();
        for sample in self.order.clone() {
            let pending = self.tracks.get_mut(&sample).and_then(|t| t.pending.take());
            if let Some(p) = pending {
                out.extend(self.complete(&sample, p, file)?);
            }
        }
        Ok(out)
    }

    fn complete(&mut self, sample: &str, pending: Pending, file: &Path) -> Result<Vec<Prediction>> {
        let Pending {
            frame,
            graphs,
            others_saw,
        } = pending;
        let model = self.model;
        let encoder = model.encoder();
        let r = model.robots.len();
        let track = self.tracks.get_mut(sample).expect("tracked sample");
        // The robots that sent rows of this sample, up to this frame.
        for g in &graphs {
            if let Some(slot) = model.robots.get(&g.robot) {
                track.robots.insert(slot);
            }
        }
        let mut views: Vec<Option<StarGraph>> = vec![None; r];
        // A robot the model leaves out (`sequence.robots`) that saw the worker
        // makes the frame count, as in training.
        let seen = others_saw;
        for g in &graphs {
            if let Some(slot) = model.robots.get(&g.robot) {
                // Without the anchor, the robot did not see the worker: a masked step.
                views[slot] = encoder.encode(g, file, false)?;
            }
        }
        if !seen && views.iter().all(Option::is_none) {
            return Ok(Vec::new());
        }
        let first = *track.first.get_or_insert(frame);
        track.history.insert(frame, views);
        let span = model.window().span();
        // Keep what a later window can still reach.
        let keep_from = frame.saturating_sub(span);
        track.history = track.history.split_off(&keep_from);
        if frame < first + span {
            return Ok(Vec::new());
        }
        let set = window_ending(&track.history, sample, frame, &model.arch, r);
        let seen_by: Vec<String> = track.history[&frame]
            .iter()
            .enumerate()
            .filter(|(_, v)| v.is_some())
            .map(|(slot, _)| model.robots.name(slot).to_string())
            .collect();
        let owners: Vec<usize> = track
            .robots
            .iter()
            .copied()
            .filter(|r| model.views.contains(r))
            .collect();
        let windows: Vec<Window> = owners
            .iter()
            .map(|&own| Window {
                sequence: 0,
                end: frame,
                own,
            })
            .collect();
        let probs = model.predict(&set, &windows);
        Ok(owners
            .iter()
            .zip(probs)
            .map(|(&own, probabilities)| Prediction {
                sample: sample.to_string(),
                frame,
                robot: model.robots.name(own).to_string(),
                probabilities,
                seen_by: seen_by.clone(),
            })
            .collect())
    }
}

/// A one-sequence set of the steps of the window that ends at `frame`: the
/// views of every `stride`-th frame back to `steps` of them.
fn window_ending(
    history: &BTreeMap<u64, Vec<Option<StarGraph>>>,
    sample: &str,
    frame: u64,
    arch: &GcnGruArchitecture,
    robots: usize,
) -> SequenceSet {
    let mut set = SequenceSet::default();
    let mut seq = Sequence::new(sample.to_string(), None, 0);
    for k in (0..arch.steps as u64).rev() {
        let Some(f) = frame.checked_sub(k * arch.stride) else {
            continue;
        };
        if let Some(views) = history.get(&f) {
            for (slot, v) in views.iter().enumerate() {
                if let Some(star) = v {
                    seq.observe(f, slot, robots, set.graphs.len() as u32);
                    set.graphs.push(star.clone());
                }
            }
        }
    }
    seq.tick(frame, robots);
    set.sequences.push(seq);
    set
}

/// The seam's view of the model (`models/windows.rs`): what `hoi infer`,
/// `hoi eval`, `hoi report` and `hoi robot` ask of it.
impl WindowModel for GcnGruModel {
    fn checkpoint(&self) -> &Checkpoint {
        &self.checkpoint
    }

    fn robots(&self) -> &Vocabulary {
        &self.robots
    }

    fn views(&self) -> &[usize] {
        &self.views
    }

    fn window(&self) -> WindowShape {
        WindowShape {
            steps: self.arch.steps,
            stride: self.arch.stride,
        }
    }

    fn input_widths(&self) -> (usize, usize) {
        (self.arch.pose_dim, self.arch.feat_dim)
    }

    fn embedding_width(&self) -> usize {
        *self.arch.gcn.widths.last().expect("a GCN layer")
    }

    /// Input without a `frame` column is refused before any work: each of
    /// its samples is one scene graph, the input of a scene-graph run, and
    /// a window needs frames (without the check the first error would be
    /// about robot "0", which says nothing of the mix-up).
    fn check_input(&self, has_frame: bool, file: &Path) -> Result<()> {
        if has_frame {
            return Ok(());
        }
        anyhow::bail!(
            "{}: this run is a gcn-gru model: it answers robots' views of a sequence of frames (rows with frame and robot columns, robots {}); the input has no frame column, as the single scene graphs of {} runs do",
            file.display(),
            self.robots.names().join(", "),
            names_where(|f| f.answers == Answers::Graphs)
        )
    }

    /// The evaluation windows are `sequence.every` apart, as in training.
    fn evaluate(&self, graphs: &[Graph], file: &Path) -> Result<(Vec<usize>, Vec<Vec<f32>>)> {
        let set = self.sequences(graphs, file, true)?;
        let q = &self.checkpoint.card.config.section::<SequenceConfig>();
        let windows = set.windows(q.history, q.stride, q.every, &self.views);
        let truth = windows
            .iter()
            .map(|w| set.sequences[w.sequence].label.expect("labelled"))
            .collect();
        Ok((truth, self.predict(&set, &windows)))
    }

    fn tracker(&self) -> Box<dyn WindowTracker + '_> {
        Box::new(Tracker::new(self))
    }

    /// The star graph of the robot's rows (`None`: no worker in them), and
    /// its GCN embedding.
    fn view(&self, g: &Graph, file: &Path) -> Result<Option<View>> {
        let Some(star) = self.encoder().encode(g, file, false)? else {
            return Ok(None);
        };
        let embedding = self.embed(&star);
        Ok(Some(View {
            embedding,
            pose: star.pose,
        }))
    }

    fn predict_views(&self, own: usize, steps: &[StepViews<'_>]) -> Vec<f32> {
        assert_eq!(steps.len(), self.arch.steps, "one entry per step");
        if let Some(f) = &self.fused {
            let logits = f.logits_of_views(own, steps);
            return crate::report::softmax(&logits, self.checkpoint.card.temperature);
        }
        let e = self.embedding_width();
        let mut table: Vec<f32> = Vec::new();
        let mut builder = StepsBuilder::new(self.arch.layout(), 1);
        builder.own(0, own);
        for (step, (views, own_pose)) in steps.iter().enumerate() {
            for (robot, view) in views.iter().enumerate() {
                if let Some(v) = view {
                    builder.view(0, step, robot, own, table.len() / e);
                    table.extend_from_slice(v);
                }
            }
            if let Some(q) = own_pose {
                builder.pose(0, step, q);
            }
        }
        let rows = table.len() / e;
        if rows == 0 {
            table = vec![0f32; e];
        }
        let d = &self.device;
        let steps = builder.build(rows, d);
        let embeddings = Tensor::from_data(TensorData::new(table, [rows.max(1), e]), d);
        let logits = self.net.temporal(embeddings, &steps, self.arch.layout());
        let logits = logits.into_data().try_to_vec::<f32>().expect("f32 logits");
        crate::report::softmax(&logits, self.checkpoint.card.temperature)
    }
}

impl WindowTracker for Tracker<'_> {
    fn push(&mut self, g: Graph, file: &Path) -> Result<Vec<Prediction>> {
        Tracker::push(self, g, file)
    }

    fn finish(&mut self, file: &Path) -> Result<Vec<Prediction>> {
        Tracker::finish(self, file)
    }
}
