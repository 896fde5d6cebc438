//! The messages robots exchange: versioned, compact (CBOR through serde), and
//! checked on arrival. A message with another version or model id, the wrong
//! dimension, an unknown sender, too many bytes or undecodable bytes is dropped
//! and counted, never trusted and never a crash; so is a prediction that is
//! not a probability vector, which would otherwise outvote every honest robot
//! in the consensus (a vote of `[1e30, 0, 0, 0]` is one mean's whole weight).

use serde::{Deserialize, Serialize};

/// Bumped when a change would make older robots misread a message.
pub const WIRE_VERSION: u16 = 1;
/// Larger payloads are dropped before decoding (a 128-value embedding is ~600 B).
pub const MAX_PAYLOAD: usize = 64 * 1024;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Message {
    pub version: u16,
    /// The sender's model id (`WindowModel::id`): robots only fuse what the
    /// same weights computed.
    pub model: String,
    pub robot: String,
    /// Milliseconds since the Unix epoch at the sender.
    pub timestamp_ms: u64,
    pub body: Body,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Body {
    /// Still here (sent while waiting, so that the others know it is alive).
    Hello,
    /// The sender's view of `frame`: its GCN embedding, or `None` when it did not
    /// see the worker. It also says the sender is done with earlier frames.
    Embedding {
        sample: String,
        frame: u64,
        embedding: Option<Vec<f32>>,
        /// The sender will send no prediction for `frame` (it does not answer
        /// for its view, or has had no rows of the sample yet), so nobody
        /// waits for one. Absent from older robots' messages (then `false`:
        /// the others wait as before), and ignored by them, so the wire
        /// version stays.
        #[serde(default)]
        abstains: bool,
    },
    /// The sender's own prediction for `frame` (the consensus input).
    Prediction {
        sample: String,
        frame: u64,
        probabilities: Vec<f32>,
    },
    /// The sender has no more frames of `sample`.
    Done { sample: String },
}

/// Why a message was dropped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Drop {
    Oversized,
    Undecodable,
    Version,
    Model,
    Dimension,
    /// A prediction that is not a probability vector (finite values in
    /// [0, 1] summing to 1 within [`PROBABILITY_SUM_TOLERANCE`]), or an
    /// embedding with a value beyond the model card's feature bound.
    Range,
    UnknownRobot,
    Sender,
    Window,
    /// Stamped further from the receiver's clock than it allows: recorded
    /// traffic sent again, or a sender whose clock is off.
    Stale,
}

/// How far from 1 a prediction's probabilities may sum: a softmax in f32
/// sums to 1 within a few 1e-7 per class; 1e-3 leaves room for any honest
/// encoder and none for a vote that counts double.
pub const PROBABILITY_SUM_TOLERANCE: f64 = 1e-3;

/// Whether `p` is a probability vector (see [`Drop::Range`]).
pub fn is_probability_vector(p: &[f32]) -> bool {
    let sum: f64 = p.iter().map(|&v| f64::from(v)).sum();
    p.iter().all(|v| (0.0..=1.0).contains(v)) && (sum - 1.0).abs() <= PROBABILITY_SUM_TOLERANCE
}

/// Counts of dropped messages, by reason (the robot's status).
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct Dropped {
    pub oversized: u64,
    pub undecodable: u64,
    pub version: u64,
    pub model: u64,
    pub dimension: u64,
    /// Predictions that are not probability vectors.
    pub range: u64,
    pub unknown_robot: u64,
    /// The payload's robot is not the one its key expression names (a peer
    /// speaking for another robot): it would vote twice.
    pub sender: u64,
    /// Let go of by a full inbox queue (one per sender: a flood under one
    /// robot's name fills that robot's queue only).
    pub overflow: u64,
    /// About a frame outside the window this robot keeps (too far ahead of
    /// its clock, or beyond what a sample not yet ticked may hold), or about
    /// a sample it has finished: what bounds the memory a peer controls.
    pub window: u64,
    /// Stamped too far from the receiver's clock (`--max-clock-skew-ms`).
    pub stale: u64,
}

impl Dropped {
    pub fn count(&mut self, why: Drop) {
        let c = match why {
            Drop::Oversized => &mut self.oversized,
            Drop::Undecodable => &mut self.undecodable,
            Drop::Version => &mut self.version,
            Drop::Model => &mut self.model,
            Drop::Dimension => &mut self.dimension,
            Drop::Range => &mut self.range,
            Drop::UnknownRobot => &mut self.unknown_robot,
            Drop::Sender => &mut self.sender,
            Drop::Window => &mut self.window,
            Drop::Stale => &mut self.stale,
        };
        *c += 1;
    }

    pub fn total(&self) -> u64 {
        self.oversized
            + self.undecodable
            + self.version
            + self.model
            + self.dimension
            + self.range
            + self.unknown_robot
            + self.sender
            + self.window
            + self.stale
            + self.overflow
    }
}

pub fn encode(m: &Message) -> Vec<u8> {
    let mut out = Vec::new();
    ciborium::into_writer(m, &mut out).expect("a message always encodes");
    out
}

/// What a receiver expects of every message.
pub struct Expect<'a> {
    pub model: &'a str,
    pub robots: &'a [String],
    pub embedding: usize,
    pub classes: usize,
    /// The largest |value| an embedding may hold (the card's
    /// `feature_bound`); `None`: any finite value.
    pub max_feature: Option<f32>,
}

/// Decodes and checks one payload.
pub fn decode(bytes: &[u8], expect: &Expect) -> Result<Message, Drop> {
    if bytes.len() > MAX_PAYLOAD {
        return Err(Drop::Oversized);
    }
    // The version first, so that a newer layout is counted as such rather
    // than as garbage.
    #[derive(Deserialize)]
    struct Versioned {
        version: u16,
    }
    let v: Versioned = ciborium::from_reader(bytes).map_err(|_| Drop::Undecodable)?;
    if v.version != WIRE_VERSION {
        return Err(Drop::Version);
    }
    let m: Message = ciborium::from_reader(bytes).map_err(|_| Drop::Undecodable)?;
    if m.model != expect.model {
        return Err(Drop::Model);
    }
    if !expect.robots.contains(&m.robot) {
        return Err(Drop::UnknownRobot);
    }
    let ok = match &m.body {
        Body::Embedding {
            embedding: Some(e), ..
        } => e.len() == expect.embedding && e.iter().all(|x| x.is_finite()),
        Body::Prediction { probabilities, .. } => {
            probabilities.len() == expect.classes && probabilities.iter().all(|x| x.is_finite())
        }
        _ => true,
    };
    if !ok {
        return Err(Drop::Dimension);
    }
    if let Body::Prediction { probabilities, .. } = &m.body
        && !is_probability_vector(probabilities)
    {
        return Err(Drop::Range);
    }
    if let (
        Body::Embedding {
            embedding: Some(e), ..
        },
        Some(bound),
    ) = (&m.body, expect.max_feature)
        && e.iter().any(|x| x.abs() > bound)
    {
        return Err(Drop::Range);
    }
    Ok(m)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn expect() -> (Vec<String>, Message) {
        let robots = vec!["r0".to_string(), "r1".to_string()];
        let m = Message {
            version: WIRE_VERSION,
            model: "abc".into(),
            robot: "r1".into(),
            timestamp_ms: 5,
            body: Body::Embedding {
                sample: "s".into(),
                frame: 3,
                embedding: Some(vec![0.5; 4]),
                abstains: false,
            },
        };
        (robots, m)
    }

    /// What a receiver of `expect()`'s message checks it against.
    fn checks(robots: &[String]) -> Expect<'_> {
        Expect {
            model: "abc",
            robots,
            embedding: 4,
            classes: 2,
            max_feature: Some(10.0),
        }
    }

    #[test]
    fn round_trip_and_every_drop_reason() {
        let (robots, m) = expect();
        let e = checks(&robots);
        assert_eq!(decode(&encode(&m), &e), Ok(m.clone()));
        let with = |f: &dyn Fn(&mut Message)| {
            let mut x = m.clone();
            f(&mut x);
            decode(&encode(&x), &e)
        };
        assert_eq!(with(&|x| x.version = 9), Err(Drop::Version));
        assert_eq!(with(&|x| x.model = "other".into()), Err(Drop::Model));
        assert_eq!(with(&|x| x.robot = "r7".into()), Err(Drop::UnknownRobot));
        assert_eq!(
            with(&|x| x.body = Body::Embedding {
                sample: "s".into(),
                frame: 1,
                embedding: Some(vec![0.0; 3]),
                abstains: false,
            }),
            Err(Drop::Dimension)
        );
        assert_eq!(
            with(&|x| x.body = Body::Prediction {
                sample: "s".into(),
                frame: 1,
                probabilities: vec![f32::NAN, 0.5]
            }),
            Err(Drop::Dimension)
        );
        // Votes that would outweigh the honest robots: too large, negative,
        // or summing to more (or less) than 1.
        for probabilities in [
            vec![1e30, 0.0],
            vec![1.5, -0.5],
            vec![0.9, 0.9],
            vec![0.2, 0.2],
        ] {
            assert_eq!(
                with(&|x| x.body = Body::Prediction {
                    sample: "s".into(),
                    frame: 1,
                    probabilities: probabilities.clone()
                }),
                Err(Drop::Range),
                "{probabilities:?}"
            );
        }
        // An embedding beyond the card's bound (10 here): a view built to
        // outweigh the fleet's inside the GRU.
        let view = |v: f32| Body::Embedding {
            sample: "s".into(),
            frame: 1,
            embedding: Some(vec![0.5, -v, 0.0, 1.0]),
            abstains: false,
        };
        assert_eq!(with(&|x| x.body = view(1e30)), Err(Drop::Range));
        assert_eq!(with(&|x| x.body = view(10.5)), Err(Drop::Range));
        assert!(with(&|x| x.body = view(10.0)).is_ok());
        let fine = Body::Prediction {
            sample: "s".into(),
            frame: 1,
            probabilities: vec![0.3, 0.7000001],
        };
        assert!(with(&|x| x.body = fine.clone()).is_ok());
        assert_eq!(decode(b"\xff\x00garbage", &e), Err(Drop::Undecodable));
        assert_eq!(
            decode(&vec![0u8; MAX_PAYLOAD + 1], &e),
            Err(Drop::Oversized)
        );
        let bytes = encode(&m);
        assert_eq!(
            decode(&bytes[..bytes.len() / 2], &e),
            Err(Drop::Undecodable)
        );
    }

    #[test]
    fn an_embedding_message_is_compact() {
        let (_, mut m) = expect();
        m.body = Body::Embedding {
            sample: "q00000".into(),
            frame: 120,
            embedding: Some(vec![0.25; 128]),
            abstains: false,
        };
        // 128 f32 values and a few fields.
        assert!(encode(&m).len() < 128 * 5 + 64, "{}", encode(&m).len());
    }

    /// `abstains` keeps the wire version: an older robot's embedding (no
    /// such field) reads as `false`, and an older robot reads a newer
    /// message, the field ignored.
    #[test]
    fn abstains_is_compatible_both_ways() {
        #[derive(Serialize, Deserialize, Debug, PartialEq)]
        enum OldBody {
            Embedding {
                sample: String,
                frame: u64,
                embedding: Option<Vec<f32>>,
            },
        }
        #[derive(Serialize, Deserialize, Debug, PartialEq)]
        struct OldMessage {
            version: u16,
            model: String,
            robot: String,
            timestamp_ms: u64,
            body: OldBody,
        }
        let (robots, m) = expect();
        let e = checks(&robots);
        let old = OldMessage {
            version: WIRE_VERSION,
            model: m.model.clone(),
            robot: m.robot.clone(),
            timestamp_ms: m.timestamp_ms,
            body: OldBody::Embedding {
                sample: "s".into(),
                frame: 3,
                embedding: Some(vec![0.5; 4]),
            },
        };
        let mut bytes = Vec::new();
        ciborium::into_writer(&old, &mut bytes).unwrap();
        assert_eq!(
            decode(&bytes, &e),
            Ok(m.clone()),
            "an older robot's message"
        );
        let mut newer = m;
        newer.body = Body::Embedding {
            sample: "s".into(),
            frame: 3,
            embedding: Some(vec![0.5; 4]),
            abstains: true,
        };
        let read: OldMessage = ciborium::from_reader(&encode(&newer)[..]).unwrap();
        assert_eq!(read, old, "a newer message, read by an older robot");
    }

    /// The seed corpus of the `wire` fuzz target (fuzz/seeds/wire): one message
    /// of each kind, as the fuzz target's `Expect` accepts them.
    fn fuzz_seeds() -> Vec<(&'static str, Message)> {
        let m = |robot: &str, body| Message {
            version: WIRE_VERSION,
            model: "fuzz-model".into(),
            robot: robot.into(),
            timestamp_ms: 1_765_000_000_000,
            body,
        };
        let sample = || "q00007".to_string();
        vec![
            ("hello", m("r0", Body::Hello)),
            (
                "embedding",
                m(
                    "r1",
                    Body::Embedding {
                        sample: sample(),
                        frame: 42,
                        embedding: Some(vec![0.5, -1.25, 3.0, 0.0]),
                        abstains: false,
                    },
                ),
            ),
            (
                "nothing-seen",
                m(
                    "r2",
                    Body::Embedding {
                        sample: sample(),
                        frame: 43,
                        embedding: None,
                        abstains: true,
                    },
                ),
            ),
            (
                "prediction",
                m(
                    "r0",
                    Body::Prediction {
                        sample: sample(),
                        frame: 42,
                        probabilities: vec![0.7, 0.2, 0.1],
                    },
                ),
            ),
            ("done", m("r1", Body::Done { sample: sample() })),
        ]
    }

    /// The seeds in the repository are today's encodings of `fuzz_seeds()`
    /// (`HOI_WRITE_FUZZ_SEEDS=1 cargo test --release fuzz_seeds` rewrites them).
    #[test]
    fn fuzz_seeds_are_current_encodings() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/seeds/wire");
        let robots = ["r0", "r1", "r2"].map(String::from);
        let e = Expect {
            model: "fuzz-model",
            robots: &robots,
            embedding: 4,
            classes: 3,
            max_feature: None,
        };
        for (name, m) in fuzz_seeds() {
            let file = dir.join(format!("{name}.cbor"));
            if std::env::var_os("HOI_WRITE_FUZZ_SEEDS").is_some() {
                std::fs::create_dir_all(&dir).unwrap();
                std::fs::write(&file, encode(&m)).unwrap();
            }
            let bytes = std::fs::read(&file).unwrap_or_else(|e| panic!("{}: {e}", file.display()));
            assert_eq!(bytes, encode(&m), "{} is stale", file.display());
            assert_eq!(decode(&bytes, &e), Ok(m));
        }
    }
}
