//! `hoi explain`: why the model said what it said. For every graph, each object is
//! removed in turn and the probability of the predicted label is computed again;
//! the drop is that object's effect (positive: the object supported the answer).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use serde::Serialize;

use crate::config::Backend;
use crate::data::{Graph, LabelPolicy};
use crate::models::ecc::encoding::EncodedGraph;
use crate::models::ecc::predict::EccModel;
use crate::report;
use crate::report::plot::{FONT, escape};

#[derive(Debug, Clone, Serialize)]
pub struct Effect {
    /// Position of the node in its graph (row order).
    pub index: usize,
    pub object: String,
    pub pos: [f32; 3],
    /// p(label) with every node minus p(label) without this one.
    pub effect: f64,
    pub probability_without: f64,
}

#[derive(Debug, Clone, Serialize)]
pub struct Explanation {
    pub sample: String,
    pub frame: u64,
    pub robot: String,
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

#[derive(clap::Args, Debug, Clone)]
pub struct ExplainOptions {
    #[arg(long)]
    pub run: PathBuf,
    /// A canonical CSV file or a seed wide-format folder.
    #[arg(long)]
    pub input: PathBuf,
    /// One JSON object per graph instead of tables.
    #[arg(long)]
    pub json: bool,
    /// Draw the graph of this sample (its first frame / robot) as an SVG image.
    #[arg(long, value_name = "SAMPLE")]
    pub image: Option<String>,
    /// Where the image goes [default: RUN/explain/<sample>.svg].
    #[arg(long, requires = "image")]
    pub image_out: Option<PathBuf>,
    /// Which checkpoint: best, last, or a checkpoint file.
    #[arg(long, default_value = "best", value_name = "best|last|FILE")]
    pub checkpoint: String,
    #[arg(long, value_enum, default_value = "flex")]
    pub device: Backend,
}

/// Occlusion effects for each graph.
pub fn explain(
    predictor: &mut EccModel,
    graphs: &[Graph],
    file: &Path,
) -> Result<Vec<Explanation>> {
    predictor.learn_classes(graphs)?;
    let labels = predictor.checkpoint.card.labels.clone();
    let threshold = predictor.checkpoint.card.config.confidence.threshold;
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
        let probs = predictor.predict(&variants);
        let label = report::argmax(&probs[0]);
        let p = f64::from(probs[0][label]);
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
                    effect: p - without,
                    probability_without: without,
                }
            })
            .collect();
        effects.sort_by(|a, b| b.effect.total_cmp(&a.effect));
        out.push(Explanation {
            sample: g.sample.clone(),
            frame: g.frame,
            robot: g.robot.clone(),
            answer: report::answer(labels.names(), &probs[0], threshold).to_string(),
            label: labels.name(label).to_string(),
            probability: p,
            effects,
        });
    }
    Ok(out)
}

pub fn run(opts: &ExplainOptions) -> Result<()> {
    let mut predictor =
        crate::models::load(&opts.run, &opts.checkpoint, opts.device)?.into_ecc("hoi explain")?;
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
    let explanations = explain(&mut predictor, &dataset.graphs, &opts.input)?;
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
            println!(
                "{} (frame {}, robot {}): {answer}",
                e.sample, e.frame, e.robot
            );
            for f in &e.effects {
                println!(
                    "  {:<12} {:+.3}   (p without it {:.3})",
                    f.object, f.effect, f.probability_without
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
        let path = opts
            .image_out
            .clone()
            .unwrap_or_else(|| opts.run.join("explain").join(format!("{sample}.svg")));
        crate::files::write_atomic(&path, importance_svg(e).as_bytes())
            .with_context(|| format!("cannot write the image for {sample:?}"))?;
        eprintln!("wrote {}", path.display());
    }
    Ok(())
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
        .map(|f| f.effect.abs())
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
    for f in &e.effects {
        let r = 6.0 + 34.0 * (f.effect.abs() / biggest).sqrt();
        let color = if f.effect >= 0.0 {
            "rgba(214,39,40,0.55)"
        } else {
            "rgba(31,119,180,0.55)"
        };
        let (x, y) = (px(f64::from(f.pos[0])), pz(f64::from(f.pos[2])));
        let _ = writeln!(
            s,
            "<circle cx=\"{x:.1}\" cy=\"{y:.1}\" r=\"{r:.1}\" fill=\"{color}\" stroke=\"#333\"/>"
        );
        let _ = writeln!(
            s,
            "<text x=\"{x:.1}\" y=\"{:.1}\" text-anchor=\"middle\">{} {:+.3}</text>",
            y - r - 4.0,
            escape(&f.object),
            f.effect
        );
    }
    let _ = writeln!(
        s,
        "<text x=\"10\" y=\"{}\">x → (m), z ↑ (m); disc area ∝ |effect|; red supports the answer, blue opposes it</text>",
        h - 12.0
    );
    s + "</svg>\n"
}
