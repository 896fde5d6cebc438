//! The robot runtime (feature `robot`): the Zenoh session, the clock, the waits
//! and the JSON lines; `super` says how they fit together.

use std::collections::{BTreeMap, HashMap, HashSet};
use std::io::Write;
use std::path::PathBuf;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use anyhow::{Context, Result, anyhow, bail};
use serde_json::json;
use zenoh::Wait;

use super::consensus;
use super::wire::{self, Body, Dropped, Expect, Message, WIRE_VERSION};
use crate::config::Backend;
use crate::data::{CanonicalReader, Graph, LabelPolicy};
use crate::models::windows::WindowModel;
use crate::serve::output::{Format, PredictionWriter, Subject};

/// What `hoi robot` runs with: its flags as plain values (`cli/robot.rs`
/// holds them, their defaults and checks).
#[derive(Debug, Clone)]
pub struct RobotOptions {
    /// The trained run (a model of windows: GCN-GRU).
    pub run: PathBuf,
    /// This robot's id (a robot of the model, e.g. r0).
    pub robot: String,
    /// Canonical rows (a file, or `-` for standard input); rows of other robots are skipped.
    pub input: Option<PathBuf>,
    /// Or this robot's view from ROS 2 topics (see docs/ros2.md).
    #[cfg(feature = "ros2")]
    pub ros2: crate::ros2::view::ViewOptions,
    /// The key space shared by one fleet: `hoi/<scene>/...`.
    pub scene: String,
    /// A zenoh configuration file (zenoh's JSON5 format); the options below override it.
    pub zenoh_config: Option<PathBuf>,
    /// A fleet folder from `hoi fleet certs`: mutual TLS with this robot's
    /// certificate (ROBOT.pem / ROBOT.key, the fleet's ca.pem), and access
    /// control that lets each peer publish only as the robot its certificate
    /// names. Endpoints are then tls/ADDRESS.
    pub tls: Option<PathBuf>,
    /// Allow links off this machine without TLS (anyone who can reach the
    /// port can then join the fleet and vote).
    pub insecure: bool,
    /// How this robot joins the fleet (zenoh's session modes).
    pub mode: Mode,
    /// Endpoints to listen on, as PROTOCOL/ADDRESS [default: tcp/127.0.0.1:0, loopback only].
    pub listen: Vec<String>,
    /// Endpoints of other robots (or a router) to connect to, as PROTOCOL/ADDRESS.
    pub connect: Vec<String>,
    /// A robot silent for this long is missing (masked) until heard again.
    pub timeout_ms: u64,
    /// Before the first frame, wait up to this long to hear every other robot.
    pub startup_ms: u64,
    /// A robot more than this many frames behind is not waited for (one that
    /// restarted and replays older frames); it counts again once it catches up.
    pub max_lag_frames: u64,
    /// A message stamped further than this from this robot's clock is a
    /// replay (recorded traffic sent again) or a sender whose clock is off,
    /// and is dropped (counted as `stale`): keep the fleet's clocks in step
    /// (NTP, chrony) within it.
    pub max_clock_skew_ms: u64,
    /// With `--input -`: end the frame being read once no byte has arrived
    /// for this long, for a source that cannot end frames with an empty line.
    pub graph_timeout_ms: Option<u64>,
    /// Replay at this many frames per second (0 = as fast as rows come; at most 1000).
    pub fps: f64,
    /// Which checkpoint: best, last, or a checkpoint file.
    pub checkpoint: String,
}

/// Zenoh's session modes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Mode {
    Peer,
    Client,
    Router,
}

impl Mode {
    fn zenoh_name(self) -> &'static str {
        match self {
            Mode::Peer => "peer",
            Mode::Client => "client",
            Mode::Router => "router",
        }
    }
}

/// What a message to the fleet of `model` (identified as `model_id`) must
/// match to be read. Public for the fleet's test support (the injector of
/// `examples/robot_inject.rs` reads the fleet as a robot does).
#[doc(hidden)]
pub fn expect<'a>(model_id: &'a str, model: &'a dyn WindowModel) -> Expect<'a> {
    Expect {
        model: model_id,
        robots: model.robots().names(),
        embedding: model.embedding_width(),
        classes: model.labels().len(),
        max_feature: model.checkpoint().card.feature_bound.map(|b| b as f32),
    }
}

/// Microseconds since the Unix epoch (latency across processes of one machine).
fn now_us() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_micros() as u64)
}

fn now_ms() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() as u64)
}

/// What one robot knows of another.
#[derive(Default)]
struct Peer {
    last_heard: Option<Instant>,
    /// Per sample: the latest frame it sent (u64::MAX once `Done`).
    reached: HashMap<String, u64>,
    /// Per sample: the latest frame it said it sends no prediction for.
    abstains: HashMap<String, u64>,
}

/// A frame's two waits: for the others' views, then for their predictions.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Awaiting {
    Views,
    Predictions,
}

/// Robots that missed a frame's deadline while alive, for each wait: not
/// waited for in that wait until they catch up ([`Runtime::wait_for`]) or
/// what they were late with comes in time again ([`Track::deadlines`]). A
/// robot late with its predictions is still waited for with its views.
#[derive(Default)]
struct Late {
    views: HashSet<String>,
    predictions: HashSet<String>,
}

impl Late {
    fn of(&self, wait: Awaiting) -> &HashSet<String> {
        match wait {
            Awaiting::Views => &self.views,
            Awaiting::Predictions => &self.predictions,
        }
    }

    fn of_mut(&mut self, wait: Awaiting) -> &mut HashSet<String> {
        match wait {
            Awaiting::Views => &mut self.views,
            Awaiting::Predictions => &mut self.predictions,
        }
    }
}

/// Samples peers may speak of before this robot ticks them (a fleet replays
/// one or two at a time): a new one beyond this evicts the one heard least
/// recently (counted in the status as `evicted_samples`).
const PEER_SAMPLES: usize = 16;

/// Per sample: the views of recent frames (slot = model robot order) and poses.
#[derive(Default)]
struct Track {
    /// The latest frame this robot ticked: the window of frames it keeps is
    /// around it.
    clock: Option<u64>,
    /// When a peer last spoke of the sample (a message counter), for eviction.
    heard: u64,
    /// The first frame anyone saw the worker.
    first: Option<u64>,
    /// Whether this robot has had rows of the sample (it answers from then on).
    appeared: bool,
    views: BTreeMap<u64, Vec<Option<Vec<f32>>>>,
    poses: BTreeMap<u64, Vec<f32>>,
    /// Predictions heard for each frame, by robot.
    predictions: BTreeMap<u64, Vec<(String, Vec<f32>)>>,
    /// The deadline of each frame this robot ticked (pruned with `views`): a
    /// late robot whose view or prediction (whichever it was late with) of a
    /// frame arrives before the deadline of the latest frame this robot
    /// ticked up to it keeps up again.
    deadlines: BTreeMap<u64, Instant>,
}

impl Track {
    /// Whether a message about `frame` that arrived `at` came before the
    /// deadline of the latest frame this robot ticked up to `frame` (a
    /// frame ahead of this robot's clock is held to its latest deadline).
    fn in_time(&self, frame: u64, at: Instant) -> bool {
        self.deadlines
            .range(..=frame)
            .next_back()
            .is_some_and(|(_, d)| at <= *d)
    }
}

struct Runtime<'m> {
    model: &'m dyn WindowModel,
    /// `--answer-topic`: the consensus answers as a ROS 2 topic.
    #[cfg(all(feature = "ros2", feature = "robot"))]
    answer_topic: Option<crate::ros2::view::ConsensusTopic>,
    me: String,
    slot: usize,
    session: zenoh::Session,
    /// Kept alive: dropping it would undeclare the subscription that fills `inbox`.
    _subscriber: zenoh::pubsub::Subscriber<()>,
    inbox: std::sync::Arc<super::inbox::Inbox>,
    scene: String,
    timeout: Duration,
    peers: HashMap<String, Peer>,
    tracks: HashMap<String, Track>,
    dropped: Dropped,
    received: u64,
    model_id: String,
    last_hello: Instant,
    /// Whether the model predicts from this robot's view (`sequence.views`); a
    /// robot that does not still shares its embeddings.
    answers: bool,
    /// Frames a robot may be behind and still be waited for.
    max_lag: u64,
    /// `--max-clock-skew-ms`.
    max_skew_ms: u64,
    /// Samples this robot has finished, latest last (at most 1024 names).
    finished: std::collections::VecDeque<String>,
    /// Messages admitted so far (the clock of [`Track::heard`]).
    heard: u64,
    /// Robots late in each wait ([`Late`]).
    late: Late,
    /// Samples peers spoke of that gave way to newer ones ([`PEER_SAMPLES`]).
    evicted: u64,
    /// This robot's view and prediction of the frame it is ticking.
    said: Vec<(&'static str, Body)>,
}

impl<'m> Runtime<'m> {
    /// Publishes `body` as `kind`; a view or prediction is kept until the
    /// next tick, to be said again while this robot waits ([`Self::wait_for`]).
    fn send(&mut self, kind: &'static str, body: Body) -> Result<()> {
        self.put(kind, &body)?;
        // Any message says this robot is still here.
        self.last_hello = Instant::now();
        if matches!(body, Body::Embedding { .. } | Body::Prediction { .. }) {
            self.said.push((kind, body));
        }
        Ok(())
    }

    fn put(&self, kind: &str, body: &Body) -> Result<()> {
        let m = Message {
            version: WIRE_VERSION,
            model: self.model_id.clone(),
            robot: self.me.clone(),
            timestamp_ms: now_ms(),
            body: body.clone(),
        };
        let key = format!("hoi/{}/{kind}/{}", self.scene, self.me);
        // Ahead of ordinary data in zenoh's queues. (Not `Block` under
        // congestion: two robots blocked in `put` towards each other would
        // never read their inboxes again.)
        self.session
            .put(key, wire::encode(&m))
            .priority(zenoh::qos::Priority::InteractiveHigh)
            .wait()
            .map_err(|e| anyhow!("zenoh put: {e}"))?;
        Ok(())
    }

    /// Takes in whatever has arrived, for at most `wait` (none = do not block).
    fn receive(&mut self, wait: Duration) -> Result<()> {
        self.receive_until(wait, false)
    }

    /// Waits up to `wait` for a message, then takes in it and whatever else
    /// has arrived, without waiting more: a wait returns as soon as what it
    /// waits for may have come ([`Self::receive`] listens for all of `wait`).
    fn receive_any(&mut self, wait: Duration) -> Result<()> {
        self.receive_until(wait, true)
    }

    fn receive_until(&mut self, wait: Duration, first: bool) -> Result<()> {
        let deadline = Instant::now() + wait;
        let mut block = (!wait.is_zero()).then_some(deadline);
        loop {
            let mail = self.inbox.take(256, block);
            self.dropped.overflow += mail.overflow;
            self.dropped.oversized += mail.oversized;
            let got = !mail.messages.is_empty();
            for (key, bytes, at) in mail.messages {
                self.take(&key, &bytes, at);
            }
            // An empty read has waited until the deadline already (or was
            // not to wait); a flood does not hold the caller past it.
            if !got || Instant::now() >= deadline {
                return Ok(());
            }
            if first {
                block = None;
            }
        }
    }

    /// One message heard on `key` (`hoi/<scene>/<kind>/<sender>`): the sender
    /// is the key's last part, and a payload naming another robot is dropped,
    /// so no peer can speak (or vote) for another. `at`: when it arrived.
    fn take(&mut self, key: &str, bytes: &[u8], at: Instant) {
        let expect = expect(&self.model_id, self.model);
        let m = match wire::decode(bytes, &expect) {
            Ok(m) => m,
            Err(why) => {
                self.dropped.count(why);
                return;
            }
        };
        if key.rsplit('/').next() != Some(m.robot.as_str()) {
            self.dropped.count(wire::Drop::Sender);
            return;
        }
        if now_ms().abs_diff(m.timestamp_ms) > self.max_skew_ms {
            self.dropped.count(wire::Drop::Stale);
            return;
        }
        if m.robot == self.me {
            return; // our own publication, delivered locally
        }
        if !self.admit(&m.body) {
            self.dropped.count(wire::Drop::Window);
            return;
        }
        self.received += 1;
        let peer = self.peers.entry(m.robot.clone()).or_default();
        peer.last_heard = Some(Instant::now());
        match m.body {
            Body::Hello => {}
            Body::Done { sample } => {
                peer.reached.insert(sample, u64::MAX);
            }
            Body::Embedding {
                sample,
                frame,
                embedding,
                abstains,
            } => {
                if abstains {
                    peer.abstains.insert(sample.clone(), frame);
                } else if peer.abstains.get(&sample) == Some(&frame) {
                    // The frame ticked again (its rows came back), now answered.
                    peer.abstains.remove(&sample);
                }
                let r = peer.reached.entry(sample.clone()).or_insert(frame);
                *r = (*r).max(frame);
                let reached = *r;
                let slot = self
                    .model
                    .robots()
                    .get(&m.robot)
                    .expect("checked by decode");
                let robots = self.model.robots().len();
                let track = self.tracks.entry(sample).or_default();
                // A robot late with its views whose view reached a frame
                // this robot ticked before that frame's deadline keeps up
                // again (one that stalled once and now runs a little behind
                // this robot's clock would otherwise never be waited for
                // again).
                if track.in_time(reached, at) {
                    self.late.views.remove(&m.robot);
                }
                if embedding.is_some() {
                    track.first = Some(track.first.map_or(frame, |f| f.min(frame)));
                }
                track
                    .views
                    .entry(frame)
                    .or_insert_with(|| vec![None; robots])[slot] = embedding;
            }
            Body::Prediction {
                sample,
                frame,
                probabilities,
            } => {
                let track = self.tracks.entry(sample).or_default();
                // As for views: a robot late with its predictions whose
                // prediction came in time.
                if track.in_time(frame, at) {
                    self.late.predictions.remove(&m.robot);
                }
                // One vote per robot and frame: a repeat replaces the first.
                let votes = track.predictions.entry(frame).or_default();
                match votes.iter_mut().find(|(r, _)| *r == m.robot) {
                    Some(vote) => vote.1 = probabilities,
                    None => votes.push((m.robot, probabilities)),
                }
            }
        }
    }

    /// Whether to keep a message, making room if need be. What a peer can
    /// make a robot hold is bounded: samples this robot has not ticked yet
    /// (what peers say ahead of it) take at most [`PEER_SAMPLES`] tracks, the
    /// one heard least recently giving way to a new one, and each holds at
    /// most [`Self::frames_ahead`] frames; a ticked sample keeps the frames up
    /// to that far ahead of its clock (late ones are pruned at the next tick).
    /// A sample this robot has finished and forgotten stays forgotten.
    fn admit(&mut self, body: &Body) -> bool {
        let (sample, frame) = match body {
            Body::Hello => return true,
            Body::Done { sample } => (sample, None),
            Body::Embedding { sample, frame, .. } | Body::Prediction { sample, frame, .. } => {
                (sample, Some(*frame))
            }
        };
        self.heard += 1;
        let ahead = self.frames_ahead();
        match self.tracks.get_mut(sample) {
            Some(track) => {
                track.heard = self.heard;
                match (frame, track.clock) {
                    (None, _) => true,
                    (Some(f), Some(clock)) => f <= clock.saturating_add(ahead),
                    (Some(f), None) => {
                        let held = track.views.len().max(track.predictions.len()) as u64;
                        held < ahead || track.views.contains_key(&f)
                    }
                }
            }
            None if self.finished.contains(sample) => false,
            None => {
                let unticked: Vec<(&String, u64)> = self
                    .tracks
                    .iter()
                    .filter(|(_, t)| t.clock.is_none())
                    .map(|(s, t)| (s, t.heard))
                    .collect();
                if unticked.len() >= PEER_SAMPLES {
                    let oldest = unticked
                        .iter()
                        .min_by_key(|(_, h)| *h)
                        .map(|(s, _)| (*s).clone())
                        .expect("full");
                    self.forget(&oldest);
                    self.evicted += 1;
                }
                let track = self.tracks.entry(sample.clone()).or_default();
                track.heard = self.heard;
                true
            }
        }
    }

    /// Drops a sample's track and what peers said of their progress in it.
    fn forget(&mut self, sample: &str) {
        self.tracks.remove(sample);
        for peer in self.peers.values_mut() {
            peer.reached.remove(sample);
            peer.abstains.remove(sample);
        }
    }

    /// How far ahead of this robot's clock a peer's frames are kept.
    fn frames_ahead(&self) -> u64 {
        let span = self.model.window().span();
        self.max_lag.saturating_mul(4).saturating_add(span).max(64)
    }

    /// This robot is done with `sample`. Its track is kept while the next
    /// sample starts (a peer lagging behind may still speak of it), then
    /// forgotten, so a long replay holds a few samples, not all of them.
    fn finish_sample(&mut self, sample: String) {
        self.finished.push_back(sample);
        if self.finished.len() > 1024 {
            self.finished.pop_front();
        }
        let n = self.finished.len();
        let old: Vec<String> = self
            .finished
            .iter()
            .take(n.saturating_sub(2))
            .cloned()
            .collect();
        for sample in old {
            self.forget(&sample);
        }
    }

    fn alive(&self, robot: &str) -> bool {
        self.peers
            .get(robot)
            .and_then(|p| p.last_heard)
            .is_some_and(|t| t.elapsed() < self.timeout)
    }

    fn others(&self) -> Vec<String> {
        self.model
            .robots()
            .names()
            .iter()
            .filter(|r| **r != self.me)
            .cloned()
            .collect()
    }

    /// Waits until `done(self, robot)` holds for every other robot that is
    /// alive and not late in this `wait`, until `deadline` (the frame's:
    /// `--timeout-ms` after its tick began, for both waits together). A robot
    /// still pending then is *late* in this wait: it is not waited for in it
    /// again until `done` holds for it there, or what it was late with (its
    /// view or its prediction) of a frame arrives before the deadline of the
    /// latest frame this robot ticked up to it. So a peer that stays alive
    /// but never answers (a message every timeout − 1 ms), or whose views come
    /// but never its predictions, costs the fleet one timeout, not one a
    /// frame, and one that stalled once is waited for again once it keeps up.
    fn wait_for(
        &mut self,
        deadline: Instant,
        wait: Awaiting,
        done: &dyn Fn(&Self, &str) -> bool,
    ) -> Result<()> {
        loop {
            self.receive(Duration::ZERO)?;
            let back: Vec<String> = self
                .late
                .of(wait)
                .iter()
                .filter(|r| done(self, r))
                .cloned()
                .collect();
            for r in back {
                self.late.of_mut(wait).remove(&r);
            }
            let pending: Vec<String> = self
                .others()
                .into_iter()
                .filter(|r| self.alive(r) && !self.late.of(wait).contains(r) && !done(self, r))
                .collect();
            if pending.is_empty() {
                return Ok(());
            }
            if Instant::now() >= deadline {
                self.late.of_mut(wait).extend(pending);
                return Ok(());
            }
            if self.last_hello.elapsed() > self.timeout / 4 {
                self.send("status", Body::Hello)?;
                // What this robot said of the frame, said again: a message
                // zenoh lost (dropped under congestion, or on a link that
                // died and was made again) costs a quarter of the timeout,
                // not all of it. A repeat replaces what it repeats.
                for (kind, body) in &self.said {
                    self.put(kind, body)?;
                }
                self.last_hello = Instant::now();
            }
            self.receive_any(Duration::from_millis(5))?;
        }
    }

    fn reached(&self, robot: &str, sample: &str) -> u64 {
        self.peers
            .get(robot)
            .and_then(|p| p.reached.get(sample))
            .copied()
            .unwrap_or(0)
    }

    /// One tick (`sample`, `frame`) with this robot's rows of it, if any: share,
    /// fuse, predict, agree; the JSON line.
    fn tick(
        &mut self,
        sample: &str,
        frame: u64,
        own: Option<&Graph>,
        out: &mut dyn Write,
        file: &std::path::Path,
    ) -> Result<()> {
        // One deadline for the frame's two waits (embeddings, predictions).
        let deadline = Instant::now() + self.timeout;
        let sent_us = now_us();
        self.said.clear();
        // What came while this robot was reading its input, held to the
        // earlier frames' deadlines (a late robot's view or prediction of
        // them comes back).
        self.receive(Duration::ZERO)?;
        self.share_view(sample, frame, own, file)?;
        if let Some(track) = self.tracks.get_mut(sample) {
            track.deadlines.insert(frame, deadline);
        }
        // Everything the others will say about frames up to this one.
        let lag = self.max_lag;
        self.wait_for(deadline, Awaiting::Views, &|rt, r| {
            let at = rt.reached(r, sample);
            // A robot far behind (restarted, replaying old frames) is not
            // waited for: it has nothing for this frame yet.
            at >= frame || at.saturating_add(lag) < frame
        })?;
        let Some((probabilities, seen_by)) = self.predict(sample, frame) else {
            return Ok(());
        };
        self.send(
            "prediction",
            Body::Prediction {
                sample: sample.to_string(),
                frame,
                probabilities: probabilities.clone(),
            },
        )?;
        // The others predict this frame too, say they will not, or move past
        // it without: wait.
        self.wait_for(deadline, Awaiting::Predictions, &|rt, r| {
            let predicted = rt
                .tracks
                .get(sample)
                .and_then(|t| t.predictions.get(&frame))
                .is_some_and(|p| p.iter().any(|(q, _)| q == r));
            let abstains = rt
                .peers
                .get(r)
                .and_then(|p| p.abstains.get(sample))
                .is_some_and(|&f| f == frame);
            let at = rt.reached(r, sample);
            predicted || abstains || at > frame || at.saturating_add(lag) < frame
        })?;
        let mut heard = vec![(self.me.clone(), probabilities.clone())];
        if let Some(p) = self.tracks[sample].predictions.get(&frame) {
            heard.extend(p.iter().cloned());
        }
        let (mixed, robots_in) = consensus::consensus(&heard);
        // The run's `confidence.threshold`, as `hoi infer` applies it, and
        // infer's columns, then the consensus.
        let threshold = self.model.checkpoint().card.config.confidence.threshold;
        let writer = PredictionWriter::views(Format::Jsonl, self.model.labels().names(), threshold);
        let mut consensus = writer.answer_object(&mixed);
        consensus["robots"] = robots_in.into();
        let subject = Subject {
            sample,
            frame,
            robot: &self.me,
        };
        writer.line(
            out,
            &subject,
            &probabilities,
            &seen_by,
            vec![
                ("consensus", consensus),
                // When this robot published its view of the frame and when it
                // had the consensus (Unix µs): `hoi bench --case robots` reads them.
                ("sent_us", sent_us.into()),
                ("answered_us", now_us().into()),
            ],
        )?;
        out.flush()?;
        #[cfg(all(feature = "ros2", feature = "robot"))]
        if let Some(topic) = &self.answer_topic {
            topic.publish(
                sample,
                frame,
                self.model.labels().names(),
                &mixed,
                threshold,
            );
        }
        Ok(())
    }

    /// Embeds this robot's rows of the frame (none: it did not see the
    /// worker), keeps the view and pose in the sample's track and publishes it.
    fn share_view(
        &mut self,
        sample: &str,
        frame: u64,
        own: Option<&Graph>,
        file: &std::path::Path,
    ) -> Result<()> {
        let view = match own {
            Some(g) => self.model.view(g, file)?,
            None => None,
        };
        let (embedding, pose) = match view {
            Some(v) => (Some(v.embedding), v.pose),
            None => (None, None),
        };
        let robots = self.model.robots().len();
        let ahead = self.frames_ahead();
        let track = self.tracks.entry(sample.to_string()).or_default();
        if track.clock.is_none() {
            // What peers said of the sample before this robot started it
            // was held without a window to check it against: a frame beyond
            // the window now is dropped, and moves no peer's progress.
            let limit = frame.saturating_add(ahead);
            let far: Vec<u64> = track.views.range(limit + 1..).map(|(f, _)| *f).collect();
            for f in far {
                track.views.remove(&f);
                self.dropped.count(wire::Drop::Window);
            }
            // A peer said to be beyond it is known to have reached nothing
            // yet (it is waited for until its next frame in the window).
            for peer in self.peers.values_mut() {
                if peer
                    .reached
                    .get(sample)
                    .is_some_and(|&r| r != u64::MAX && r > limit)
                {
                    peer.reached.remove(sample);
                }
            }
        }
        track.clock = Some(track.clock.map_or(frame, |c| c.max(frame)));
        track.appeared |= own.is_some();
        if embedding.is_some() {
            track.first = Some(track.first.map_or(frame, |f| f.min(frame)));
        }
        track
            .views
            .entry(frame)
            .or_insert_with(|| vec![None; robots])[self.slot] = embedding.clone();
        if let Some(p) = pose {
            track.poses.insert(frame, p);
        }
        // Without rows of the sample yet, or not answering for its view,
        // this robot will not predict the frame: the others need not wait.
        let abstains = !self.answers || !track.appeared;
        self.send(
            "embedding",
            Body::Embedding {
                sample: sample.to_string(),
                frame,
                embedding,
                abstains,
            },
        )
    }

    /// This robot's probabilities for the frame from the views it holds, and
    /// who saw the worker; `None` where `hoi infer` gives no answer either.
    /// Forgets the frames no later window can reach.
    fn predict(&mut self, sample: &str, frame: u64) -> Option<(Vec<f32>, Vec<String>)> {
        let window = self.model.window();
        let (steps, stride, span) = (window.steps as u64, window.stride, window.span());
        let robots = self.model.robots().len();
        let track = self.tracks.get_mut(sample).expect("tracked");
        let keep = frame.saturating_sub(span);
        track.views = track.views.split_off(&keep);
        track.poses = track.poses.split_off(&keep);
        track.predictions = track.predictions.split_off(&keep);
        track.deadlines = track.deadlines.split_off(&keep);
        // As `hoi infer`: an answer once this robot has appeared in the sample,
        // someone saw the worker now, and T steps fit since the first sighting.
        let nobody = track.views[&frame].iter().all(Option::is_none);
        let first = track.first?;
        if !self.answers || !track.appeared || nobody || frame < first + span {
            return None;
        }
        let seen_by: Vec<String> = track.views[&frame]
            .iter()
            .enumerate()
            .filter(|(_, v)| v.is_some())
            .map(|(slot, _)| self.model.robots().name(slot).to_string())
            .collect();
        let mut step_views = Vec::new();
        for k in (0..steps).rev() {
            let f = frame.checked_sub(k * stride);
            let views = f.and_then(|f| track.views.get(&f));
            let slots: Vec<Option<&[f32]>> = (0..robots)
                .map(|r| views.and_then(|v| v[r].as_deref()))
                .collect();
            let pose = f.and_then(|f| track.poses.get(&f)).map(Vec::as_slice);
            step_views.push((slots, pose));
        }
        Some((self.model.predict_views(self.slot, &step_views), seen_by))
    }
}

/// The largest zenoh message a robot takes in: a hoi payload
/// ([`wire::MAX_PAYLOAD`]) and room for its key and headers. Zenoh's own
/// default is 1 GiB, reassembled in memory before hoi could refuse it.
const MAX_ZENOH_MESSAGE: usize = wire::MAX_PAYLOAD + 16 * 1024;

/// hoi's zenoh settings, under whatever a `--zenoh-config` file sets: no
/// multicast scouting (it would announce the robot on every interface),
/// listening on loopback only, and messages no larger than hoi reads.
fn safe_defaults() -> Result<zenoh::Config> {
    let mut c = zenoh::Config::default();
    for (key, value) in [
        ("scouting/multicast/enabled", "false".to_string()),
        ("listen/endpoints", "[\"tcp/127.0.0.1:0\"]".to_string()),
        (
            "transport/link/rx/max_message_size",
            MAX_ZENOH_MESSAGE.to_string(),
        ),
    ] {
        crate::zenoh_config::set(&mut c, key, &value)?;
    }
    Ok(c)
}

fn zenoh_config(opts: &RobotOptions, robots: &[String]) -> Result<zenoh::Config> {
    let mut config = safe_defaults()?;
    if let Some(dir) = &opts.tls {
        tls(&mut config, dir, &opts.robot, robots, &opts.scene)?;
    }
    if let Some(p) = &opts.zenoh_config {
        crate::zenoh_config::overlay_file(&mut config, p)?;
    }
    let set =
        |c: &mut zenoh::Config, key: &str, value: String| crate::zenoh_config::set(c, key, &value);
    set(&mut config, "mode", format!("{:?}", opts.mode.zenoh_name()))?;
    // A zenoh client gives up at once on a router that is not up yet; a
    // robot started before its router keeps trying for its start-up wait,
    // as a peer does (unless a zenoh config file says otherwise).
    if opts.mode == Mode::Client && opts.zenoh_config.is_none() {
        set(
            &mut config,
            "connect/timeout_ms",
            opts.startup_ms.max(1).to_string(),
        )?;
    }
    if !opts.listen.is_empty() {
        set(
            &mut config,
            "listen/endpoints",
            serde_json::to_string(&opts.listen)?,
        )?;
    }
    if !opts.connect.is_empty() {
        set(
            &mut config,
            "connect/endpoints",
            serde_json::to_string(&opts.connect)?,
        )?;
    }
    if !opts.insecure {
        refuse_plaintext_off_loopback(&config)?;
    }
    Ok(config)
}

/// Mutual TLS with `me`'s certificate from the fleet folder `dir`, listening
/// on loopback TLS unless told otherwise, and access control: a peer may
/// subscribe to the scene and publish only under the key of the robot its
/// certificate names (`hoi/<scene>/*/<robot>`), whatever its payload says.
/// Names are not checked against the address connected to (robots are
/// reached by address; who they are is the certificate's common name).
fn tls(
    config: &mut zenoh::Config,
    dir: &std::path::Path,
    me: &str,
    robots: &[String],
    scene: &str,
) -> Result<()> {
    use crate::zenoh_config::set;
    let file = |name: String| -> Result<String> {
        let path = dir.join(&name);
        if !path.is_file() {
            bail!(
                "--tls {}: no {name} there: make the fleet's certificates with hoi fleet certs --robots {} --out {}",
                dir.display(),
                robots.join(","),
                dir.display()
            );
        }
        Ok(serde_json::to_string(&path.display().to_string())?)
    };
    let ca = file(super::certs::CA_CERT.to_string())?;
    let (cert, key) = (file(format!("{me}.pem"))?, file(format!("{me}.key"))?);
    set(config, "listen/endpoints", "[\"tls/127.0.0.1:0\"]")?;
    for (k, v) in [
        ("root_ca_certificate", &ca),
        ("listen_certificate", &cert),
        ("listen_private_key", &key),
        ("connect_certificate", &cert),
        ("connect_private_key", &key),
    ] {
        set(config, &format!("transport/link/tls/{k}"), v)?;
    }
    set(config, "transport/link/tls/enable_mtls", "true")?;
    // zenoh 1.10's TLS link reads and writes one rustls connection from two
    // tasks at once (eclipse-zenoh/zenoh#2557): now and then a write fails
    // ("handshake not complete") and the link stops sending until its lease
    // runs out and it is made again, 10 s by default. A 2 s lease (a
    // keep-alive every 500 ms) bounds that silence; what was lost in it is
    // said again while the robots wait (`Runtime::wait_for`).
    set(config, "transport/link/tx/lease", "2000")?;
    set(config, "transport/link/tls/verify_name_on_connect", "false")?;
    let mut rules = vec![
        json!({"id": "subscribe", "messages": ["declare_subscriber"], "flows": ["ingress", "egress"],
               "permission": "allow", "key_exprs": [format!("hoi/{scene}/**")]}),
        json!({"id": "send", "messages": ["put"], "flows": ["egress"],
               "permission": "allow", "key_exprs": [format!("hoi/{scene}/*/{me}")]}),
    ];
    let (mut subjects, mut policies) = (Vec::new(), Vec::new());
    for r in robots {
        rules.push(
            json!({"id": format!("from-{r}"), "messages": ["put"], "flows": ["ingress"],
                          "permission": "allow", "key_exprs": [format!("hoi/{scene}/*/{r}")]}),
        );
        subjects.push(json!({"id": r, "cert_common_names": [r]}));
        policies
            .push(json!({"rules": ["subscribe", "send", format!("from-{r}")], "subjects": [r]}));
    }
    let acl = json!({"enabled": true, "default_permission": "deny", "rules": rules,
                     "subjects": subjects, "policies": policies});
    set(config, "access_control", &acl.to_string())
}

/// Refuses endpoints off this machine that are not TLS: a plaintext fleet
/// on a network lets anyone who reaches the port join and vote as any robot.
fn refuse_plaintext_off_loopback(config: &zenoh::Config) -> Result<()> {
    for key in ["listen/endpoints", "connect/endpoints"] {
        let json = config.get_json(key).unwrap_or_default();
        let endpoints: Vec<String> = serde_json::from_str(&json).unwrap_or_default();
        for e in endpoints {
            let (protocol, address) = e.split_once('/').unwrap_or(("", &e));
            if protocol != "tls" && !on_loopback(address) {
                bail!(
                    "{e}: a fleet link off this machine without TLS: anyone who can reach it could join and vote as any robot; make certificates (hoi fleet certs --robots r0,r1 --out fleet) and use tls/ADDRESS with --tls fleet, or pass --insecure to accept that"
                );
            }
        }
    }
    Ok(())
}

/// Whether an endpoint address (`127.0.0.1:7447`, `[::1]:7447`,
/// `localhost:7447`, with zenoh's `#options` after it) is this machine's
/// loopback.
fn on_loopback(address: &str) -> bool {
    let address = address.split(['#', '?']).next().unwrap_or_default();
    let host = match address.rsplit_once(':') {
        Some((h, _)) => h,
        None => address,
    };
    let host = host.trim_start_matches('[').trim_end_matches(']');
    host == "localhost"
        || host
            .parse::<std::net::IpAddr>()
            .is_ok_and(|ip| ip.is_loopback())
}

pub fn run(opts: &RobotOptions, backend: Backend) -> Result<()> {
    let model =
        crate::models::load(&opts.run, &opts.checkpoint, backend)?.into_windows("hoi robot")?;
    let Some(slot) = model.robots().get(&opts.robot) else {
        bail!(
            "--robot {:?} is not one of the model's robots ({})",
            opts.robot,
            model.robots().names().join(", ")
        );
    };
    if opts.timeout_ms == 0 {
        bail!("--timeout-ms must be above 0");
    }
    #[cfg(feature = "ros2")]
    if let Some(flag) = opts.ros2.stray_flags().first() {
        bail!(
            "{flag} is a flag of --ros2 (a view from ROS 2 topics); without --ros2 it does nothing"
        );
    }
    crate::zenoh_config::log_from_env();
    let mut rt = Runtime::connect(&*model, slot, opts)?;
    rt.wait_for_fleet(Duration::from_millis(opts.startup_ms))?;
    let (file, reader) = open_input(opts, &*model)?;
    let samples = rt.replay(reader, &file, opts)?;
    rt.close(&samples)
}

/// Rows from a file or standard input.
type Frames = CanonicalReader<Box<dyn std::io::Read>>;

/// The frames to replay: a file, standard input (with end marks), or ROS 2
/// topics.
fn open_input(opts: &RobotOptions, model: &dyn WindowModel) -> Result<(PathBuf, Frames)> {
    let (file, input) = match &opts.input {
        Some(path) if path.as_os_str() == "-" => {
            let stdin: Box<dyn std::io::Read> = match opts.graph_timeout_ms {
                Some(ms) => Box::new(crate::data::live::IdleEnds::new(
                    std::io::stdin(),
                    Duration::from_millis(ms),
                )),
                None => Box::new(std::io::stdin().lock()),
            };
            (PathBuf::from("<stdin>"), stdin)
        }
        Some(path) => {
            let f = std::fs::File::open(path)
                .with_context(|| format!("cannot open {}", path.display()))?;
            (path.clone(), Box::new(f) as Box<dyn std::io::Read>)
        }
        None => (PathBuf::from("<ros2>"), ros2_view(opts, model)?),
    };
    let camera = model.checkpoint().card.config.camera()?;
    let limits = model.checkpoint().card.config.data.limits();
    let reader =
        CanonicalReader::new(input, &file, LabelPolicy::Optional, camera.as_ref(), limits)?;
    Ok((file, reader))
}

/// This robot's view from ROS 2 topics.
#[cfg(feature = "ros2")]
fn ros2_view(opts: &RobotOptions, model: &dyn WindowModel) -> Result<Box<dyn std::io::Read>> {
    if opts.fps > 0.0 || opts.graph_timeout_ms.is_some() {
        bail!(
            "--fps and --graph-timeout-ms pace a replay; with --ros2 frames come as they are published and each message is a whole frame"
        );
    }
    let (pose_dim, feat_dim) = model.input_widths();
    if feat_dim > 0 {
        bail!(
            "this run's nodes carry {feat_dim} feature values (feat_*), which a Detection3DArray does not: --ros2 needs a run trained without node features"
        );
    }
    let card = &model.checkpoint().card;
    let view = crate::ros2::view::Model {
        robot: &opts.robot,
        anchor: &card.config.data.anchor,
        pose_dim,
        max_nodes: card.config.data.max_nodes,
        config: &card.config.ros2,
    };
    let (rows, _stop) = crate::ros2::view::rows(&opts.ros2, &view)?;
    Ok(Box::new(rows))
}

#[cfg(not(feature = "ros2"))]
fn ros2_view(_: &RobotOptions, _: &dyn WindowModel) -> Result<Box<dyn std::io::Read>> {
    bail!("--input is required (this build has no ROS 2 input: the `ros2` feature)")
}

impl<'m> Runtime<'m> {
    /// Joins the scene's zenoh session as robot `slot` of `model`.
    fn connect(model: &'m dyn WindowModel, slot: usize, opts: &RobotOptions) -> Result<Self> {
        let config = zenoh_config(opts, model.robots().names())?;
        eprintln!(
            "hoi robot {}: {}",
            opts.robot,
            crate::zenoh_config::describe(&config)
        );
        let session = zenoh::open(config)
            .wait()
            .map_err(|e| anyhow!("cannot open a zenoh session: {e}"))?;
        let inbox = std::sync::Arc::new(super::inbox::Inbox::new(model.robots().names()));
        let sink = inbox.clone();
        let subscriber = session
            .declare_subscriber(format!("hoi/{}/**", opts.scene))
            .callback(move |sample| {
                sink.put(
                    sample.key_expr().as_str(),
                    sample.payload().to_bytes().into_owned(),
                )
            })
            .wait()
            .map_err(|e| anyhow!("zenoh subscribe: {e}"))?;
        Ok(Runtime {
            #[cfg(all(feature = "ros2", feature = "robot"))]
            answer_topic: crate::ros2::view::ConsensusTopic::start(
                &opts.ros2,
                &model.checkpoint().card.config.ros2,
            )?,
            model_id: model.id(),
            model,
            me: opts.robot.clone(),
            slot,
            session,
            _subscriber: subscriber,
            inbox,
            scene: opts.scene.clone(),
            timeout: Duration::from_millis(opts.timeout_ms),
            peers: HashMap::new(),
            tracks: HashMap::new(),
            dropped: Dropped::default(),
            received: 0,
            last_hello: Instant::now(),
            said: Vec::new(),
            answers: model.views().contains(&slot),
            max_lag: opts.max_lag_frames,
            max_skew_ms: opts.max_clock_skew_ms,
            finished: Default::default(),
            heard: 0,
            evicted: 0,
            late: Default::default(),
        })
    }

    /// Hears every other robot (or gives up after `startup`) before the first
    /// frame, and says which stayed silent.
    fn wait_for_fleet(&mut self, startup: Duration) -> Result<()> {
        // Hear every other robot (or give up after --startup-ms) before the first frame.
        let start = Instant::now();
        while start.elapsed() < startup && self.others().iter().any(|r| !self.alive(r)) {
            self.send("status", Body::Hello)?;
            self.receive(Duration::from_millis(50))?;
        }
        let silent: Vec<String> = self
            .others()
            .into_iter()
            .filter(|r| !self.alive(r))
            .collect();
        if !silent.is_empty() {
            eprintln!(
                "warning: not heard from {} within --startup-ms {}: answering without {} until {} (check that {} with the same --run and --scene, and that --connect / --listen link the robots)",
                silent.join(", "),
                startup.as_millis(),
                if silent.len() == 1 {
                    "its view"
                } else {
                    "their views"
                },
                if silent.len() == 1 {
                    "it speaks"
                } else {
                    "they speak"
                },
                if silent.len() == 1 {
                    "it runs"
                } else {
                    "they run"
                },
            );
        }
        Ok(())
    }

    /// Reads frames and ticks each as it completes: the samples it saw, in order.
    fn replay(
        &mut self,
        mut reader: Frames,
        file: &std::path::Path,
        opts: &RobotOptions,
    ) -> Result<Vec<String>> {
        let limits = self.model.checkpoint().card.config.data.limits();
        let mut stdout = std::io::stdout().lock();
        // The tick being read: its (sample, frame) and this robot's rows of it.
        let mut tick: Option<(String, u64, Option<Graph>)> = None;
        let mut samples: Vec<String> = Vec::new();
        let mut frame_order = crate::data::FrameOrder::default();
        let pace = (opts.fps > 0.0).then(|| Duration::from_secs_f64(1.0 / opts.fps));
        let mut next_frame_at = Instant::now();
        // The frame an end mark closed: its rows may not come back.
        let mut closed: Option<(String, u64)> = None;
        // Whether the input has any row of this robot, and (a few of) the
        // robots it has, for the warning when it has none.
        let mut own_rows = 0usize;
        let mut robots_seen = std::collections::BTreeSet::new();
        loop {
            // An end mark (an empty line, or --graph-timeout-ms of silence) says
            // the frame is complete: it is published and answered now.
            let (row, mark) = match reader.next_item()? {
                Some(crate::data::Item::Row(r)) => (Some(r), false),
                Some(crate::data::Item::GraphEnd) => (None, true),
                None => (None, false),
            };
            if mark && tick.is_none() {
                continue;
            }
            let same = !mark
                && matches!((&tick, &row), (Some((s, f, _)), Some(r)) if *s == r.sample && *f == r.frame);
            if !same && let Some((sample, frame, own)) = tick.take() {
                if let Some(p) = pace {
                    // Listen while waiting for the next frame: a queue drained
                    // between frames is one a flood cannot fill.
                    let now = Instant::now();
                    if next_frame_at > now {
                        self.receive(next_frame_at - now)?;
                    }
                    next_frame_at = Instant::now().max(next_frame_at) + p;
                }
                if samples.last() != Some(&sample) {
                    if let Some(prev) = samples.last().cloned() {
                        self.send(
                            "status",
                            Body::Done {
                                sample: prev.clone(),
                            },
                        )?;
                        self.finish_sample(prev);
                    }
                    samples.push(sample.clone());
                }
                self.tick(&sample, frame, own.as_ref(), &mut stdout, file)?;
                if mark {
                    closed = Some((sample, frame));
                }
            }
            if mark {
                continue;
            }
            let Some(r) = row else { break };
            if closed
                .as_ref()
                .is_some_and(|(s, f)| *s == r.sample && *f == r.frame)
            {
                anyhow::bail!(
                    "{}:{}: a row of frame {} of sample {:?} after that frame's end (an empty line, or --graph-timeout-ms): a frame's rows come before its end",
                    file.display(),
                    r.node.line,
                    r.frame,
                    r.sample
                );
            }
            // Frames never go back within a sample: the clock (and `Done`) rely on it.
            frame_order.check(&r.sample, r.frame, r.node.line, file)?;
            let t = tick.get_or_insert_with(|| (r.sample.clone(), r.frame, None));
            if robots_seen.len() < 16 {
                robots_seen.insert(r.robot.clone());
            }
            if r.robot == opts.robot {
                own_rows += 1;
                let own = t.2.get_or_insert_with(|| Graph {
                    sample: r.sample,
                    frame: r.frame,
                    robot: r.robot,
                    label: None,
                    nodes: Vec::new(),
                });
                crate::data::room_for_a_node(own, limits, file, r.node.line)?;
                own.nodes.push(r.node);
            }
        }
        if own_rows == 0 && !samples.is_empty() {
            let seen: Vec<String> = robots_seen.into_iter().map(|r| format!("{r:?}")).collect();
            eprintln!(
                "warning: {} has no row of robot {:?} (its robot column names {}): this robot saw nothing and published no view; check --robot, or give it its own rows",
                file.display(),
                opts.robot,
                seen.join(", ")
            );
        }
        Ok(samples)
    }

    /// Says `Done` for every sample, warns of robots never heard, prints the
    /// counters and closes the session.
    fn close(mut self, samples: &[String]) -> Result<()> {
        for s in samples {
            self.send("status", Body::Done { sample: s.clone() })?;
        }
        // Let the last messages reach the others before the session closes.
        self.receive(Duration::from_millis(100))?;
        let never: Vec<String> = self
            .others()
            .into_iter()
            .filter(|r| self.peers.get(r).is_none_or(|p| p.last_heard.is_none()))
            .collect();
        if !never.is_empty() {
            eprintln!(
                "warning: never heard from {}: every answer was made without {}",
                never.join(", "),
                if never.len() == 1 {
                    "its view"
                } else {
                    "their views"
                }
            );
        }
        eprintln!(
            "{}",
            json!({"robot": self.me, "status": {"received": self.received, "dropped": self.dropped, "dropped_total": self.dropped.total(), "evicted_samples": self.evicted, "peak_rss_mb": crate::device::peak_rss_mb().map(round1)}})
        );
        let Runtime { session, .. } = self;
        session
            .close()
            .wait()
            .map_err(|e| anyhow!("zenoh close: {e}"))?;
        Ok(())
    }
}

fn round1(v: f64) -> f64 {
    (v * 10.0).round() / 10.0
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A `--zenoh-config` file that names only its endpoints keeps hoi's safe
    /// defaults (zenoh's own reading of the file would turn multicast
    /// scouting back on and accept 1 GiB messages); a key it sets wins.
    #[test]
    fn a_zenoh_config_file_goes_over_the_safe_defaults() {
        let dir = crate::testutil::tempdir();
        let file = dir.path().join("z.json5");
        std::fs::write(
            &file,
            "{ connect: { endpoints: [\"tcp/127.0.0.1:7447\"] }, transport: { link: { tx: { batch_size: 8192 } } } }",
        )
        .unwrap();
        // `hoi robot --run r --robot r0 --input replay.csv --zenoh-config FILE`.
        let opts = RobotOptions {
            run: "r".into(),
            robot: "r0".into(),
            input: Some("replay.csv".into()),
            #[cfg(feature = "ros2")]
            ros2: Default::default(),
            scene: "factory".into(),
            zenoh_config: Some(file.clone()),
            tls: None,
            insecure: false,
            mode: Mode::Peer,
            listen: Vec::new(),
            connect: Vec::new(),
            timeout_ms: 500,
            startup_ms: 5000,
            max_lag_frames: 90,
            max_clock_skew_ms: 30_000,
            graph_timeout_ms: None,
            fps: 0.0,
            checkpoint: "best".into(),
        };
        let config = zenoh_config(&opts, &[]).unwrap();
        assert_eq!(
            crate::zenoh_config::describe(&config),
            format!(
                "zenoh peer, listening on [\"tcp/127.0.0.1:0\"], connecting to [\"tcp/127.0.0.1:7447\"], multicast scouting off, messages up to {MAX_ZENOH_MESSAGE} bytes"
            )
        );
        assert_eq!(
            config.get_json("transport/link/tx/batch_size").unwrap(),
            "8192"
        );
        std::fs::write(&file, "{ scouting: { multicast: { enabled: true } } }").unwrap();
        let config = zenoh_config(&opts, &[]).unwrap();
        assert!(crate::zenoh_config::describe(&config).contains("multicast scouting on"));
        std::fs::write(&file, "{ connect: ").unwrap();
        let e = zenoh_config(&opts, &[]).unwrap_err().to_string();
        assert!(
            e.contains("z.json5: not a zenoh configuration (JSON5)"),
            "{e}"
        );
    }

    #[test]
    fn a_message_is_held_to_the_latest_deadline_up_to_its_frame() {
        let t = Instant::now();
        let ms = Duration::from_millis;
        let track = Track {
            deadlines: BTreeMap::from([(3, t + ms(10)), (6, t + ms(20))]),
            ..Track::default()
        };
        // Before any frame this robot ticked: nothing to be in time for.
        assert!(!track.in_time(2, t));
        // Its own frame's deadline, to the instant.
        assert!(track.in_time(3, t + ms(10)));
        assert!(!track.in_time(3, t + ms(11)));
        // A frame this robot skipped: the one before it.
        assert!(track.in_time(4, t + ms(10)));
        assert!(!track.in_time(5, t + ms(15)));
        // Ahead of this robot's clock: its latest deadline.
        assert!(track.in_time(9, t + ms(20)));
        assert!(!track.in_time(9, t + ms(21)));
    }
}
