//! Graphs from a stream of canonical rows, each given as soon as it is
//! complete ([`GraphStream`]): how `hoi infer` reads, a file or a live
//! source on stdin (whose silences `live.rs` turns into graph ends).

use std::io::Read;
use std::path::Path;

use super::error::{DataError, err};
use super::{CanonicalReader, Graph, Item, Limits};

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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::LabelPolicy;
    use crate::data::canonical::tests::read;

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
}
