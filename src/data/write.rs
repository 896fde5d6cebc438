//! Graphs written as canonical CSV: what `hoi synth`, `hoi record`, the bag
//! import, the ablation and the benchmarks write.

use anyhow::Result;

use super::Graph;

/// Writes graphs as canonical CSV (used by `synth`). `frame` and `robot` are
/// written when some graph has them; `confidence`, `pose_*` / `feat_*` when some
/// node has them.
pub fn write_canonical<W: std::io::Write>(out: W, graphs: &[Graph]) -> Result<()> {
    write_rows(out, graphs, None)
}

/// As [`write_canonical`], with a `group` column: each graph's recording, as
/// `group_of` names it (augmented variants keep their source's group).
pub fn write_canonical_grouped<W: std::io::Write>(
    out: W,
    graphs: &[Graph],
    group_of: &dyn Fn(&Graph) -> String,
) -> Result<()> {
    write_rows(out, graphs, Some(group_of))
}

fn write_rows<W: std::io::Write>(
    out: W,
    graphs: &[Graph],
    group_of: Option<&dyn Fn(&Graph) -> String>,
) -> Result<()> {
    let sequence = graphs.iter().any(|g| g.frame != 0 || g.robot != "0");
    let nodes = || graphs.iter().flat_map(|g| g.nodes.iter());
    let pose_dim = nodes().map(|n| n.pose.len()).max().unwrap_or(0);
    let feat_dim = nodes().map(|n| n.feat.len()).max().unwrap_or(0);
    // Only then: a file without scores stays byte for byte what it was.
    let confidence = nodes().any(|n| n.confidence.is_some());
    let mut header: Vec<String> = ["sample", "label"].map(String::from).to_vec();
    if group_of.is_some() {
        header.push("group".to_string());
    }
    if sequence {
        header.extend(["frame".to_string(), "robot".to_string()]);
    }
    header.extend(["object", "x", "y", "z"].map(String::from));
    if confidence {
        header.push("confidence".to_string());
    }
    header.extend((0..pose_dim).map(|k| format!("pose_{k}")));
    header.extend((0..feat_dim).map(|k| format!("feat_{k}")));
    let mut w = csv::Writer::from_writer(out);
    w.write_record(&header)?;
    let mut record: Vec<String> = Vec::with_capacity(header.len());
    let pad = |record: &mut Vec<String>, values: &[f32], dim: usize| {
        for k in 0..dim {
            record.push(values.get(k).map_or(String::new(), |v| format!("{v:.4}")));
        }
    };
    for g in graphs {
        for n in &g.nodes {
            record.clear();
            record.push(g.sample.clone());
            record.push(g.label.clone().unwrap_or_default());
            if let Some(group_of) = group_of {
                record.push(group_of(g));
            }
            if sequence {
                record.push(g.frame.to_string());
                record.push(g.robot.clone());
            }
            record.push(n.object.clone());
            record.extend(n.pos.iter().map(|v| format!("{v:.4}")));
            if confidence {
                record.push(n.confidence.map_or(String::new(), |c| format!("{c:.3}")));
            }
            pad(&mut record, &n.pose, pose_dim);
            pad(&mut record, &n.feat, feat_dim);
            w.write_record(&record)?;
        }
    }
    w.flush()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::LabelPolicy;
    use crate::data::canonical::tests::read;

    #[test]
    fn writes_what_it_reads() {
        let d = read(
            "sample,label,frame,robot,object,x,y,z,pose_0\ns,a,3,r1,person,0,0,1,0.5\ns,a,3,r1,desk,1,0,1,\n",
            LabelPolicy::Required,
        )
        .unwrap();
        let mut bytes = Vec::new();
        write_canonical(&mut bytes, &d.graphs).unwrap();
        let back = read(std::str::from_utf8(&bytes).unwrap(), LabelPolicy::Required).unwrap();
        assert_eq!(back.graphs, d.graphs);
    }

    #[test]
    fn confidence_is_written_only_when_a_node_has_one() {
        let text = "sample,label,object,x,y,z,confidence\ns,a,face,0,0,1,\ns,a,nose,0,0,1,0.9\n";
        let d = read(text, LabelPolicy::Required).unwrap();
        let mut bytes = Vec::new();
        write_canonical(&mut bytes, &d.graphs).unwrap();
        let written = String::from_utf8(bytes).unwrap();
        assert!(
            written.starts_with("sample,label,object,x,y,z,confidence\n"),
            "{written}"
        );
        assert!(
            written.contains("s,a,nose,0.0000,0.0000,1.0000,0.900\n"),
            "{written}"
        );
        let back = read(&written, LabelPolicy::Required).unwrap();
        assert_eq!(back.graphs, d.graphs);
        let mut plain = d.graphs.clone();
        plain[0].nodes.iter_mut().for_each(|n| n.confidence = None);
        let mut bytes = Vec::new();
        write_canonical(&mut bytes, &plain).unwrap();
        assert!(!String::from_utf8(bytes).unwrap().contains("confidence"));
    }
}
