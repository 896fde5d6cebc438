//! The ROS 2 messages hoi reads and writes, field for field as their `.msg`
//! files declare them (vision_msgs 4.x, the version of Humble and later), so
//! that serde and CDR lay them out as a ROS 2 node does. One definition serves
//! the bag importer, the recorder and the node: a bag's bytes are decoded by
//! [`from_cdr`] with the same CDR implementation (`cdr-encoding`, RustDDS's)
//! that decodes them off the wire.
//!
//! CDR as ROS 2 sends it (XCDR1): a 4-byte encapsulation header saying the byte
//! order, then each field aligned to its own size counted from the end of that
//! header; strings carry their length with the terminating NUL, sequences a
//! 32-bit count, fixed arrays nothing. A count cannot make the decoder
//! allocate past the message: elements are read one by one until the bytes
//! run out.

use anyhow::{Result, bail};
use serde::de::{DeserializeOwned, Deserializer, SeqAccess, Visitor};
use serde::ser::{SerializeTuple, Serializer};
use serde::{Deserialize, Serialize};

/// The ROS 2 type names, as `ros2 topic info` and bags print them.
pub const DETECTIONS: &str = "vision_msgs/msg/Detection3DArray";
pub const STRING: &str = "std_msgs/msg/String";
pub const CLASSIFICATION: &str = "vision_msgs/msg/Classification";
pub const DIAGNOSTIC_ARRAY: &str = "diagnostic_msgs/msg/DiagnosticArray";

/// builtin_interfaces/Time.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Time {
    pub sec: i32,
    pub nanosec: u32,
}

/// std_msgs/Header.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Header {
    pub stamp: Time,
    pub frame_id: String,
}

/// geometry_msgs/Point (and Vector3, which has the same fields).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Point {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

/// geometry_msgs/Quaternion.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Quaternion {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub w: f64,
}

/// geometry_msgs/Pose.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    pub position: Point,
    pub orientation: Quaternion,
}

/// geometry_msgs/PoseWithCovariance.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct PoseWithCovariance {
    pub pose: Pose,
    pub covariance: Covariance,
}

/// `float64[36]`: a fixed array, so no count on the wire. serde derives
/// arrays up to 32 elements only, hence the hand-written tuple of 36.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Covariance(pub [f64; 36]);

impl Default for Covariance {
    fn default() -> Self {
        Self([0.0; 36])
    }
}

impl Serialize for Covariance {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut t = s.serialize_tuple(36)?;
        for v in &self.0 {
            t.serialize_element(v)?;
        }
        t.end()
    }
}

impl<'de> Deserialize<'de> for Covariance {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct Values;
        impl<'de> Visitor<'de> for Values {
            type Value = Covariance;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("36 float64 values")
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Covariance, A::Error> {
                let mut out = [0.0; 36];
                for (i, v) in out.iter_mut().enumerate() {
                    *v = seq
                        .next_element()?
                        .ok_or_else(|| serde::de::Error::invalid_length(i, &self))?;
                }
                Ok(Covariance(out))
            }
        }
        d.deserialize_tuple(36, Values)
    }
}

/// vision_msgs/ObjectHypothesis.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ObjectHypothesis {
    pub class_id: String,
    pub score: f64,
}

/// vision_msgs/ObjectHypothesisWithPose.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ObjectHypothesisWithPose {
    pub hypothesis: ObjectHypothesis,
    pub pose: PoseWithCovariance,
}

/// vision_msgs/BoundingBox3D.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct BoundingBox3D {
    pub center: Pose,
    pub size: Point,
}

/// vision_msgs/Detection3D.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Detection3D {
    pub header: Header,
    pub results: Vec<ObjectHypothesisWithPose>,
    pub bbox: BoundingBox3D,
    pub id: String,
}

/// vision_msgs/Detection3DArray: one observation, one graph.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Detection3DArray {
    pub header: Header,
    pub detections: Vec<Detection3D>,
}

/// vision_msgs/Classification: what `hoi ros2` answers, one hypothesis per
/// label with its probability.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Classification {
    pub header: Header,
    pub results: Vec<ObjectHypothesis>,
}

/// diagnostic_msgs/KeyValue.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct KeyValue {
    pub key: String,
    pub value: String,
}

/// diagnostic_msgs/DiagnosticStatus: `level` 0 OK, 1 WARN, 2 ERROR, 3 STALE.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct DiagnosticStatus {
    pub level: u8,
    pub name: String,
    pub message: String,
    pub hardware_id: String,
    pub values: Vec<KeyValue>,
}

/// diagnostic_msgs/DiagnosticArray: what `/diagnostics` carries.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct DiagnosticArray {
    pub header: Header,
    pub status: Vec<DiagnosticStatus>,
}

impl Time {
    /// Now, as a ROS stamp.
    pub fn now() -> Self {
        let d = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap_or_default();
        Self {
            sec: d.as_secs().min(i32::MAX as u64) as i32,
            nanosec: d.subsec_nanos(),
        }
    }

    /// `sec.nanosec` with nine digits, as a sample name: one per message.
    pub fn label(&self) -> String {
        format!("{}.{:09}", self.sec, self.nanosec)
    }
}

/// A message as a bag stores it (the encapsulation header, then CDR).
pub fn from_cdr<T: DeserializeOwned>(message: &[u8]) -> Result<T> {
    let Some((header, body)) = message.split_at_checked(4) else {
        bail!("{} bytes, shorter than a CDR header", message.len());
    };
    let decoded = match header[..2] {
        [0x00, 0x00] => cdr_encoding::from_bytes::<T, byteorder::BigEndian>(body),
        [0x00, 0x01] => cdr_encoding::from_bytes::<T, byteorder::LittleEndian>(body),
        [a, b] => bail!(
            "CDR encapsulation {:#06x}: expected plain CDR (0x0000 or 0x0001)",
            u16::from_be_bytes([a, b])
        ),
        _ => unreachable!("two bytes"),
    };
    match decoded {
        Ok((value, _)) => Ok(value),
        Err(e) => bail!("not CDR of this message: {e}"),
    }
}

/// `value` as a bag stores it: little-endian CDR after its header.
pub fn to_cdr<T: Serialize>(value: &T) -> Result<Vec<u8>> {
    let mut out = vec![0x00, 0x01, 0x00, 0x00];
    out.extend(cdr_encoding::to_vec::<T, byteorder::LittleEndian>(value)?);
    Ok(out)
}

/// A Classification's `results` as hoi publishes them (`hoi ros2`, `hoi robot
/// --answer-topic`): one hypothesis per label, highest first, behind an
/// `unknown` of score 0 when the run's threshold says so, so that
/// `results[0].class_id` is always the answer.
pub fn hypotheses(labels: &[String], p: &[f32], threshold: f64) -> Vec<ObjectHypothesis> {
    let mut results: Vec<ObjectHypothesis> = labels
        .iter()
        .zip(p)
        .map(|(l, &v)| ObjectHypothesis {
            class_id: l.clone(),
            score: f64::from(v),
        })
        .collect();
    results.sort_by(|a, b| b.score.total_cmp(&a.score));
    let answer = crate::report::answer(labels, p, threshold);
    if results.first().is_none_or(|r| r.class_id != answer) {
        results.insert(
            0,
            ObjectHypothesis {
                class_id: answer.to_string(),
                score: 0.0,
            },
        );
    }
    results
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_first_hypothesis_is_the_answer() {
        let labels = vec!["eat".to_string(), "read".to_string()];
        let sure = hypotheses(&labels, &[0.2, 0.8], 0.5);
        assert_eq!(sure.len(), 2);
        assert_eq!(sure[0].class_id, "read");
        assert!((sure[0].score - 0.8).abs() < 1e-7);
        let unsure = hypotheses(&labels, &[0.45, 0.55], 0.6);
        assert_eq!(unsure[0].class_id, "unknown");
        assert_eq!(unsure[0].score, 0.0);
        assert_eq!(unsure.len(), 3);
    }

    fn sample() -> Detection3DArray {
        let mut pose = PoseWithCovariance::default();
        pose.covariance.0[35] = 9.0;
        Detection3DArray {
            header: Header {
                stamp: Time {
                    sec: 12,
                    nanosec: 5,
                },
                frame_id: "camera".into(),
            },
            detections: vec![Detection3D {
                results: vec![ObjectHypothesisWithPose {
                    hypothesis: ObjectHypothesis {
                        class_id: "cup".into(),
                        score: 0.5,
                    },
                    pose,
                }],
                bbox: BoundingBox3D {
                    center: Pose {
                        position: Point {
                            x: 1.0,
                            y: -2.0,
                            z: 0.25,
                        },
                        ..Pose::default()
                    },
                    ..BoundingBox3D::default()
                },
                id: "7".into(),
                ..Detection3D::default()
            }],
        }
    }

    /// The layout the .msg files give: a hand-computed size and offsets for
    /// one detection (a layout error shifts every later field).
    #[test]
    fn the_wire_layout_is_the_ros_one() {
        let bytes = to_cdr(&sample()).unwrap();
        // header: sec 0, nanosec 4, "camera\0" counted at 8, its bytes
        // 12..19; the detections count at 20; the detection's header 24..37
        // ("" + NUL); the results count at 40, "cup\0" counted at 44; the
        // score aligned to 8 at 56; the pose's 7 doubles from 64, its
        // covariance from 120 (the last at 400); the box centre's x at 408.
        let body = &bytes[4..];
        assert_eq!(&body[8..12], &7u32.to_le_bytes());
        assert_eq!(&body[20..24], &1u32.to_le_bytes());
        assert_eq!(&body[44..48], &4u32.to_le_bytes());
        assert_eq!(&body[56..64], &0.5f64.to_le_bytes());
        assert_eq!(&body[400..408], &9.0f64.to_le_bytes());
        assert_eq!(&body[408..416], &1.0f64.to_le_bytes());
        assert_eq!(from_cdr::<Detection3DArray>(&bytes).unwrap(), sample());
    }

    #[test]
    fn big_endian_and_bad_headers() {
        let mut be = vec![0x00, 0x00, 0x00, 0x00];
        be.extend(cdr_encoding::to_vec::<_, byteorder::BigEndian>(&sample()).unwrap());
        assert_eq!(from_cdr::<Detection3DArray>(&be).unwrap(), sample());
        let err = from_cdr::<Detection3DArray>(&[0, 7, 0, 0, 1]).unwrap_err();
        assert!(err.to_string().contains("0x0007"), "{err}");
        assert!(from_cdr::<Detection3DArray>(&[0, 1]).is_err());
    }

    /// A count of 2^32 - 1 detections in a short message is an error, not an
    /// allocation.
    #[test]
    fn a_lying_count_is_an_error() {
        let mut bytes = to_cdr(&sample()).unwrap();
        bytes[4 + 20..4 + 24].copy_from_slice(&u32::MAX.to_le_bytes());
        assert!(from_cdr::<Detection3DArray>(&bytes).is_err());
        let truncated = &to_cdr(&sample()).unwrap()[..100];
        assert!(from_cdr::<Detection3DArray>(truncated).is_err());
    }
}
