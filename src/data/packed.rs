//! A training set held compactly ([`Packed`]): what `hoi train` reads its
//! millions of graphs into.
//!
//! A [`Node`] is 104 B and its object name another allocation (32 B); 20
//! million of them (4 million `synth homecare` graphs) are 2.8 GB before a
//! graph is encoded, and each [`Graph`] adds three strings. A
//! [`PackedNode`] is 40 B: its object is an index into the set's table of
//! names, its pose and feature vectors sit behind one pointer where the row
//! has them; a graph's robot and label are indices too, and its sample an
//! index into one buffer of the samples' names. Nodes are kept in the order
//! read, in chunks that go back to the system whole once every node in them
//! is unpacked ([`Nodes`]), each graph's nodes chained through them. Each
//! graph becomes a [`Graph`] again once, when it is encoded
//! ([`Packed::take_graph`]), so that encoding, fingerprints and error
//! messages read what they read of a [`Dataset`]; what is left of it (its
//! sample and label) is what a split needs.

use std::io::Read;
use std::path::Path;

use anyhow::Result;

use super::camera::Camera;
use super::canonical::{Gathered, RowRef, gather};
use super::fasthash::FastMap;
use super::{DataError, Dataset, Graph, LabelPolicy, Limits, Names, Node};

/// A [`Node`] whose object is an index into [`Packed`]'s names, and the
/// link to the next node of its graph.
#[derive(Debug)]
struct PackedNode {
    pos: [f32; 3],
    object: u32,
    line: u64,
    /// The `confidence` column, NaN where the row gives none (a confidence
    /// is a number in [0, 1]): 4 B where an `Option` takes 8.
    confidence: f32,
    /// The graph's next node ([`NONE`]: the last).
    next: u32,
    /// The `pose_*` and `feat_*` vectors, where the row has either.
    vectors: Option<Box<Vectors>>,
}

/// No node: the end of a graph's chain.
const NONE: u32 = u32::MAX;

#[derive(Debug, Clone)]
struct Vectors {
    pose: Vec<f32>,
    feat: Vec<f32>,
}

/// A graph's pose and feature vectors, boxed where it has either.
fn vectors(pose: Vec<f32>, feat: Vec<f32>) -> Option<Box<Vectors>> {
    (!pose.is_empty() || !feat.is_empty()).then(|| Box::new(Vectors { pose, feat }))
}

/// Nodes in the order read, in chunks of [`CHUNK`]. A chunk (40 MB) is
/// above the size from which glibc's allocator maps an allocation on its own
/// (32 MB at most), so a chunk whose nodes are all unpacked goes back to the
/// system whole: the encoded graphs that grow meanwhile do not settle among
/// millions of freed small blocks (a vector of nodes a graph left 600 MB of
/// such holes resident at 4 million graphs).
#[derive(Debug, Default)]
struct Nodes {
    chunks: Vec<Vec<PackedNode>>,
    /// How many nodes of each chunk are not unpacked yet.
    left: Vec<usize>,
    len: usize,
}

const CHUNK: usize = 1 << 20;

impl Nodes {
    /// Appends `node`; returns its index.
    fn push(&mut self, node: PackedNode) -> u32 {
        if self.len.is_multiple_of(CHUNK) {
            self.chunks.push(Vec::with_capacity(CHUNK));
            self.left.push(0);
        }
        let id = u32::try_from(self.len).expect("fewer than 2^32 nodes (160 GB of them)");
        self.chunks.last_mut().expect("a chunk").push(node);
        *self.left.last_mut().expect("a chunk") += 1;
        self.len += 1;
        id
    }

    fn get(&self, id: u32) -> &PackedNode {
        let id = id as usize;
        &self.chunks[id / CHUNK][id % CHUNK]
    }

    fn get_mut(&mut self, id: u32) -> &mut PackedNode {
        let id = id as usize;
        &mut self.chunks[id / CHUNK][id % CHUNK]
    }

    /// Node `id` unpacked (its vectors moved out): its chunk goes once it
    /// was the chunk's last.
    fn take(&mut self, id: u32, objects: &Interned) -> (Node, u32) {
        let n = self.get_mut(id);
        let next = n.next;
        let vectors = n.vectors.take().map(|v| *v);
        let node = n.unpack(vectors, objects);
        let chunk = id as usize / CHUNK;
        self.left[chunk] -= 1;
        if self.left[chunk] == 0 {
            self.chunks[chunk] = Vec::new();
        }
        (node, next)
    }
}

impl PackedNode {
    fn unpack(&self, vectors: Option<Vectors>, objects: &Interned) -> Node {
        let (pose, feat) = vectors.map_or_else(Default::default, |v| (v.pose, v.feat));
        Node {
            object: objects.name(self.object).to_string(),
            pos: self.pos,
            line: self.line,
            pose,
            feat,
            confidence: (!self.confidence.is_nan()).then_some(self.confidence),
        }
    }
}

/// A [`Graph`] whose sample, robot, label and nodes' objects are indices
/// into [`Packed`]'s names, and whose nodes are a chain in [`Nodes`].
#[derive(Debug)]
struct PackedGraph {
    frame: u64,
    sample: u32,
    robot: u32,
    label: Option<u32>,
    /// The first and last node ([`NONE`]: none yet, or all unpacked).
    first: u32,
    last: u32,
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
    nodes: Nodes,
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
        let mut nodes = Vec::new();
        let g = &mut self.graphs[i];
        g.last = NONE;
        let mut id = std::mem::replace(&mut g.first, NONE);
        while id != NONE {
            let (node, next) = self.nodes.take(id, &self.objects);
            nodes.push(node);
            id = next;
        }
        self.graph(i, nodes)
    }

    /// Graph `i` with `nodes`.
    fn graph(&self, i: usize, nodes: Vec<Node>) -> Graph {
        let g = &self.graphs[i];
        Graph {
            sample: self.sample(i).to_string(),
            frame: g.frame,
            robot: self.robots.name(g.robot).to_string(),
            label: self.label(i).map(str::to_string),
            nodes,
        }
    }

    /// The nodes of graph `i`, in order.
    fn nodes_of(&self, i: usize) -> impl Iterator<Item = &PackedNode> {
        let first = self.graphs[i].first;
        std::iter::successors((first != NONE).then(|| self.nodes.get(first)), |n| {
            (n.next != NONE).then(|| self.nodes.get(n.next))
        })
    }

    /// [`super::room::check`] of every graph: the first node beyond `max`.
    pub fn check_room(&self, max: f32, file: &Path) -> Result<(), DataError> {
        let beyond = |n: &PackedNode| n.pos.iter().any(|v| v.abs() > max);
        match (0..self.len()).find(|&i| self.nodes_of(i).any(beyond)) {
            Some(i) => {
                let nodes = (self.nodes_of(i))
                    .map(|n| n.unpack(n.vectors.as_deref().cloned(), &self.objects))
                    .collect();
                super::room::check(&self.graph(i, nodes), max, file)
            }
            None => Ok(()),
        }
    }

    /// `node` as the last of graph `i`.
    fn add_node(&mut self, i: usize, node: PackedNode) {
        let id = self.nodes.push(node);
        let g = &mut self.graphs[i];
        let last = std::mem::replace(&mut g.last, id);
        if g.first == NONE {
            g.first = id;
        } else {
            self.nodes.get_mut(last).next = id;
        }
    }
}

impl From<Dataset> for Packed {
    /// A dataset read another way (a wide folder), packed.
    fn from(mut data: Dataset) -> Self {
        let mut packed = Self::default();
        let mut samples = Interned::default();
        for g in std::mem::take(&mut data.graphs) {
            let i = packed.graphs.len();
            packed.graphs.push(PackedGraph {
                frame: g.frame,
                sample: samples.id(&g.sample),
                robot: packed.robots.id(&g.robot),
                label: g.label.map(|l| packed.labels.id(&l)),
                first: NONE,
                last: NONE,
            });
            for n in g.nodes {
                let node = PackedNode {
                    pos: n.pos,
                    object: packed.objects.id(&n.object),
                    line: n.line,
                    confidence: n.confidence.unwrap_or(f32::NAN),
                    next: NONE,
                    vectors: vectors(n.pose, n.feat),
                };
                packed.add_node(i, node);
            }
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
        self.nodes_of(i).next().map_or(0, |n| n.line)
    }

    fn start(&mut self, row: &RowRef<'_>, sample: usize) {
        if sample == self.samples.len() {
            self.samples.push(row.sample);
        }
        let g = PackedGraph {
            frame: row.frame,
            sample: u32::try_from(sample).expect("fewer than 2^32 samples"),
            robot: self.robots.id(row.robot),
            label: row.label.map(|l| self.labels.id(l)),
            first: NONE,
            last: NONE,
        };
        self.graphs.push(g);
    }

    fn push(&mut self, i: usize, row: RowRef<'_>) {
        let node = PackedNode {
            pos: row.pos,
            object: self.objects.id(row.object),
            line: row.line,
            confidence: row.confidence.unwrap_or(f32::NAN),
            next: NONE,
            vectors: vectors(row.pose, row.feat),
        };
        self.add_node(i, node);
    }

    /// Nothing to give back: nodes sit in shared chunks.
    fn shrink(&mut self, _: usize) {}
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

    /// A chunk goes back as soon as its last node is unpacked, whatever the
    /// order; the others stay.
    #[test]
    fn a_chunk_goes_once_its_nodes_are_unpacked() {
        let mut nodes = Nodes::default();
        let mut objects = Interned::default();
        let object = objects.id("cup");
        for line in 0..CHUNK as u64 + 1 {
            nodes.push(PackedNode {
                pos: [0.0; 3],
                object,
                line,
                confidence: f32::NAN,
                next: NONE,
                vectors: None,
            });
        }
        assert_eq!(nodes.chunks.len(), 2);
        for id in (0..CHUNK as u32).rev() {
            assert_eq!(nodes.chunks[0].capacity(), CHUNK);
            let (node, _) = nodes.take(id, &objects);
            assert_eq!((node.line, node.confidence), (u64::from(id), None));
        }
        assert_eq!(nodes.chunks[0].capacity(), 0);
        assert_eq!(nodes.get(CHUNK as u32).line, CHUNK as u64);
    }

    #[test]
    fn a_packed_node_is_a_third_of_a_node() {
        assert_eq!(std::mem::size_of::<PackedNode>(), 40);
        assert_eq!(std::mem::size_of::<PackedGraph>(), 32);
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
