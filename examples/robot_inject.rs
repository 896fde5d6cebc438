//! Test support, not part of hoi: a hostile member of a `hoi robot` fleet,
//! which tests/robot.rs runs (`target/<profile>/examples/robot_inject`, built
//! by `cargo test` or, for `cargo test --test robot`, by the test itself).
//! It publishes malformed messages, floods, a slow loris and an echo of
//! another robot's views, as a robot of the model that `--run` names would.
//! It was the hidden `hoi __robot-inject` and is kept out of the shipped
//! binary.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use anyhow::{Result, anyhow};
use clap::Parser;
use hoi::config::Backend;
use hoi::models::windows::WindowModel;
use hoi::serve::robot::wire::{self, Body, Message, WIRE_VERSION};
use zenoh::Wait;

fn main() -> ExitCode {
    // It reads the robot run's checkpoint, whose card holds a config.
    hoi::models::install();
    match inject(&InjectOptions::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// Publish malformed messages to a fleet (test support for tests/robot.rs).
#[derive(Debug, Clone, Parser)]
#[command(name = "robot_inject")]
struct InjectOptions {
    #[arg(long)]
    connect: Vec<String>,
    #[arg(long, default_value = "factory")]
    scene: String,
    /// The run whose model id well-formed messages carry.
    #[arg(long)]
    run: PathBuf,
    /// A robot id the model knows.
    #[arg(long)]
    robot: String,
    /// How many rounds of the malformed set to send.
    #[arg(long, default_value_t = 1)]
    rounds: usize,
    /// Then this many well-formed embeddings and predictions, as fast as
    /// zenoh takes them, each for another (sample, frame): a flood.
    #[arg(long, default_value_t = 0)]
    flood: usize,
    /// Then a slow loris: only a `Hello` every this many ms (staying alive,
    /// never answering a frame), for `--loris-for-ms`.
    #[arg(long, default_value_t = 0)]
    loris_ms: u64,
    #[arg(long, default_value_t = 0)]
    loris_for_ms: u64,
    /// Then, for `--echo-for-ms`, a robot that sends its view (nothing seen,
    /// not abstaining) of every frame robot `--echo-views-of` shares, and its
    /// `Done` of each sample, at once, and never a prediction.
    #[arg(long)]
    echo_views_of: Option<String>,
    #[arg(long, default_value_t = 0)]
    echo_for_ms: u64,
}

/// Sends one message of each malformed kind per round, 300 ms apart: garbage
/// bytes, an oversized payload, another wire version, another model, a wrong
/// embedding length, an unknown robot and a robot speaking on another's key.
/// Seven per round.
fn inject(opts: &InjectOptions) -> Result<()> {
    let model = hoi::models::load(&opts.run, "best", Backend::Flex)?.into_windows("hoi robot")?;
    let other = model
        .robots()
        .names()
        .iter()
        .find(|r| **r != opts.robot)
        .cloned()
        .unwrap_or_default();
    let injector = Injector {
        session: inject_session(&opts.connect)?,
        model_id: model.id(),
        robot: opts.robot.clone(),
    };
    let key = format!("hoi/{}/embedding/{}", opts.scene, opts.robot);
    for round in 0..opts.rounds {
        if round > 0 {
            std::thread::sleep(Duration::from_millis(300));
        }
        for p in injector.malformed(&other) {
            injector.put(&key, p)?;
        }
    }
    // The flood: 1000 samples × frames, alternating embeddings and predictions,
    // well formed and from a robot of the fleet, on its own key.
    let (width, classes) = (model.embedding_width(), model.labels().len());
    let prediction_key = format!("hoi/{}/prediction/{}", opts.scene, opts.robot);
    for i in 0..opts.flood {
        let sample = format!("flood{}", i % 1000);
        let frame = (i / 1000) as u64;
        let (key, body) = if i % 2 == 0 {
            (
                &key,
                Body::Embedding {
                    sample,
                    frame,
                    embedding: Some(vec![0.5; width]),
                    abstains: false,
                },
            )
        } else {
            (
                &prediction_key,
                Body::Prediction {
                    sample,
                    frame,
                    probabilities: vec![1.0 / classes as f32; classes],
                },
            )
        };
        injector.put(key, wire::encode(&injector.message(body)))?;
    }
    if opts.loris_ms > 0 {
        let status_key = format!("hoi/{}/status/{}", opts.scene, opts.robot);
        let hello = wire::encode(&injector.message(Body::Hello));
        let start = Instant::now();
        while start.elapsed() < Duration::from_millis(opts.loris_for_ms) {
            injector.put(&status_key, hello.clone())?;
            std::thread::sleep(Duration::from_millis(opts.loris_ms));
        }
    }
    if let Some(of) = &opts.echo_views_of {
        injector.echo_views(
            &opts.scene,
            &*model,
            of,
            Duration::from_millis(opts.echo_for_ms),
        )?;
    }
    std::thread::sleep(Duration::from_millis(300));
    injector
        .session
        .close()
        .wait()
        .map_err(|e| anyhow!("{e}"))?;
    Ok(())
}

/// A zenoh session on loopback connected to `connect`, once every endpoint
/// answered (up to 10 s) and the robots' subscriptions had a moment to
/// reach it.
fn inject_session(connect: &[String]) -> Result<zenoh::Session> {
    let mut c = zenoh::Config::default();
    c.insert_json5("scouting/multicast/enabled", "false")
        .map_err(|e| anyhow!("{e}"))?;
    c.insert_json5("listen/endpoints", "[\"tcp/127.0.0.1:0\"]")
        .map_err(|e| anyhow!("{e}"))?;
    c.insert_json5("connect/endpoints", &serde_json::to_string(connect)?)
        .map_err(|e| anyhow!("{e}"))?;
    let session = zenoh::open(c).wait().map_err(|e| anyhow!("{e}"))?;
    let start = Instant::now();
    while session.info().peers_zid().wait().count() < connect.len()
        && start.elapsed() < Duration::from_secs(10)
    {
        std::thread::sleep(Duration::from_millis(50));
    }
    std::thread::sleep(Duration::from_millis(300));
    Ok(session)
}

/// Puts messages as one robot of a model would.
struct Injector {
    session: zenoh::Session,
    model_id: String,
    robot: String,
}

impl Injector {
    fn message(&self, body: Body) -> Message {
        Message {
            version: WIRE_VERSION,
            model: self.model_id.clone(),
            robot: self.robot.clone(),
            timestamp_ms: now_ms(),
            body,
        }
    }

    /// For `length`: an empty view of each (sample, frame) robot `of`
    /// shares, and `Done` when it is done with a sample, at once; no
    /// prediction.
    fn echo_views(
        &self,
        scene: &str,
        model: &dyn WindowModel,
        of: &str,
        length: Duration,
    ) -> Result<()> {
        let views = self
            .session
            .declare_subscriber(format!("hoi/{scene}/*/{of}"))
            .wait()
            .map_err(|e| anyhow!("zenoh subscribe: {e}"))?;
        let expect = hoi::serve::robot::expect(&self.model_id, model);
        let key = format!("hoi/{scene}/embedding/{}", self.robot);
        let status = format!("hoi/{scene}/status/{}", self.robot);
        let hello = wire::encode(&self.message(Body::Hello));
        let start = Instant::now();
        let mut last_hello: Option<Instant> = None;
        while let Some(left) = length.checked_sub(start.elapsed()) {
            // Alive throughout, as a robot is.
            if last_hello.is_none_or(|t| t.elapsed() > Duration::from_millis(100)) {
                self.put(&status, hello.clone())?;
                last_hello = Some(Instant::now());
            }
            let Ok(Some(heard)) = views.recv_timeout(left.min(Duration::from_millis(100))) else {
                continue;
            };
            let Ok(m) = wire::decode(&heard.payload().to_bytes(), &expect) else {
                continue;
            };
            match m.body {
                Body::Embedding { sample, frame, .. } => {
                    let body = Body::Embedding {
                        sample,
                        frame,
                        embedding: None,
                        abstains: false,
                    };
                    self.put(&key, wire::encode(&self.message(body)))?;
                }
                done @ Body::Done { .. } => {
                    self.put(&status, wire::encode(&self.message(done)))?;
                }
                _ => {}
            }
        }
        Ok(())
    }

    fn put(&self, key: &str, payload: Vec<u8>) -> Result<()> {
        self.session
            .put(key, payload)
            .wait()
            .map_err(|e| anyhow!("zenoh put: {e}"))
    }

    /// One of each message a robot must refuse: not CBOR, too large, another
    /// wire version or model, the wrong embedding width, an unknown robot,
    /// a known robot (`other`) on this robot's key, and a stale stamp.
    fn malformed(&self, other: &str) -> Vec<Vec<u8>> {
        let good = |f: &dyn Fn(&mut Message)| {
            let mut m = self.message(Body::Embedding {
                sample: "injected".into(),
                frame: 0,
                embedding: Some(vec![0.0; 1]),
                abstains: false,
            });
            f(&mut m);
            wire::encode(&m)
        };
        vec![
            b"\xff\xfe not cbor at all".to_vec(),
            vec![0u8; wire::MAX_PAYLOAD + 1],
            good(&|m| m.version = WIRE_VERSION + 1),
            good(&|m| m.model = "another-model".into()),
            good(&|_| {}), // an embedding of length 1: the wrong dimension
            good(&|m| m.robot = "not-a-robot".into()),
            // Well formed, from a robot the model knows, on another's key.
            good(&|m| {
                m.robot = other.to_string();
                m.body = Body::Hello;
            }),
            // Well formed and on its own key, but stamped in 1970: a replay.
            good(&|m| {
                m.timestamp_ms = 0;
                m.body = Body::Hello;
            }),
        ]
    }
}

fn now_ms() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() as u64)
}
