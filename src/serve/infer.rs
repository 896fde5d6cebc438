//! `hoi infer`: one line per graph with the predicted label and every class
//! probability. From a file, graphs are grouped by (sample, frame, robot) and
//! predicted in batches; from standard input, rows are read as they arrive and a
//! graph is answered as soon as it is complete, that is when the first row of the
//! next graph (or the end of input) arrives, and the line is flushed at once.
//! A streamed graph the model cannot read is said on stderr and skipped, so
//! one bad frame does not end a live source; a file is answered whole or not
//! at all.

use std::io::Write;
use std::path::PathBuf;

use anyhow::Result;

use crate::config::Backend;
use crate::config::families::{Answers, names_where};
use crate::data::live::IdleEnds;
use crate::data::{self, CanonicalReader, GraphStream, LabelPolicy, UnseenObjects, note_unseen};
use crate::models::scene::model::GraphModel;
use crate::models::windows::{Prediction, WindowModel, WindowTracker};
use crate::models::{self, Trained};

pub use super::output::Format;
use super::output::{PredictionWriter, Subject};
use super::smooth::Smoother;

pub struct InferOptions {
    pub run: PathBuf,
    pub input: PathBuf,
    pub format: Format,
    pub checkpoint: String,
    /// On standard input, end the graph being read after this long without a
    /// byte (`--graph-timeout-ms`; see `data::live`).
    pub graph_timeout: Option<std::time::Duration>,
    /// `smoothing.KEY=VALUE` over the run's `[smoothing]` (`--set`).
    pub smoothing: Vec<String>,
}

/// The run's `[smoothing]` with `sets` over it; only `smoothing.*` keys may
/// be set, since everything else is what the model was trained with.
pub fn smoothing(
    config: &crate::config::Config,
    sets: &[String],
) -> Result<crate::serve::smooth::SmoothingConfig> {
    if let Some(other) = sets
        .iter()
        .find(|s| !s.trim_start().starts_with("smoothing."))
    {
        anyhow::bail!(
            "--set {other}: only smoothing.* keys can be set here (smoothing.method, smoothing.switch_probability, smoothing.alpha); the rest is the run's, as it was trained"
        );
    }
    Ok(config.clone().with_sets(sets)?.smoothing)
}

/// Standard input as a stream reader reads it: through [`IdleEnds`] when a
/// silence should end a graph.
fn stdin_input(timeout: Option<std::time::Duration>) -> Box<dyn std::io::Read> {
    match timeout {
        Some(idle) => Box::new(IdleEnds::new(std::io::stdin(), idle)),
        None => Box::new(std::io::stdin().lock()),
    }
}

/// Standard input as the run's config reads rows: its camera lifts pixel
/// rows and its `[data]` limits bound what is held.
fn stdin_reader(
    config: &crate::config::Config,
    opts: &InferOptions,
) -> Result<(PathBuf, CanonicalReader<Box<dyn std::io::Read>>)> {
    let file = PathBuf::from("<stdin>");
    let camera = config.camera()?;
    let limits = config.data.limits();
    let reader = CanonicalReader::new(
        stdin_input(opts.graph_timeout),
        &file,
        LabelPolicy::Optional,
        camera.as_ref(),
        limits,
    )?;
    Ok((file, reader))
}

pub fn run(opts: &InferOptions, backend: Backend, out: &mut dyn Write) -> Result<()> {
    match models::load(&opts.run, &opts.checkpoint, backend)? {
        Trained::Graphs(model) => run_graphs(*model, opts, out),
        Trained::Windows(model) => run_sequences(&*model, opts, out),
    }
}

/// `hoi infer` with an ECC model: one line per graph, from a file in batches
/// or as rows arrive on standard input.
fn run_graphs(mut predictor: GraphModel, opts: &InferOptions, out: &mut dyn Write) -> Result<()> {
    if opts.input.as_os_str() == "-" {
        answer_stream(&mut predictor, opts, out)
    } else {
        answer_file(&mut predictor, opts, out)
    }
}

/// Graphs from standard input, each answered (and flushed) as soon as it is
/// complete.
fn answer_stream(
    predictor: &mut GraphModel,
    opts: &InferOptions,
    out: &mut dyn Write,
) -> Result<()> {
    let labels: Vec<String> = predictor.checkpoint.card.labels.names().to_vec();
    let threshold = predictor.checkpoint.card.config.confidence.threshold;
    let mut smoother = Smoother::new(&smoothing(
        &predictor.checkpoint.card.config,
        &opts.smoothing,
    )?);
    let (file, reader) = stdin_reader(&predictor.checkpoint.card.config, opts)?;
    let writer = PredictionWriter::graphs(
        opts.format,
        &labels,
        threshold,
        reader.has_frame(),
        reader.has_robot(),
    );
    let mapped_to = predictor.checkpoint.card.config.data.unknown_object.clone();
    let sequence_like = reader.has_frame() || reader.has_robot();
    let mut unseen = UnseenObjects::default();
    let mut graphs = GraphStream::new(reader);
    let mut answered = 0usize;
    let mut skipped = 0usize;
    while let Some(g) = graphs.next_graph()? {
        predictor.learn_classes(std::slice::from_ref(&g))?;
        let encoded = match predictor.encoder().encode_unlabelled(&g, &file) {
            Ok(e) => e,
            // Sequence data before any answer is most likely a gcn-gru
            // stream sent to an ecc run: that is said, and the stream ends.
            Err(e) if sequence_like && answered == 0 => {
                return Err(predictor.input_error(e, sequence_like));
            }
            // A live source keeps being served past one graph the model
            // cannot read (a frame that shows only the face, an object it
            // never saw, a position beyond any room): said, counted, skipped.
            Err(e) => {
                skipped += 1;
                eprintln!("skipped: {e}");
                continue;
            }
        };
        unseen.count(&g, &predictor.checkpoint.card.objects);
        let p = predictor.predict(std::slice::from_ref(&encoded));
        // The header waits for the first graph that encodes, so input the
        // run cannot read fails before anything reaches stdout.
        if answered == 0 {
            writer.header(out)?;
        }
        let p = smoother.smooth(&g.sample, &g.robot, &p[0]);
        writer.line(out, &Subject::of(&g), &p, &[], Vec::new())?;
        out.flush()?;
        answered += 1;
    }
    if answered == 0 {
        writer.header(out)?;
    }
    if skipped > 0 {
        eprintln!(
            "answered {answered} graph{}, skipped {skipped} the model cannot read (each said above)",
            if answered == 1 { "" } else { "s" }
        );
    }
    if let Some(note) = mapped_to.and_then(|to| unseen.note(&to)) {
        eprintln!("{note}");
    }
    Ok(())
}

/// A file's graphs, encoded and answered in batches; nothing is printed
/// unless every graph encodes.
fn answer_file(predictor: &mut GraphModel, opts: &InferOptions, out: &mut dyn Write) -> Result<()> {
    let card = &predictor.checkpoint.card;
    let mut smoother = Smoother::new(&smoothing(&card.config, &opts.smoothing)?);
    let dataset = card.config.load_data(&opts.input, LabelPolicy::Optional)?;
    predictor.learn_classes(&dataset.graphs)?;
    let encoder = predictor.encoder();
    let encoded = dataset
        .graphs
        .iter()
        .map(|g| encoder.encode_unlabelled(g, &opts.input))
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| predictor.input_error(e, dataset.has_frame || dataset.has_robot))?;
    let card = &predictor.checkpoint.card;
    note_unseen(
        &dataset.graphs,
        &card.objects,
        card.config.data.unknown_object.as_deref(),
    );
    let labels: Vec<String> = card.labels.names().to_vec();
    let threshold = card.config.confidence.threshold;
    let probs = predictor.predict(&encoded);
    let writer = PredictionWriter::graphs(
        opts.format,
        &labels,
        threshold,
        dataset.has_frame,
        dataset.has_robot,
    );
    writer.header(out)?;
    // A file with frames is a recorded stream: smoothed in its order, as
    // the same rows on standard input would be.
    for (g, p) in dataset.graphs.iter().zip(&probs) {
        let p = smoother.smooth(&g.sample, &g.robot, p);
        writer.line(out, &Subject::of(g), &p, &[], Vec::new())?;
    }
    out.flush()?;
    Ok(())
}

/// `hoi infer` with a model of windows (GCN-GRU): frames in, one line per robot view and
/// frame out, from a file or as rows arrive on standard input.
fn run_sequences(model: &dyn WindowModel, opts: &InferOptions, out: &mut dyn Write) -> Result<()> {
    let card = &model.checkpoint().card;
    let labels: Vec<String> = card.labels.names().to_vec();
    let writer = PredictionWriter::views(opts.format, &labels, card.config.confidence.threshold);
    let mut tracker = model.tracker();
    let mut answers = ViewAnswers {
        writer: &writer,
        smoother: Smoother::new(&smoothing(&card.config, &opts.smoothing)?),
    };
    if opts.input.as_os_str() == "-" {
        track_stream(model, &mut *tracker, &mut answers, opts, out)
    } else {
        track_file(model, &mut *tracker, &mut answers, opts, out)
    }
}

/// Frames from standard input; each view answered once its window is full.
fn track_stream(
    model: &dyn WindowModel,
    tracker: &mut dyn WindowTracker,
    answers: &mut ViewAnswers<'_>,
    opts: &InferOptions,
    out: &mut dyn Write,
) -> Result<()> {
    let card = &model.checkpoint().card;
    let (file, reader) = stdin_reader(&card.config, opts)?;
    model.check_input(reader.has_frame(), &file)?;
    answers.writer.header(out)?;
    let mut graphs = GraphStream::new(reader);
    let mut answered = 0usize;
    let mut unseen = UnseenObjects::default();
    while let Some(g) = graphs.next_graph()? {
        // As an ecc stream: a position beyond any room is said and skipped.
        if let Err(e) = data::room::check(&g, card.config.data.max_position, &file) {
            eprintln!("skipped: {e}");
            continue;
        }
        unseen.count(&g, &card.objects);
        let mut predictions = tracker.push(g, &file)?;
        // The source says the frame is complete: answer it now rather
        // than when the next frame's first row arrives.
        if graphs.ended_by_mark() {
            predictions.extend(tracker.finish(&file)?);
        }
        answered += predictions.len();
        answers.emit(out, predictions)?;
    }
    let predictions = tracker.finish(&file)?;
    answered += predictions.len();
    answers.emit(out, predictions)?;
    if answered == 0 {
        eprintln!("note: {}", no_windows(model, &file));
    }
    if let Some(note) = (card.config.data.unknown_object.as_deref()).and_then(|to| unseen.note(to))
    {
        eprintln!("{note}");
    }
    Ok(())
}

/// A file's frames. The whole file is answered before the first line is
/// written, so that a file that gives no answer is an error, not a bare
/// header.
fn track_file(
    model: &dyn WindowModel,
    tracker: &mut dyn WindowTracker,
    answers: &mut ViewAnswers<'_>,
    opts: &InferOptions,
    out: &mut dyn Write,
) -> Result<()> {
    let card = &model.checkpoint().card;
    let dataset = card.config.load_data(&opts.input, LabelPolicy::Optional)?;
    model.check_input(dataset.has_frame, &opts.input)?;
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
        anyhow::bail!(no_windows(model, &opts.input));
    }
    answers.writer.header(out)?;
    answers.emit(out, predictions)
}

/// Why a file or stream gave no answer at all (a model of windows answers
/// windows of frames, not single graphs).
fn no_windows(model: &dyn WindowModel, file: &std::path::Path) -> String {
    format!(
        "{}: 0 answers: this run is a {} model, which answers a robot's view once its sequence has {} frames {} apart; no sequence here is that long (single-frame data is for {} runs)",
        file.display(),
        model.checkpoint().card.config.model.name(),
        model.window().steps,
        model.window().stride,
        names_where(|f| f.answers == Answers::Graphs)
    )
}

/// A windows model's answers: each robot's view smoothed on its own track and
/// written.
struct ViewAnswers<'w> {
    writer: &'w PredictionWriter<'w>,
    smoother: Smoother,
}

impl ViewAnswers<'_> {
    /// One line per prediction, flushed.
    fn emit(&mut self, out: &mut dyn Write, predictions: Vec<Prediction>) -> Result<()> {
        for p in predictions {
            let subject = Subject {
                sample: &p.sample,
                frame: p.frame,
                robot: &p.robot,
            };
            let probabilities = self.smoother.smooth(&p.sample, &p.robot, &p.probabilities);
            self.writer
                .line(out, &subject, &probabilities, &p.seen_by, Vec::new())?;
        }
        out.flush()?;
        Ok(())
    }
}
