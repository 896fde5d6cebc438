//! `hoi infer`: one line per graph with the predicted label and every class
//! probability. From a file, graphs are grouped by (sample, frame, robot) and
//! predicted in batches; from standard input, rows are read as they arrive and a
//! graph is answered as soon as it is complete, that is when the first row of the
//! next graph (or the end of input) arrives, and the line is flushed at once.

use std::io::Write;
use std::path::PathBuf;

use anyhow::Result;

use crate::config::Backend;
use crate::data::live::IdleEnds;
use crate::data::{
    self, CanonicalReader, Graph, GraphStream, LabelPolicy, UnseenObjects, note_unseen,
};
use crate::models::ecc::predict::EccModel;
use crate::models::gcn_gru::tracker::{GcnGruModel, Prediction, Tracker};
use crate::models::{self, Trained};
use crate::report;

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Format {
    Csv,
    Jsonl,
}

pub struct InferOptions {
    pub run: PathBuf,
    pub input: PathBuf,
    pub format: Format,
    pub checkpoint: String,
    /// On standard input, end the graph being read after this long without a
    /// byte (`--graph-timeout-ms`; see `data::live`).
    pub graph_timeout: Option<std::time::Duration>,
}

/// Standard input as a stream reader reads it: through [`IdleEnds`] when a
/// silence should end a graph.
fn stdin_input(timeout: Option<std::time::Duration>) -> Box<dyn std::io::Read> {
    match timeout {
        Some(idle) => Box::new(IdleEnds::new(std::io::stdin(), idle)),
        None => Box::new(std::io::stdin().lock()),
    }
}

pub fn run(opts: &InferOptions, backend: Backend, out: &mut dyn Write) -> Result<()> {
    match models::load(&opts.run, &opts.checkpoint, backend)? {
        Trained::Ecc(model) => run_graphs(*model, opts, out),
        Trained::GcnGru(model) => run_sequences(&model, opts, out),
    }
}

/// `hoi infer` with an ECC model: one line per graph, from a file in batches
/// or as rows arrive on standard input.
fn run_graphs(mut predictor: EccModel, opts: &InferOptions, out: &mut dyn Write) -> Result<()> {
    let labels: Vec<String> = predictor.checkpoint.card.labels.names().to_vec();
    let threshold = predictor.checkpoint.card.config.confidence.threshold;
    if opts.input.as_os_str() == "-" {
        let stdin = stdin_input(opts.graph_timeout);
        let file = PathBuf::from("<stdin>");
        let camera = predictor.checkpoint.card.config.camera()?;
        let limits = data::Limits::of(&predictor.checkpoint.card.config.data);
        let reader =
            CanonicalReader::new(stdin, &file, LabelPolicy::Optional, camera.as_ref(), limits)?;
        let writer = LineWriter::new(
            opts.format,
            &labels,
            reader.has_frame(),
            reader.has_robot(),
            threshold,
        );
        let mapped_to = predictor.checkpoint.card.config.data.unknown_object.clone();
        let sequence_like = reader.has_frame() || reader.has_robot();
        let mut unseen = UnseenObjects::default();
        let mut graphs = GraphStream::new(reader);
        let mut answered = 0usize;
        while let Some(g) = graphs.next_graph()? {
            predictor.learn_classes(std::slice::from_ref(&g))?;
            let encoded = predictor
                .encoder()
                .encode_unlabelled(&g, &file)
                .map_err(|e| predictor.input_error(e, sequence_like))?;
            unseen.count(&g, &predictor.checkpoint.card.objects);
            let p = predictor.predict(std::slice::from_ref(&encoded));
            // The header waits for the first graph that encodes, so input the
            // run cannot read fails before anything reaches stdout.
            if answered == 0 {
                writer.header(out)?;
            }
            writer.line(out, &g, &p[0])?;
            out.flush()?;
            answered += 1;
        }
        if answered == 0 {
            writer.header(out)?;
        }
        if let Some(note) = mapped_to.and_then(|to| unseen.note(&to)) {
            eprintln!("{note}");
        }
    } else {
        let dataset = predictor
            .checkpoint
            .card
            .config
            .load_data(&opts.input, LabelPolicy::Optional)?;
        predictor.learn_classes(&dataset.graphs)?;
        let encoder = predictor.encoder();
        let encoded = dataset
            .graphs
            .iter()
            .map(|g| encoder.encode_unlabelled(g, &opts.input))
            .collect::<Result<Vec<_>, _>>()
            .map_err(|e| predictor.input_error(e, dataset.has_frame || dataset.has_robot))?;
        note_unseen(
            &dataset.graphs,
            encoder.objects,
            predictor
                .checkpoint
                .card
                .config
                .data
                .unknown_object
                .as_deref(),
        );
        let probs = predictor.predict(&encoded);
        let writer = LineWriter::new(
            opts.format,
            &labels,
            dataset.has_frame,
            dataset.has_robot,
            threshold,
        );
        writer.header(out)?;
        for (g, p) in dataset.graphs.iter().zip(&probs) {
            writer.line(out, g, p)?;
        }
        out.flush()?;
    }
    Ok(())
}

/// `hoi infer` with a GCN-GRU model: frames in, one line per robot view and
/// frame out, from a file or as rows arrive on standard input.
fn run_sequences(model: &GcnGruModel, opts: &InferOptions, out: &mut dyn Write) -> Result<()> {
    let card = &model.checkpoint.card;
    let labels: Vec<String> = card.labels.names().to_vec();
    let threshold = card.config.confidence.threshold;
    let mut tracker = Tracker::new(model);
    let header = |out: &mut dyn Write| -> Result<()> {
        if opts.format == Format::Csv {
            let mut cols: Vec<String> = ["sample", "frame", "robot", "label"]
                .map(String::from)
                .to_vec();
            cols.extend(labels.iter().map(|l| format!("p_{l}")));
            cols.push("seen_by".into());
            csv_line(out, &cols)?;
        }
        Ok(())
    };
    // Why a file or stream gave no answer at all (a GCN-GRU model answers
    // windows of frames, not single graphs).
    let no_windows = |file: &std::path::Path| {
        format!(
            "{}: 0 answers: this run is a gcn-gru model, which answers a robot's view once its sequence has {} frames {} apart; no sequence here is that long (single-frame data is for ecc runs)",
            file.display(),
            model.arch.steps,
            model.arch.stride
        )
    };
    let emit = |out: &mut dyn Write, predictions: Vec<Prediction>| -> Result<()> {
        for p in predictions {
            prediction_line(out, opts.format, &labels, threshold, &p)?;
        }
        out.flush()?;
        Ok(())
    };
    if opts.input.as_os_str() == "-" {
        let file = PathBuf::from("<stdin>");
        let stdin = stdin_input(opts.graph_timeout);
        let camera = card.config.camera()?;
        let limits = data::Limits::of(&card.config.data);
        let reader =
            CanonicalReader::new(stdin, &file, LabelPolicy::Optional, camera.as_ref(), limits)?;
        header(out)?;
        let mut graphs = GraphStream::new(reader);
        let mut answered = 0usize;
        let mut unseen = UnseenObjects::default();
        while let Some(g) = graphs.next_graph()? {
            unseen.count(&g, &card.objects);
            let mut predictions = tracker.push(g, &file)?;
            // The source says the frame is complete: answer it now rather
            // than when the next frame's first row arrives.
            if graphs.ended_by_mark() {
                predictions.extend(tracker.finish(&file)?);
            }
            answered += predictions.len();
            emit(out, predictions)?;
        }
        let predictions = tracker.finish(&file)?;
        answered += predictions.len();
        emit(out, predictions)?;
        if answered == 0 {
            eprintln!("note: {}", no_windows(&file));
        }
        if let Some(note) =
            (card.config.data.unknown_object.as_deref()).and_then(|to| unseen.note(to))
        {
            eprintln!("{note}");
        }
    } else {
        // The whole file is answered before the first line is written, so that
        // a file that gives no answer is an error, not a bare header.
        let dataset = card.config.load_data(&opts.input, LabelPolicy::Optional)?;
        note_unseen(
            &dataset.graphs,
            &card.objects,
            card.config.data.unknown_object.as_deref(),
        );
        let mut predictions = Vec::new();
        for g in dataset.graphs {
            predictions.extend(tracker.push(g, &opts.input)?);
        }
        predictions.extend(tracker.finish(&opts.input)?);
        if predictions.is_empty() {
            anyhow::bail!(no_windows(&opts.input));
        }
        header(out)?;
        emit(out, predictions)?;
    }
    Ok(())
}

fn prediction_line(
    out: &mut dyn Write,
    format: Format,
    labels: &[String],
    threshold: f64,
    p: &Prediction,
) -> Result<()> {
    let label = report::answer(labels, &p.probabilities, threshold);
    match format {
        Format::Csv => {
            let mut cols = vec![
                p.sample.clone(),
                p.frame.to_string(),
                p.robot.clone(),
                label.to_string(),
            ];
            cols.extend(p.probabilities.iter().map(|v| format!("{v:.6}")));
            cols.push(p.seen_by.join(";"));
            csv_line(out, &cols)
        }
        Format::Jsonl => {
            let line = json_line(&[
                ("sample", p.sample.clone().into()),
                ("frame", p.frame.into()),
                ("robot", p.robot.clone().into()),
                ("label", label.into()),
                ("probabilities", probabilities(labels, &p.probabilities)),
                ("seen_by", p.seen_by.clone().into()),
            ]);
            writeln!(out, "{line}")?;
            Ok(())
        }
    }
}

struct LineWriter<'a> {
    format: Format,
    labels: &'a [String],
    frame: bool,
    robot: bool,
    /// Below this top probability the answer is `unknown` (config `confidence.threshold`).
    threshold: f64,
}

impl<'a> LineWriter<'a> {
    fn new(format: Format, labels: &'a [String], frame: bool, robot: bool, threshold: f64) -> Self {
        Self {
            format,
            labels,
            frame,
            robot,
            threshold,
        }
    }

    fn header(&self, out: &mut dyn Write) -> Result<()> {
        if self.format == Format::Csv {
            let mut cols = vec!["sample".to_string()];
            if self.frame {
                cols.push("frame".into());
            }
            if self.robot {
                cols.push("robot".into());
            }
            cols.push("label".into());
            cols.extend(self.labels.iter().map(|l| format!("p_{l}")));
            csv_line(out, &cols)?;
        }
        Ok(())
    }

    fn line(&self, out: &mut dyn Write, g: &Graph, p: &[f32]) -> Result<()> {
        let label = report::answer(self.labels, p, self.threshold);
        match self.format {
            Format::Csv => {
                let mut cols = vec![g.sample.clone()];
                if self.frame {
                    cols.push(g.frame.to_string());
                }
                if self.robot {
                    cols.push(g.robot.clone());
                }
                cols.push(label.to_string());
                cols.extend(p.iter().map(|v| format!("{v:.6}")));
                csv_line(out, &cols)
            }
            Format::Jsonl => {
                let mut fields = vec![("sample", g.sample.clone().into())];
                if self.frame {
                    fields.push(("frame", g.frame.into()));
                }
                if self.robot {
                    fields.push(("robot", g.robot.clone().into()));
                }
                fields.push(("label", label.into()));
                fields.push(("probabilities", probabilities(self.labels, p)));
                writeln!(out, "{}", json_line(&fields))?;
                Ok(())
            }
        }
    }
}

/// One JSON object with its keys in the documented order (`sample` first, as
/// in the CSV), which serde_json's sorted map would not keep.
fn json_line(fields: &[(&str, serde_json::Value)]) -> String {
    let body: Vec<String> = fields
        .iter()
        .map(|(k, v)| format!("{}:{v}", serde_json::Value::from(*k)))
        .collect();
    format!("{{{}}}", body.join(","))
}

/// `{label: probability}` (keys sorted, as serde_json's map keeps them).
fn probabilities(labels: &[String], p: &[f32]) -> serde_json::Value {
    labels
        .iter()
        .zip(p)
        .map(|(l, v)| (l.clone(), serde_json::Value::from(f64::from(*v))))
        .collect::<serde_json::Map<_, _>>()
        .into()
}

fn csv_line(out: &mut dyn Write, cols: &[String]) -> Result<()> {
    let mut w = csv::WriterBuilder::new().from_writer(Vec::new());
    w.write_record(cols)?;
    out.write_all(&w.into_inner()?)?;
    Ok(())
}
