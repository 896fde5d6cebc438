//! A training set held compactly ([`Packed`]): what `hoi train` reads its
//! millions of graphs into.
//!
//! A [`Node`] is 104 B and its object name another allocation (32 B); 20
//! million of them (4 million `synth homecare` graphs) are 2.8 GB before a
//! graph is encoded, and each [`Graph`] adds three strings. A
//! [`PackedNode`] is 32 B: its object is an index into the set's table of
//! names, its pose and feature vectors sit behind one pointer where the row
//! has them; a graph's robot and label are indices too, and its sample an
//! index into one buffer of the samples' names. Each graph becomes a
//! [`Graph`] again once, when it is encoded ([`Packed::take_graph`]), so that
//! encoding, fingerprints and error messages read what they read of a
//! [`Dataset`]; what is left of it (its sample and label) is what a split
//! needs.

use std::io::Read;
use std::path::Path;

use anyhow::Result;

use super::camera::Camera;
use super::canonical::{Gathered, RowRef, gather};
use super::fasthash::FastMap;
use super::{DataError, Dataset, Graph, LabelPolicy, Limits, Names, Node};

/// A [`Node`] whose object is an index into [`Packed`]'s names.
#[derive(Debug)]
struct PackedNode {
    pos: [f32; 3],
    object: u32,
    line: u64,
    /// The `confidence` column, NaN where the row gives none (a confidence
    /// is a number in [0, 1]): 4 B where an `Option` takes 8.
    confidence: f32,
    /// The `pose_*` and `feat_*` vectors, where the row has either.
    vectors: Option<Box<Vectors>>,
}

#[derive(Debug)]
struct Vectors {
    pose: Vec<f32>,
    feat: Vec<f32>,
}

/// A [`Graph`] whose sample, robot, label and nodes' objects are indices
/// into [`Packed`]'s names.
#[derive(Debug)]
struct PackedGraph {
    sample: u32,
    frame: u64,
    robot: u32,
    label: Option<u32>,
    nodes: Vec<PackedNode>,
}

/// Names, each held once and known by its index.
#[derive(Debug, Default)]
struct Interned {
    names: Vec<Box<str>>,
    ids: FastMap<Box<str>, u32>,
}

impl Interned {
    fn id(&mut self, name: &str) -> u32 {
        if let Some(&id) = self.ids.get(name) {
            return id;
        }
        let id = u32::try_from(self.names.len()).expect("fewer than 2^32 distinct names");
        self.names.push(name.into());
        self.ids.insert(name.into(), id);
        id
    }

    fn name(&self, id: u32) -> &str {
        &self.names[id as usize]
    }
}

/// A loaded dataset as [`Dataset`], its graphs packed.
#[derive(Debug, Default)]
pub struct Packed {
    graphs: Vec<PackedGraph>,
    /// The samples' names, in order of first appearance.
    samples: Names,
    objects: Interned,
    robots: Interned,
    labels: Interned,
    /// What the input said besides its graphs: a [`Dataset`] without graphs.
    pub rest: Dataset,
}

impl Packed {
    /// Reads a canonical CSV, as [`super::read_canonical`] does.
    pub(super) fn read(
        input: impl Read,
        path: &Path,
        labels: LabelPolicy,
        camera: Option<&Camera>,
        limits: Limits,
    ) -> Result<Self> {
        let (mut packed, rest) = gather(input, path, labels, camera, limits, Self::default())?;
        packed.rest = rest;
        Ok(packed)
    }

    pub fn len(&self) -> usize {
        self.graphs.len()
    }

    pub fn is_empty(&self) -> bool {
        self.graphs.is_empty()
    }

    /// The objects of the nodes, each name once.
    pub fn objects(&self) -> impl Iterator<Item = &str> {
        self.objects.names.iter().map(|n| &**n)
    }

    /// The labels of the graphs, each once.
    pub fn labels(&self) -> impl Iterator<Item = &str> {
        self.labels.names.iter().map(|n| &**n)
    }

    pub fn sample(&self, i: usize) -> &str {
        self.samples.get(self.graphs[i].sample as usize)
    }

    /// The number of graph `i`'s sample, in order of first appearance.
    pub fn sample_number(&self, i: usize) -> usize {
        self.graphs[i].sample as usize
    }

    /// How many samples the graphs have.
    pub fn samples(&self) -> usize {
        self.samples.len()
    }

    pub fn label(&self, i: usize) -> Option<&str> {
        self.graphs[i].label.map(|l| self.labels.name(l))
    }

    /// Graph `i`, its nodes moved out of the set: its sample and label stay.
    pub fn take_graph(&mut self, i: usize) -> Graph {
        let nodes = std::mem::take(&mut self.graphs[i].nodes);
        self.unpack(i, nodes)
    }

    fn unpack(&self, i: usize, nodes: Vec<PackedNode>) -> Graph {
        let g = &self.graphs[i];
        Graph {
            sample: self.sample(i).to_string(),
            frame: g.frame,
            robot: self.robots.name(g.robot).to_string(),
            label: self.label(i).map(str::to_string),
            nodes: nodes
                .into_iter()
                .map(|n| {
                    let (pose, feat) = n
                        .vectors
                        .map_or_else(Default::default, |v| (v.pose, v.feat));
                    Node {
                        object: self.objects.name(n.object).to_string(),
                        pos: n.pos,
                        line: n.line,
                        pose,
                        feat,
                        confidence: (!n.confidence.is_nan()).then_some(n.confidence),
                    }
                })
                .collect(),
        }
    }

    /// [`super::room::check`] of every graph: the first node beyond `max`.
    pub fn check_room(&self, max: f32, file: &Path) -> Result<(), DataError> {
        let beyond = |n: &PackedNode| n.pos.iter().any(|v| v.abs() > max);
        match self.graphs.iter().position(|g| g.nodes.iter().any(beyond)) {
            Some(i) => {
                let nodes = self.graphs[i].nodes.iter().map(PackedNode::copy).collect();
                super::room::check(&self.unpack(i, nodes), max, file)
            }
            None => Ok(()),
        }
    }
}

impl PackedNode {
    fn copy(&self) -> Self {
        Self {
            vectors: self.vectors.as_ref().map(|v| {
                Box::new(Vectors {
                    pose: v.pose.clone(),
                    feat: v.feat.clone(),
                })
            }),
            ..*self
        }
    }
}

/// A graph's pose and feature vectors, boxed where it has either.
fn vectors(pose: Vec<f32>, feat: Vec<f32>) -> Option<Box<Vectors>> {
    (!pose.is_empty() || !feat.is_empty()).then(|| Box::new(Vectors { pose, feat }))
}

impl From<Dataset> for Packed {
    /// A dataset read another way (a wide folder), packed.
    fn from(mut data: Dataset) -> Self {
        let mut packed = Self::default();
        let mut samples = Interned::default();
        for g in std::mem::take(&mut data.graphs) {
            let nodes = (g.nodes.into_iter())
                .map(|n| PackedNode {
                    pos: n.pos,
                    object: packed.objects.id(&n.object),
                    line: n.line,
                    confidence: n.confidence.unwrap_or(f32::NAN),
                    vectors: vectors(n.pose, n.feat),
                })
                .collect();
            packed.graphs.push(PackedGraph {
                sample: samples.id(&g.sample),
                frame: g.frame,
                robot: packed.robots.id(&g.robot),
                label: g.label.map(|l| packed.labels.id(&l)),
                nodes,
            });
        }
        packed.samples = samples.names.iter().map(|n| &**n).collect();
        packed.rest = data;
        packed
    }
}

impl Gathered for Packed {
    fn count(&self) -> usize {
        self.graphs.len()
    }

    fn is(&self, i: usize, sample: &str, frame: u64, robot: &str) -> bool {
        let g = &self.graphs[i];
        g.frame == frame
            && self.samples.get(g.sample as usize) == sample
            && self.robots.name(g.robot) == robot
    }

    fn sample(&self, i: usize) -> &str {
        Packed::sample(self, i)
    }

    fn label(&self, i: usize) -> Option<&str> {
        Packed::label(self, i)
    }

    fn line(&self, i: usize) -> u64 {
        self.graphs[i].nodes.first().map_or(0, |n| n.line)
    }

    fn start(&mut self, row: &RowRef<'_>, sample: usize) {
        if sample == self.samples.len() {
            self.samples.push(row.sample);
        }
        let g = PackedGraph {
            sample: u32::try_from(sample).expect("fewer than 2^32 samples"),
            frame: row.frame,
            robot: self.robots.id(row.robot),
            label: row.label.map(|l| self.labels.id(l)),
            nodes: Vec::new(),
        };
        self.graphs.push(g);
    }

    fn push(&mut self, i: usize, row: RowRef<'_>) {
        let node = PackedNode {
            pos: row.pos,
            object: self.objects.id(row.object),
            line: row.line,
            confidence: row.confidence.unwrap_or(f32::NAN),
            vectors: vectors(row.pose, row.feat),
        };
        self.graphs[i].nodes.push(node);
    }

    fn shrink(&mut self, i: usize) {
        self.graphs[i].nodes.shrink_to_fit();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A packed set unpacks to the graphs a [`Dataset`] reads, in any row
    /// order, vectors and confidences included.
    #[test]
    fn packed_graphs_are_the_datasets() {
        let text = "sample,label,frame,robot,object,x,y,z,confidence,pose_0,pose_1,feat_0\n\
                    s,eat,0,r1,face,0,0,1,0.9,0.5,0.25,\n\
                    t,read,0,r2,book,1,0,1,,,,3\n\
                    s,eat,0,r1,cup,0.5,0,1,,,,\n\
                    s,eat,1,r1,face,0,0,1,0.8,,,\n";
        let read = |labels| {
            let dataset = super::super::read_canonical(
                text.as_bytes(),
                Path::new("d.csv"),
                labels,
                None,
                Limits::default(),
            )
            .unwrap();
            let mut packed = Packed::read(
                text.as_bytes(),
                Path::new("d.csv"),
                labels,
                None,
                Limits::default(),
            )
            .unwrap();
            assert_eq!(packed.len(), dataset.graphs.len());
            let mut objects: Vec<&str> = packed.objects().collect();
            objects.sort_unstable();
            assert_eq!(objects, ["book", "cup", "face"]);
            assert_eq!(packed.labels().collect::<Vec<_>>(), ["eat", "read"]);
            for (i, g) in dataset.graphs.iter().enumerate() {
                assert_eq!(&packed.take_graph(i), g);
                assert_eq!(
                    (packed.sample(i), packed.label(i)),
                    (&*g.sample, g.label.as_deref())
                );
            }
            let numbers = |p: &Packed| (0..p.len()).map(|i| p.sample_number(i)).collect::<Vec<_>>();
            assert_eq!((numbers(&packed), packed.samples()), (vec![0, 1, 0], 2));
            assert_eq!(packed.rest.pose_dim, 2);
            assert!(packed.rest.has_robot);
            let mut wide = Packed::from(dataset.clone());
            assert_eq!((numbers(&wide), wide.samples()), (vec![0, 1, 0], 2));
            for (i, g) in dataset.graphs.iter().enumerate() {
                assert_eq!(&wide.take_graph(i), g);
            }
        };
        read(LabelPolicy::Required);
        read(LabelPolicy::Optional);
    }

    #[test]
    fn a_packed_node_is_a_third_of_a_node() {
        assert_eq!(std::mem::size_of::<PackedNode>(), 32);
        assert_eq!(std::mem::size_of::<PackedGraph>(), 48);
    }

    #[test]
    fn a_position_beyond_the_room_is_the_datasets_error() {
        let text = "sample,label,object,x,y,z\ns,eat,face,0,0,1\nt,eat,cup,0,5e9,1\n";
        let packed = Packed::read(
            text.as_bytes(),
            Path::new("d.csv"),
            LabelPolicy::Required,
            None,
            Limits::default(),
        )
        .unwrap();
        let e = packed.check_room(1000.0, Path::new("d.csv")).unwrap_err();
        assert_eq!(e.line, 3);
        assert!(e.message.starts_with("y of \"cup\" (sample \"t\")"), "{e}");
    }
}
