//! `hoi explain`: why the model said what it said. For every graph, each object is
//! removed in turn and the predicted label's log-odds, ln p / (1 − p), computed
//! again; the drop is that object's effect (positive: the object supported the
//! answer). Log-odds, not probability: at p = 0.9999 an object that moves the
//! answer a hundredfold moves p by 0.0099 and a confident model's every effect
//! would print +0.000. They come from the logits, so they never saturate.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use serde::Serialize;

use crate::config::Backend;
use crate::data::{Graph, LabelPolicy};
use crate::models::scene::encoding::EncodedGraph;
use crate::models::scene::model::GraphModel;
use crate::report;
use crate::report::plot::{FONT, escape};

#[derive(Debug, Clone, Serialize)]
pub struct Effect {
    /// Position of the node in its graph (row order).
    pub index: usize,
    pub object: String,
    pub pos: [f32; 3],
    /// The label's log-odds with every node minus its log-odds without this one.
    pub log_odds: f64,
    /// p(label) with every node minus p(label) without this one.
    pub effect: f64,
    pub probability_without: f64,
}

#[derive(Debug, Clone, Serialize)]
pub struct Explanation {
    pub sample: String,
    /// The graph's frame and robot; `None` (and left out of the JSON) where
    /// the data has no such column.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub frame: Option<u64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub robot: Option<String>,
    /// What `hoi infer` answers: `label`, or `unknown` when its probability is
    /// below the run's `confidence.threshold`.
    pub answer: String,
    /// The top class, whose probability the effects explain (also under an
    /// `unknown` answer: what the model leaned to, and why).
    pub label: String,
    pub probability: f64,
    /// Largest effect first.
    pub effects: Vec<Effect>,
}

/// What `hoi explain` runs with: its flags as plain values (`cli/explain.rs`).
#[derive(Debug, Clone)]
pub struct ExplainOptions {
    pub run: PathBuf,
    /// A canonical CSV file or a seed wide-format folder.
    pub input: PathBuf,
    /// One JSON object per graph instead of tables.
    pub json: bool,
    /// Draw the graph of this sample (its first frame / robot) as an SVG image.
    pub image: Option<String>,
    /// Where the image goes [default: RUN/explain/<sample>.svg].
    pub image_out: Option<PathBuf>,
    /// Which checkpoint: best, last, or a checkpoint file.
    pub checkpoint: String,
    pub device: Backend,
}

/// Occlusion effects for each graph.
pub fn explain(
    predictor: &mut GraphModel,
    graphs: &[Graph],
    file: &Path,
) -> Result<Vec<Explanation>> {
    predictor.learn_classes(graphs)?;
    let labels = predictor.checkpoint.card.labels.clone();
    let threshold = predictor.checkpoint.card.config.confidence.threshold;
    let temperature = predictor.checkpoint.card.temperature;
    let mut out = Vec::with_capacity(graphs.len());
    for g in graphs {
        let full = predictor.encoder().encode_unlabelled(g, file)?;
        // The full graph and every graph with one node removed, in one call.
        let mut variants = vec![full.clone()];
        for k in 0..full.classes.len() {
            let mut v: EncodedGraph = full.clone();
            v.classes.remove(k);
            v.pos.remove(k);
            variants.push(v);
        }
        let logits = predictor.logits(&variants);
        let probs = predictor.checkpoint.card.probabilities(&logits);
        let label = report::argmax(&probs[0]);
        let p = f64::from(probs[0][label]);
        let odds = report::log_odds(&logits[0], label, temperature);
        let mut effects: Vec<Effect> = g
            .nodes
            .iter()
            .enumerate()
            .map(|(k, n)| {
                let without = f64::from(probs[k + 1][label]);
                Effect {
                    index: k,
                    object: n.object.clone(),
                    pos: n.pos,
                    log_odds: odds - report::log_odds(&logits[k + 1], label, temperature),
                    effect: p - without,
                    probability_without: without,
                }
            })
            .collect();
        effects.sort_by(|a, b| b.log_odds.total_cmp(&a.log_odds));
        out.push(Explanation {
            sample: g.sample.clone(),
            frame: Some(g.frame),
            robot: Some(g.robot.clone()),
            answer: report::answer(labels.names(), &probs[0], threshold).to_string(),
            label: labels.name(label).to_string(),
            probability: p,
            effects,
        });
    }
    Ok(out)
}

pub fn run(opts: &ExplainOptions) -> Result<()> {
    let mut predictor = crate::models::load(&opts.run, &opts.checkpoint, opts.device)?
        .into_graphs("hoi explain")?;
    let dataset = predictor
        .checkpoint
        .card
        .config
        .load_data(&opts.input, LabelPolicy::Optional)?;
    // Checked before any work or output: a typo in the sample is not worth a
    // screenful of explanations followed by an error.
    if let Some(sample) = &opts.image
        && !dataset.graphs.iter().any(|g| &g.sample == sample)
    {
        bail!(
            "--image {sample:?}: no graph of that sample in {}",
            opts.input.display()
        );
    }
    let image_path = opts.image.as_ref().map(|sample| {
        opts.image_out
            .clone()
            .unwrap_or_else(|| opts.run.join("explain").join(format!("{sample}.svg")))
    });
    if let Some(path) = &image_path {
        crate::files::check_replaceable(path)?;
    }
    let mut explanations = explain(&mut predictor, &dataset.graphs, &opts.input)?;
    // What the data does not have is left out: a file without frame / robot
    // columns has no frame 0 or robot "0" to speak of.
    for e in &mut explanations {
        if !dataset.has_frame {
            e.frame = None;
        }
        if !dataset.has_robot {
            e.robot = None;
        }
    }
    let subject = |e: &Explanation| {
        let parts: Vec<String> = [
            e.frame.map(|f| format!("frame {f}")),
            e.robot.as_ref().map(|r| format!("robot {r}")),
        ]
        .into_iter()
        .flatten()
        .collect();
        if parts.is_empty() {
            e.sample.clone()
        } else {
            format!("{} ({})", e.sample, parts.join(", "))
        }
    };
    for e in &explanations {
        if opts.json {
            println!("{}", serde_json::to_string(e)?);
        } else {
            let answer = if e.answer == e.label {
                format!("{} p = {:.3}", e.label, e.probability)
            } else {
                format!(
                    "{} (top: {} p = {:.3}, below confidence.threshold; its effects follow)",
                    e.answer, e.label, e.probability
                )
            };
            println!("{}: {answer}", subject(e));
            for f in &e.effects {
                println!(
                    "  {:<12} {} log-odds   (p without it {:.3}, {} in p)",
                    f.object,
                    signed(f.log_odds, 2),
                    f.probability_without,
                    signed(f.effect, 3)
                );
            }
        }
    }
    if let Some(sample) = &opts.image {
        let Some(e) = explanations.iter().find(|e| &e.sample == sample) else {
            bail!(
                "--image {sample:?}: no graph of that sample in {}",
                opts.input.display()
            );
        };
        let path = image_path.clone().expect("an image path with --image");
        crate::files::write_atomic(&path, importance_svg(e).as_bytes())
            .with_context(|| format!("cannot write the image for {sample:?}"))?;
        eprintln!("wrote {}", path.display());
    }
    Ok(())
}

/// `x` with its sign and `decimals` places, `+0.00` for anything that rounds
/// to zero (never `-0.00`).
pub fn signed(x: f64, decimals: usize) -> String {
    let text = format!("{x:+.decimals$}");
    if text[1..].bytes().all(|b| b == b'0' || b == b'.') {
        format!("{:+.decimals$}", 0.0)
    } else {
        text
    }
}

/// The objects seen from above (x right, z away from the camera, up the page),
/// each a disc whose area follows its effect: red supported the answer, blue
/// spoke against it.
pub fn importance_svg(e: &Explanation) -> String {
    let (w, h, m) = (520.0, 520.0, 60.0);
    let xs = e.effects.iter().map(|f| f64::from(f.pos[0]));
    let zs = e.effects.iter().map(|f| f64::from(f.pos[2]));
    let (x0, x1) = (
        xs.clone().fold(f64::MAX, f64::min),
        xs.fold(f64::MIN, f64::max),
    );
    let (z0, z1) = (
        zs.clone().fold(f64::MAX, f64::min),
        zs.fold(f64::MIN, f64::max),
    );
    let span = (x1 - x0).max(z1 - z0).max(0.2);
    let px = |x: f64| m + (x - x0) / span * (w - 2.0 * m);
    let pz = |z: f64| h - m - 20.0 - (z - z0) / span * (h - 2.0 * m - 20.0);
    let biggest = e
        .effects
        .iter()
        .map(|f| f.log_odds.abs())
        .fold(1e-9, f64::max);
    let mut s = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{h}\" {FONT} font-size=\"13\">\n<rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n"
    );
    let _ = writeln!(
        s,
        "<text x=\"10\" y=\"22\" font-size=\"15\" font-weight=\"bold\">{}: {} (p = {:.3}), seen from above</text>",
        escape(&e.sample),
        escape(&e.label),
        e.probability
    );
    // Labels placed so far (centre x, baseline y, half width): a label that
    // would overlap one moves up a line, so close objects stay readable.
    let mut placed: Vec<(f64, f64, f64)> = Vec::new();
    for f in &e.effects {
        let r = 6.0 + 34.0 * (f.log_odds.abs() / biggest).sqrt();
        let color = if f.log_odds >= 0.0 {
            "rgba(214,39,40,0.55)"
        } else {
            "rgba(31,119,180,0.55)"
        };
        let (x, y) = (px(f64::from(f.pos[0])), pz(f64::from(f.pos[2])));
        let _ = writeln!(
            s,
            "<circle cx=\"{x:.1}\" cy=\"{y:.1}\" r=\"{r:.1}\" fill=\"{color}\" stroke=\"#333\"/>"
        );
        let label = format!("{} {}", f.object, signed(f.log_odds, 2));
        let half = 3.6 * label.chars().count() as f64;
        let mut ly = y - r - 4.0;
        while placed
            .iter()
            .any(|&(px, py, ph)| (px - x).abs() < ph + half && (py - ly).abs() < 15.0)
        {
            ly -= 15.0;
        }
        placed.push((x, ly, half));
        let _ = writeln!(
            s,
            "<text x=\"{x:.1}\" y=\"{ly:.1}\" text-anchor=\"middle\">{}</text>",
            escape(&label)
        );
    }
    let _ = writeln!(
        s,
        "<text x=\"10\" y=\"{}\">x → (m), z ↑ (m); disc area ∝ |effect on the log-odds|; red supports the answer, blue opposes it</text>",
        h - 12.0
    );
    s + "</svg>\n"
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two objects on top of each other: their labels are a line apart,
    /// not drawn over each other.
    #[test]
    fn labels_of_objects_close_together_do_not_overlap() {
        let effect = |object: &str, pos: [f32; 3], log_odds: f64| Effect {
            index: 0,
            object: object.into(),
            pos,
            log_odds,
            effect: 0.0,
            probability_without: 0.5,
        };
        let e = Explanation {
            sample: "s".into(),
            frame: None,
            robot: None,
            answer: "eating".into(),
            label: "eating".into(),
            probability: 0.9,
            effects: vec![
                effect("cup", [0.1, 0.0, 1.0], 1.0),
                effect("plate", [0.1, 0.0, 1.0], 1.0),
            ],
        };
        let svg = importance_svg(&e);
        let ys: Vec<f64> = svg
            .lines()
            .filter(|l| l.contains("<text") && (l.contains(">cup ") || l.contains(">plate ")))
            .map(|l| {
                let y = l.split("y=\"").nth(1).unwrap();
                y[..y.find('"').unwrap()].parse().unwrap()
            })
            .collect();
        assert_eq!(ys.len(), 2, "{svg}");
        assert!((ys[0] - ys[1]).abs() >= 15.0, "{ys:?}");
    }
}
