//! Sequence data for the GCN-GRU model: star graphs per (frame, robot), the
//! sequences they form, the windows of T + 1 time steps that are the examples,
//! and the dense tensors a batch of windows becomes.
//!
//! A sample is one sequence with one label (the worker's goal). Each robot that
//! saw the worker in a frame gives one star graph: the anchor (the human) is the
//! centre, every other detection a leaf joined to it by an edge whose weight
//! follows from their distance (`gcn.edge_weight`). A window ending at frame f
//! holds the frames f − T·stride, …, f − stride, f; a robot that did not see the
//! worker in one of them is a masked slot, never an error.

use crate::models::gcn_gru::config::GcnConfig;
use crate::models::gcn_gru::config::TemporalConfig;
use std::collections::HashMap;
use std::path::Path;

use burn::tensor::{Device, Int, Tensor, TensorData};

use crate::config::Config;
use crate::data::Vocabulary;
use crate::data::{DataError, FrameOrder, Graph};
use crate::models::gcn_gru::config::EdgeWeight;

/// One robot's view of one frame, encoded: the centre is node 0.
#[derive(Debug, Clone, PartialEq)]
pub struct StarGraph {
    /// Object class of each node; `classes[0]` is the anchor.
    pub classes: Vec<u32>,
    /// Node positions in the robot's frame, metres.
    pub positions: Vec<[f32; 3]>,
    /// `feat_*` of each node, row-major (empty when the model uses none).
    pub features: Vec<f32>,
    /// Edge weight of leaf j (index j − 1): centre ↔ node j.
    pub weights: Vec<f32>,
    /// The pose vector on the anchor row, if the detector gave one.
    pub pose: Option<Vec<f32>>,
}

impl StarGraph {
    pub fn len(&self) -> usize {
        self.classes.len()
    }

    pub fn is_empty(&self) -> bool {
        self.classes.is_empty()
    }

    /// D'^−1/2 (A + I) D'^−1/2 with A the symmetric star adjacency (A_0j = A_j0 =
    /// w_j), row-major n × n. For a star the product has a closed form: D'_00 =
    /// 1 + Σ w, D'_jj = 1 + w_j.
    pub fn normalized_adjacency(&self) -> Vec<f32> {
        let n = self.len();
        let mut a = vec![0f32; n * n];
        let d0 = 1.0 + self.weights.iter().sum::<f32>();
        a[0] = 1.0 / d0;
        for (k, &w) in self.weights.iter().enumerate() {
            let j = k + 1;
            let dj = 1.0 + w;
            let off = w / (d0 * dj).sqrt();
            a[j] = off;
            a[j * n] = off;
            a[j * n + j] = 1.0 / dj;
        }
        a
    }
}

/// The edge weight for a centre–object distance `d` (metres).
pub fn edge_weight(kind: EdgeWeight, sigma: f64, d: f32) -> f32 {
    match kind {
        EdgeWeight::Distance => d,
        EdgeWeight::Inverse => 1.0 / d.max(0.1),
        EdgeWeight::Gaussian => (-(d * d) / (2.0 * (sigma * sigma) as f32)).exp(),
    }
}

/// What a star graph needs from the model's config and vocabulary.
pub struct StarEncoder<'a> {
    pub objects: &'a Vocabulary,
    pub anchor: &'a str,
    pub edge_weight: EdgeWeight,
    pub sigma: f64,
    /// 0 = the pose is not used.
    pub pose_dim: usize,
    /// 0 = features are not used.
    pub feat_dim: usize,
    pub max_nodes: usize,
    pub unknown_object: Option<usize>,
}

impl<'a> StarEncoder<'a> {
    pub fn new(config: &'a Config, objects: &'a Vocabulary, feat_dim: usize) -> Self {
        let unknown_object = config
            .data
            .unknown_object
            .as_deref()
            .and_then(|n| objects.get(n));
        Self {
            objects,
            anchor: &config.data.anchor,
            edge_weight: config.section::<GcnConfig>().edge_weight,
            sigma: config.section::<GcnConfig>().sigma,
            pose_dim: if config.section::<TemporalConfig>().pose {
                config.section::<TemporalConfig>().pose_dim
            } else {
                0
            },
            feat_dim: if config.section::<GcnConfig>().node_features {
                feat_dim
            } else {
                0
            },
            max_nodes: config.data.max_nodes,
            unknown_object,
        }
    }

    /// Encodes one graph. `Ok(None)`: the anchor is not in it (an unobserved step,
    /// which only inference accepts: `anchor_required` makes it an error).
    pub fn encode(
        &self,
        g: &Graph,
        file: &Path,
        anchor_required: bool,
    ) -> Result<Option<StarGraph>, DataError> {
        let error = |line: u64, message: String| data_error(file, line, message);
        let Some(centre) = self.centre(g, file, anchor_required)? else {
            return Ok(None);
        };
        let class_of = |n: &crate::data::Node| -> Result<u32, DataError> {
            match self.objects.get(&n.object).or(self.unknown_object) {
                Some(c) => Ok(c as u32),
                None => Err(error(
                    n.line,
                    crate::data::unknown_object(&n.object, self.objects),
                )),
            }
        };
        let pose = if self.pose_dim == 0 || centre.pose.is_empty() {
            None
        } else if centre.pose.len() != self.pose_dim {
            return Err(error(
                centre.line,
                format!(
                    "pose vector of the wrong length: {} values, the model expects {} (temporal.pose_dim)",
                    centre.pose.len(),
                    self.pose_dim
                ),
            ));
        } else {
            Some(centre.pose.clone())
        };
        let leaves = g.nodes.iter().filter(|n| !std::ptr::eq(*n, centre));
        let ordered: Vec<&crate::data::Node> = std::iter::once(centre).chain(leaves).collect();
        let mut star = StarGraph {
            classes: Vec::with_capacity(ordered.len()),
            positions: Vec::with_capacity(ordered.len()),
            features: Vec::new(),
            weights: Vec::with_capacity(ordered.len() - 1),
            pose,
        };
        for n in &ordered {
            star.classes.push(class_of(n)?);
            star.positions.push(n.pos);
            if self.feat_dim > 0 {
                if n.feat.len() != self.feat_dim {
                    return Err(error(
                        n.line,
                        format!(
                            "{} feature values (feat_*), the model expects {}",
                            n.feat.len(),
                            self.feat_dim
                        ),
                    ));
                }
                star.features.extend_from_slice(&n.feat);
            }
        }
        let c = centre.pos;
        for n in &ordered[1..] {
            let d =
                ((n.pos[0] - c[0]).powi(2) + (n.pos[1] - c[1]).powi(2) + (n.pos[2] - c[2]).powi(2))
                    .sqrt();
            star.weights
                .push(edge_weight(self.edge_weight, self.sigma, d));
        }
        Ok(Some(star))
    }

    /// The graph's one anchor node (the star's centre), `None` for a view
    /// without the worker where that is allowed; a second anchor or too many
    /// nodes is an error.
    fn centre<'g>(
        &self,
        g: &'g Graph,
        file: &Path,
        anchor_required: bool,
    ) -> Result<Option<&'g crate::data::Node>, DataError> {
        let where_ = || {
            format!(
                "graph (sample {:?}, frame {}, robot {:?})",
                g.sample, g.frame, g.robot
            )
        };
        let mut anchors = g.nodes.iter().filter(|n| n.object == self.anchor);
        let Some(centre) = anchors.next() else {
            if anchor_required {
                return Err(data_error(
                    file,
                    g.line(),
                    format!(
                        "{} has no `{}` node: a star graph needs the anchor at its centre (data.anchor); leave out the frames where the robot did not see the worker",
                        where_(),
                        self.anchor
                    ),
                ));
            }
            return Ok(None);
        };
        if let Some(second) = anchors.next() {
            return Err(data_error(
                file,
                second.line,
                format!(
                    "{} has a second `{}` node (the first is on line {}): a star graph has one centre",
                    where_(),
                    self.anchor,
                    centre.line
                ),
            ));
        }
        if g.nodes.len() > self.max_nodes {
            return Err(data_error(
                file,
                g.line(),
                format!(
                    "{} has {} nodes, above the limit of {} (raise data.max_nodes)",
                    where_(),
                    g.nodes.len(),
                    self.max_nodes
                ),
            ));
        }
        Ok(Some(centre))
    }
}

/// One labelled sequence: for each observed frame, the star graph of each robot
/// slot (`None` = that robot did not see the worker).
#[derive(Debug, Clone, PartialEq)]
pub struct Sequence {
    pub sample: String,
    pub label: Option<usize>,
    /// Observed frames, ascending.
    pub frames: Vec<u64>,
    /// Graph index per (frame position, robot slot).
    steps: HashMap<u64, Vec<Option<u32>>>,
    /// Line of the sequence's first row (error messages).
    pub line: u64,
}

impl Sequence {
    pub fn new(sample: String, label: Option<usize>, line: u64) -> Self {
        Self {
            sample,
            label,
            frames: Vec::new(),
            steps: HashMap::new(),
            line,
        }
    }

    /// Records that robot slot `robot` (of `robots`) saw the worker at `frame`,
    /// in graph `graph`. Frames arrive in non-decreasing order.
    pub fn observe(&mut self, frame: u64, robot: usize, robots: usize, graph: u32) {
        let slots = self
            .steps
            .entry(frame)
            .or_insert_with(|| vec![None; robots]);
        slots[robot] = Some(graph);
        if self.frames.last() != Some(&frame) {
            self.frames.push(frame);
        }
    }

    /// Records `frame` as one where the worker was seen, by no robot of the model.
    pub fn tick(&mut self, frame: u64, robots: usize) {
        self.steps
            .entry(frame)
            .or_insert_with(|| vec![None; robots]);
        if self.frames.last() != Some(&frame) {
            self.frames.push(frame);
        }
    }

    /// The graph index of `robot` at `frame`.
    pub fn graph_at(&self, frame: u64, robot: usize) -> Option<u32> {
        self.steps.get(&frame).and_then(|r| r[robot])
    }
}

/// Sequences and the star graphs they point into.
#[derive(Debug, Clone, Default)]
pub struct SequenceSet {
    pub graphs: Vec<StarGraph>,
    pub sequences: Vec<Sequence>,
}

/// One example: the window of `sequence` that ends at `end`, seen by robot `own`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Window {
    pub sequence: usize,
    pub end: u64,
    pub own: usize,
}

/// A data error at `file:line` (column 0: the whole row).
fn data_error(file: &Path, line: u64, message: String) -> DataError {
    DataError {
        file: file.to_path_buf(),
        line,
        column: 0,
        message,
    }
}

/// The robot ids of a model: those of the training data, sorted, cut to the
/// first `limit` (0 = all).
pub fn robot_vocabulary(graphs: &[Graph], limit: usize) -> Vocabulary {
    let all = Vocabulary::from_names(graphs.iter().map(|g| g.robot.as_str()));
    let keep = if limit == 0 {
        all.len()
    } else {
        limit.min(all.len())
    };
    Vocabulary::from(all.names()[..keep].to_vec())
}

/// The robot slots whose views are examples (`sequence.views`; empty = all).
pub fn view_slots(robots: &Vocabulary, views: &[String]) -> anyhow::Result<Vec<usize>> {
    if views.is_empty() {
        return Ok((0..robots.len()).collect());
    }
    views
        .iter()
        .map(|v| {
            robots.get(v).ok_or_else(|| {
                anyhow::anyhow!(
                    "sequence.views names robot {v:?}, which is not among the model's robots ({})",
                    robots.names().join(", ")
                )
            })
        })
        .collect()
}

/// Checks that no sample's frame index goes backwards in file order (graphs come
/// in order of first appearance), as a stream reader needs.
pub fn check_frame_order(graphs: &[Graph], file: &Path) -> Result<(), DataError> {
    let mut order = FrameOrder::default();
    graphs
        .iter()
        .try_for_each(|g| order.check(&g.sample, g.frame, g.line(), file))
}

/// What building a set needs besides the graphs.
pub struct SetOptions<'a> {
    pub encoder: &'a StarEncoder<'a>,
    pub robots: &'a Vocabulary,
    pub labels: &'a Vocabulary,
    /// Labels required (training / evaluation) or optional (inference).
    pub labelled: bool,
    /// Rows of robots outside `robots` are an error (false: they are left out,
    /// as when `sequence.robots` picks a subset on purpose).
    pub strict_robots: bool,
}

impl SequenceSet {
    /// Groups `graphs` (one per sample, frame, robot) into sequences. Frames
    /// without the anchor are an error when labelled, unobserved otherwise.
    pub fn build(graphs: &[Graph], file: &Path, opts: &SetOptions) -> Result<Self, DataError> {
        check_frame_order(graphs, file)?;
        let mut set = SequenceSet::default();
        let mut by_sample: HashMap<&str, usize> = HashMap::new();
        let r = opts.robots.len();
        for g in graphs {
            let robot = opts.robots.get(&g.robot);
            if robot.is_none() && opts.strict_robots {
                return Err(DataError {
                    file: file.to_path_buf(),
                    line: g.line(),
                    column: 0,
                    message: format!(
                        "robot {:?} is not one the model was trained with ({})",
                        g.robot,
                        opts.robots.names().join(", ")
                    ),
                });
            }
            let star = match robot {
                Some(_) => opts.encoder.encode(g, file, opts.labelled)?,
                None => None,
            };
            // A robot left out on purpose (`sequence.robots`) still marks the frame
            // as one where the worker was seen: the windows stay those of the
            // whole recording, whatever the number of robots that share.
            let excluded_saw =
                robot.is_none() && g.nodes.iter().any(|n| n.object == opts.encoder.anchor);
            if star.is_none() && !excluded_saw {
                continue;
            }
            let seq = *by_sample.entry(&g.sample).or_insert_with(|| {
                set.sequences
                    .push(Sequence::new(g.sample.clone(), None, g.line()));
                set.sequences.len() - 1
            });
            let s = &mut set.sequences[seq];
            if let Some(name) = &g.label {
                match opts.labels.get(name) {
                    Some(l) => s.label = Some(l),
                    None if opts.labelled => {
                        return Err(DataError {
                            file: file.to_path_buf(),
                            line: g.line(),
                            column: 0,
                            message: format!(
                                "unknown label {name:?}: the model knows {}",
                                opts.labels.names().join(", ")
                            ),
                        });
                    }
                    None => {}
                }
            }
            match (robot, star) {
                (Some(robot), Some(star)) => {
                    s.observe(g.frame, robot, r, set.graphs.len() as u32);
                    set.graphs.push(star);
                }
                _ => s.tick(g.frame, r),
            }
        }
        Ok(set)
    }

    /// Every window ending at an observed frame f with f ≥ first + T·stride and
    /// (f − first − T·stride) a multiple of `every`, once per robot slot of `views`.
    pub fn windows(&self, history: usize, stride: u64, every: u64, views: &[usize]) -> Vec<Window> {
        let span = history as u64 * stride;
        let mut out = Vec::new();
        for (i, s) in self.sequences.iter().enumerate() {
            let Some(&first) = s.frames.first() else {
                continue;
            };
            for &f in &s.frames {
                if f < first + span || !(f - first - span).is_multiple_of(every) {
                    continue;
                }
                out.extend(views.iter().map(|&own| Window {
                    sequence: i,
                    end: f,
                    own,
                }));
            }
        }
        out
    }
}

/// Shapes of the temporal input (see [`WindowBatch`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepLayout {
    pub steps: usize,
    pub robots: usize,
    pub pose_dim: usize,
    pub stride: u64,
}

/// Star graphs as dense tensors, padded to the largest: what the GCN reads.
pub struct StarBatch {
    pub graphs: usize,
    pub nodes: usize,
    /// [G, N, N] normalised adjacency, zero rows and columns for padding.
    pub adjacency: Tensor<3>,
    /// [G · N] object class per node slot (0 for padding).
    pub classes: Tensor<1, Int>,
    /// [G, N, extra] positions and / or features, if the model uses them.
    pub extras: Option<Tensor<3>>,
    /// [G, N, 1]: 1 for real nodes (the mean readout), 0 for padding.
    pub node_mask: Tensor<3>,
}

impl StarBatch {
    /// `extra_dim`: (append positions, feature count), as [`crate::models::gcn_gru::network::GcnGruArchitecture::extra_inputs`].
    /// An empty list gives one all-padding graph, so that shapes stay valid.
    pub fn new(stars: &[&StarGraph], extra_dim: (bool, usize), device: &Device) -> Self {
        let g_count = stars.len();
        let n = stars.iter().map(|g| g.len()).max().unwrap_or(1);
        let (positions, feat_dim) = extra_dim;
        let extra = if positions { 3 } else { 0 } + feat_dim;
        let gs = g_count.max(1);
        let mut adjacency = vec![0f32; gs * n * n];
        let mut classes = vec![0i64; gs * n];
        let mut node_mask = vec![0f32; gs * n];
        let mut extras = vec![0f32; gs * n * extra];
        for (li, star) in stars.iter().enumerate() {
            let k = star.len();
            let a = star.normalized_adjacency();
            for i in 0..k {
                let row = (li * n + i) * n;
                adjacency[row..row + k].copy_from_slice(&a[i * k..(i + 1) * k]);
                classes[li * n + i] = i64::from(star.classes[i]);
                node_mask[li * n + i] = 1.0;
                let o = (li * n + i) * extra;
                let mut c = 0;
                if positions {
                    extras[o..o + 3].copy_from_slice(&star.positions[i]);
                    c = 3;
                }
                if feat_dim > 0 {
                    extras[o + c..o + c + feat_dim]
                        .copy_from_slice(&star.features[i * feat_dim..(i + 1) * feat_dim]);
                }
            }
        }
        Self {
            graphs: g_count,
            nodes: n,
            adjacency: Tensor::from_data(TensorData::new(adjacency, [gs, n, n]), device),
            classes: Tensor::from_data(TensorData::new(classes, [gs * n]), device),
            extras: (extra > 0)
                .then(|| Tensor::from_data(TensorData::new(extras, [gs, n, extra]), device)),
            node_mask: Tensor::from_data(TensorData::new(node_mask, [gs, n, 1]), device),
        }
    }
}

/// What the temporal model reads of a batch of windows, besides the embeddings.
///
/// Robot slots are fixed: per step, slot 0 is the own robot's view and slot
/// 1 + r is robot r's, in the card's `robots` order, with the own robot's
/// fixed slot left empty (its view is slot 0), so that slot 1 + r means robot
/// r whoever is looking; `own` says who is (see `GcnGru::temporal`).
pub struct Steps {
    pub windows: usize,
    /// [B · S · (R + 1)] rows of the embedding table; the row one past the
    /// embeddings is a missing view.
    pub slots: Tensor<1, Int>,
    /// [B, S, R + 1]: 1 where the slot's robot saw the worker.
    pub present: Tensor<3>,
    /// [B, R]: one-hot of the own robot.
    pub own: Tensor<2>,
    /// [B, S, pose_dim + 1]: the own robot's pose and a 1 when it has one.
    pub pose: Option<Tensor<3>>,
}

/// Fills [`Steps`] window by window: one way to lay out the step input, for
/// training batches ([`WindowBatch`]) and for a robot fusing the embeddings
/// it received (`WindowModel::predict_views`).
pub struct StepsBuilder {
    layout: StepLayout,
    windows: usize,
    rows: Vec<Option<usize>>,
    present: Vec<f32>,
    own: Vec<f32>,
    pose: Vec<f32>,
}

impl StepsBuilder {
    pub fn new(layout: StepLayout, windows: usize) -> Self {
        let (s, r, p) = (layout.steps, layout.robots, layout.pose_dim);
        Self {
            layout,
            windows,
            rows: vec![None; windows * s * (r + 1)],
            present: vec![0.0; windows * s * (r + 1)],
            own: vec![0.0; windows * r],
            pose: vec![0.0; windows * s * (p + 1)],
        }
    }

    /// Window `window` is seen from robot `own`.
    pub fn own(&mut self, window: usize, own: usize) {
        self.own[window * self.layout.robots + own] = 1.0;
    }

    /// Robot `robot` saw the worker at `step` of `window`: its view is row
    /// `row` of the embedding table. `own` is the window's own robot.
    pub fn view(&mut self, window: usize, step: usize, robot: usize, own: usize, row: usize) {
        let slot = if robot == own { 0 } else { 1 + robot };
        let at = (window * self.layout.steps + step) * (self.layout.robots + 1) + slot;
        self.rows[at] = Some(row);
        self.present[at] = 1.0;
    }

    /// The own robot's pose at `step` of `window`.
    pub fn pose(&mut self, window: usize, step: usize, pose: &[f32]) {
        let p = self.layout.pose_dim;
        if p == 0 {
            return;
        }
        let o = (window * self.layout.steps + step) * (p + 1);
        self.pose[o..o + p].copy_from_slice(pose);
        self.pose[o + p] = 1.0;
    }

    /// The tensors, for an embedding table of `rows` rows.
    pub fn build(self, rows: usize, device: &Device) -> Steps {
        let (b, s, r, p) = (
            self.windows,
            self.layout.steps,
            self.layout.robots,
            self.layout.pose_dim,
        );
        let slots: Vec<i64> = self
            .rows
            .iter()
            .map(|row| row.unwrap_or(rows) as i64)
            .collect();
        Steps {
            windows: b,
            slots: Tensor::from_data(TensorData::new(slots, [b * s * (r + 1)]), device),
            present: Tensor::from_data(TensorData::new(self.present, [b, s, r + 1]), device),
            own: Tensor::from_data(TensorData::new(self.own, [b, r]), device),
            pose: (p > 0)
                .then(|| Tensor::from_data(TensorData::new(self.pose, [b, s, p + 1]), device)),
        }
    }
}

/// A batch of windows as dense tensors: the distinct star graphs it uses (the
/// GCN runs once on each) and, per window, step and robot slot, which of them.
pub struct WindowBatch {
    pub stars: StarBatch,
    pub steps: Steps,
    pub targets: Option<Tensor<1, Int>>,
}

impl WindowBatch {
    pub fn new(
        set: &SequenceSet,
        windows: &[Window],
        layout: StepLayout,
        extra_dim: (bool, usize),
        device: &Device,
    ) -> Self {
        let (steps, robots, stride) = (layout.steps, layout.robots, layout.stride);
        // Distinct graphs of the batch, in first-use order.
        let mut local: HashMap<u32, usize> = HashMap::new();
        let mut used: Vec<u32> = Vec::new();
        let mut builder = StepsBuilder::new(layout, windows.len());
        for (wi, w) in windows.iter().enumerate() {
            let s = &set.sequences[w.sequence];
            builder.own(wi, w.own);
            for step in 0..steps {
                let back = (steps - 1 - step) as u64 * stride;
                let Some(frame) = w.end.checked_sub(back) else {
                    continue;
                };
                for robot in 0..robots {
                    let Some(g) = s.graph_at(frame, robot) else {
                        continue;
                    };
                    let next = used.len();
                    let li = *local.entry(g).or_insert_with(|| {
                        used.push(g);
                        next
                    });
                    builder.view(wi, step, robot, w.own, li);
                    if robot == w.own
                        && let Some(p) = &set.graphs[g as usize].pose
                    {
                        builder.pose(wi, step, p);
                    }
                }
            }
        }
        let stars: Vec<&StarGraph> = used.iter().map(|&g| &set.graphs[g as usize]).collect();
        let targets = windows
            .iter()
            .map(|w| set.sequences[w.sequence].label.map(|l| l as i64))
            .collect::<Option<Vec<i64>>>();
        Self {
            stars: StarBatch::new(&stars, extra_dim, device),
            steps: builder.build(used.len(), device),
            targets: targets
                .map(|t| Tensor::from_data(TensorData::new(t, [windows.len()]), device)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::Node;
    use crate::models::gcn_gru::config::TemporalConfig;

    fn node(object: &str, pos: [f32; 3], line: u64) -> Node {
        Node {
            object: object.into(),
            pos,
            line,
            ..Node::default()
        }
    }

    fn graph(sample: &str, frame: u64, robot: &str, nodes: Vec<Node>) -> Graph {
        Graph {
            sample: sample.into(),
            frame,
            robot: robot.into(),
            label: Some("goal".into()),
            nodes,
        }
    }

    #[test]
    fn normalized_adjacency_by_hand() {
        // Centre + two leaves at weights 1 and 3: D' = diag(5, 2, 4).
        let star = StarGraph {
            classes: vec![0, 1, 2],
            positions: vec![[0.0; 3]; 3],
            features: vec![],
            weights: vec![1.0, 3.0],
            pose: None,
        };
        let a = star.normalized_adjacency();
        let expected = [
            1.0 / 5.0,
            1.0 / (5.0f32 * 2.0).sqrt(),
            3.0 / (5.0f32 * 4.0).sqrt(),
            1.0 / (5.0f32 * 2.0).sqrt(),
            1.0 / 2.0,
            0.0,
            3.0 / (5.0f32 * 4.0).sqrt(),
            0.0,
            1.0 / 4.0,
        ];
        for (x, y) in a.iter().zip(expected) {
            assert!((x - y).abs() < 1e-6, "{a:?}");
        }
    }

    #[test]
    fn edge_weights() {
        assert_eq!(edge_weight(EdgeWeight::Distance, 1.0, 2.5), 2.5);
        assert_eq!(edge_weight(EdgeWeight::Inverse, 1.0, 2.0), 0.5);
        assert_eq!(edge_weight(EdgeWeight::Inverse, 1.0, 0.0), 10.0);
        let g = edge_weight(EdgeWeight::Gaussian, 2.0, 2.0);
        assert!((g - (-0.5f32).exp()).abs() < 1e-6);
    }

    fn config() -> Config {
        let mut c = Config::default();
        c.data.anchor = "person".into();
        c.section_mut::<TemporalConfig>().pose = false;
        c
    }

    #[test]
    fn star_graph_centre_first_and_anchor_rules() {
        let c = config();
        let objects = Vocabulary::from_names(["desk", "person"]);
        let enc = StarEncoder::new(&c, &objects, 0);
        let file = Path::new("d.csv");
        let g = graph(
            "s",
            0,
            "0",
            vec![
                node("desk", [3.0, 4.0, 0.0], 2),
                node("person", [0.0; 3], 3),
            ],
        );
        let star = enc.encode(&g, file, true).unwrap().unwrap();
        assert_eq!(star.classes, vec![1, 0]);
        assert_eq!(star.weights, vec![5.0]);
        let lonely = graph("s", 1, "0", vec![node("desk", [1.0; 3], 4)]);
        assert_eq!(enc.encode(&lonely, file, false).unwrap(), None);
        let e = enc.encode(&lonely, file, true).unwrap_err();
        assert_eq!(e.line, 4);
        assert!(e.message.contains("no `person` node"), "{e}");
    }

    #[test]
    fn frames_must_not_go_backwards() {
        let gs = vec![
            graph("s", 0, "0", vec![node("person", [0.0; 3], 2)]),
            graph("s", 5, "0", vec![node("person", [0.0; 3], 3)]),
            graph("s", 5, "1", vec![node("person", [0.0; 3], 4)]),
            graph("s", 3, "1", vec![node("person", [0.0; 3], 5)]),
        ];
        let e = check_frame_order(&gs, Path::new("d.csv")).unwrap_err();
        assert_eq!(e.line, 5);
        assert!(
            e.message
                .contains("frame 3 of sample \"s\" comes after frame 5 (line 3)"),
            "{e}"
        );
        assert!(check_frame_order(&gs[..3], Path::new("d.csv")).is_ok());
    }

    fn two_robot_set() -> (SequenceSet, Vocabulary) {
        let c = config();
        let objects = Vocabulary::from_names(["desk", "person"]);
        let enc = StarEncoder::new(&c, &objects, 0);
        let labels = Vocabulary::from_names(["goal"]);
        let mut gs = Vec::new();
        // Robot 0 sees frames 0..=4; robot 1 only frames 2 and 4.
        for f in 0..5u64 {
            gs.push(graph(
                "s",
                f,
                "0",
                vec![
                    node("person", [0.0; 3], 1 + f),
                    node("desk", [1.0, 0.0, 0.0], 1 + f),
                ],
            ));
            if f % 2 == 0 && f > 0 {
                gs.push(graph("s", f, "1", vec![node("person", [0.0; 3], 1 + f)]));
            }
        }
        let robots = robot_vocabulary(&gs, 0);
        let set = SequenceSet::build(
            &gs,
            Path::new("d.csv"),
            &SetOptions {
                encoder: &enc,
                robots: &robots,
                labels: &labels,
                labelled: true,
                strict_robots: true,
            },
        )
        .unwrap();
        (set, robots)
    }

    #[test]
    fn windows_start_once_history_is_there() {
        let (set, robots) = two_robot_set();
        assert_eq!(robots.len(), 2);
        // T = 2, stride 1: ends 2, 3, 4; every 2: ends 2 and 4; × 2 robots.
        let w = set.windows(2, 1, 2, &[0, 1]);
        let ends: Vec<(u64, usize)> = w.iter().map(|w| (w.end, w.own)).collect();
        assert_eq!(ends, vec![(2, 0), (2, 1), (4, 0), (4, 1)]);
        let only_one = set.windows(2, 1, 1, &[1]);
        let ends: Vec<(u64, usize)> = only_one.iter().map(|w| (w.end, w.own)).collect();
        assert_eq!(ends, vec![(2, 1), (3, 1), (4, 1)]);
    }

    #[test]
    fn missing_robots_and_frames_are_masked() {
        let (set, _) = two_robot_set();
        let device = Device::flex();
        let layout = StepLayout {
            steps: 3,
            robots: 2,
            pose_dim: 0,
            stride: 1,
        };
        // Window ending at frame 3 from robot 1's view: robot 1 saw frame 2 only.
        let w = Window {
            sequence: 0,
            end: 3,
            own: 1,
        };
        let batch = WindowBatch::new(&set, &[w], layout, (false, 0), &device);
        let present = batch.steps.present.into_data().try_to_vec::<f32>().unwrap();
        // steps 1, 2, 3 × slots (own = robot 1; robot 0; robot 1's fixed slot,
        // always empty since its view is the own slot)
        assert_eq!(present, vec![0.0, 1.0, 0.0, 1.0, 1.0, 0.0, 0.0, 1.0, 0.0]);
        let own = batch.steps.own.into_data().try_to_vec::<f32>().unwrap();
        assert_eq!(own, vec![0.0, 1.0]);
        let slots = batch
            .steps
            .slots
            .into_data()
            .convert::<i64>()
            .try_to_vec::<i64>()
            .unwrap();
        let missing = batch.stars.graphs as i64;
        for empty in [0, 2, 5, 6, 8] {
            assert_eq!(slots[empty], missing, "slot {empty} of {slots:?}");
        }
        assert!(
            slots
                .iter()
                .filter(|&&s| s != missing)
                .all(|&s| s < missing)
        );
        // A window reaching before the first frame: those steps are all missing.
        let early = Window {
            sequence: 0,
            end: 1,
            own: 0,
        };
        let batch = WindowBatch::new(&set, &[early], layout, (false, 0), &device);
        let present = batch.steps.present.into_data().try_to_vec::<f32>().unwrap();
        assert_eq!(
            present,
            vec![0.0; 3]
                .into_iter()
                .chain([1.0, 0.0, 0.0, 1.0, 0.0, 0.0])
                .collect::<Vec<_>>()
        );
    }
}
