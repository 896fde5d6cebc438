//! ROS 2 type hashes (`RIHS01_…`, REP 2011) of the messages hoi speaks,
//! computed from their `.msg` definitions as `rosidl_generator_type_description`
//! computes them, so that a stock rmw_zenoh node, which puts the hash in every
//! topic's key expression and matches only equal hashes, hears hoi and is
//! heard.
//!
//! The hash is the SHA-256 of one JSON text: the type's description (its
//! name and fields, each field's type as a numeric id, array capacity, string
//! capacity and nested type name) followed by the descriptions of every type
//! it refers to, transitively, sorted by name. Default values and constants
//! take no part, and the JSON is written with `", "` and `": "` between
//! items, as Python's `json.dumps` writes it.
//!
//! The definitions below are those of ROS 2 Jazzy (common_interfaces 5,
//! vision_msgs 4): a type whose definition changes in another release gets
//! another hash, as it does in ROS 2.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use sha2::{Digest, Sha256};

/// The `.msg` fields of every type hoi reads or writes and of the types they
/// contain, in declaration order (constants left out: they are not hashed).
const DEFINITIONS: &[(&str, &str)] = &[
    ("builtin_interfaces/msg/Time", "int32 sec\nuint32 nanosec"),
    (
        "std_msgs/msg/Header",
        "builtin_interfaces/Time stamp\nstring frame_id",
    ),
    ("std_msgs/msg/String", "string data"),
    (
        "std_msgs/msg/MultiArrayDimension",
        "string label\nuint32 size\nuint32 stride",
    ),
    (
        "std_msgs/msg/MultiArrayLayout",
        "MultiArrayDimension[] dim\nuint32 data_offset",
    ),
    (
        "std_msgs/msg/Float32MultiArray",
        "MultiArrayLayout layout\nfloat32[] data",
    ),
    ("geometry_msgs/msg/Point", "float64 x\nfloat64 y\nfloat64 z"),
    (
        "geometry_msgs/msg/Vector3",
        "float64 x\nfloat64 y\nfloat64 z",
    ),
    (
        "geometry_msgs/msg/Quaternion",
        "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1",
    ),
    (
        "geometry_msgs/msg/Pose",
        "Point position\nQuaternion orientation",
    ),
    (
        "geometry_msgs/msg/PoseWithCovariance",
        "Pose pose\nfloat64[36] covariance",
    ),
    (
        "vision_msgs/msg/ObjectHypothesis",
        "string class_id\nfloat64 score",
    ),
    (
        "vision_msgs/msg/ObjectHypothesisWithPose",
        "ObjectHypothesis hypothesis\ngeometry_msgs/PoseWithCovariance pose",
    ),
    (
        "vision_msgs/msg/BoundingBox3D",
        "geometry_msgs/Pose center\ngeometry_msgs/Vector3 size",
    ),
    (
        "vision_msgs/msg/Detection3D",
        "std_msgs/Header header\nObjectHypothesisWithPose[] results\nBoundingBox3D bbox\nstring id",
    ),
    (
        "vision_msgs/msg/Detection3DArray",
        "std_msgs/Header header\nDetection3D[] detections",
    ),
    (
        "vision_msgs/msg/Classification",
        "std_msgs/Header header\nObjectHypothesis[] results",
    ),
    ("diagnostic_msgs/msg/KeyValue", "string key\nstring value"),
    (
        "diagnostic_msgs/msg/DiagnosticStatus",
        "byte level\nstring name\nstring message\nstring hardware_id\nKeyValue[] values",
    ),
    (
        "diagnostic_msgs/msg/DiagnosticArray",
        "std_msgs/Header header\nDiagnosticStatus[] status",
    ),
];

/// The field type ids of `type_description_interfaces/msg/FieldType`.
fn primitive(name: &str) -> Option<u8> {
    Some(match name {
        "int8" => 2,
        "uint8" => 3,
        "int16" => 4,
        "uint16" => 5,
        "int32" => 6,
        "uint32" => 7,
        "int64" => 8,
        "uint64" => 9,
        "float32" => 10,
        "float64" => 11,
        "char" => 13,
        "bool" => 15,
        "byte" => 16,
        "string" => 17,
        _ => return None,
    })
}

const NESTED: u8 = 1;
const BOUNDED_STRING: u8 = 21;
/// What an id gains as a fixed array, a bounded and an unbounded sequence.
const ARRAY: u8 = 48;
const BOUNDED_SEQUENCE: u8 = 96;
const SEQUENCE: u8 = 144;

/// One field's entry in the hashed JSON.
struct Field {
    name: String,
    type_id: u8,
    capacity: u64,
    string_capacity: u64,
    nested: String,
}

/// `fields` of `type_name` (in `package`), parsed from its definition.
fn fields(type_name: &str, definition: &str) -> Vec<Field> {
    let package = type_name.split('/').next().unwrap_or_default();
    definition
        .lines()
        .map(|line| {
            let mut words = line.split_whitespace();
            let (ty, name) = (words.next().unwrap_or(""), words.next().unwrap_or(""));
            let (base, suffix) = match ty.find('[') {
                Some(i) => (&ty[..i], &ty[i..]),
                None => (ty, ""),
            };
            let (base, string_capacity) = match base.split_once("<=") {
                Some((b, n)) => (b, n.parse().unwrap_or(0)),
                None => (base, 0),
            };
            let (mut type_id, nested) = match primitive(base) {
                Some(_) if string_capacity > 0 => (BOUNDED_STRING, String::new()),
                Some(id) => (id, String::new()),
                None => {
                    let (pkg, msg) = base.split_once('/').unwrap_or((package, base));
                    (NESTED, format!("{pkg}/msg/{msg}"))
                }
            };
            let capacity = match suffix {
                "" => 0,
                "[]" => {
                    type_id += SEQUENCE;
                    0
                }
                s => {
                    let inner = &s[1..s.len() - 1];
                    match inner.strip_prefix("<=") {
                        Some(n) => {
                            type_id += BOUNDED_SEQUENCE;
                            n.parse().unwrap_or(0)
                        }
                        None => {
                            type_id += ARRAY;
                            inner.parse().unwrap_or(0)
                        }
                    }
                }
            };
            Field {
                name: name.to_string(),
                type_id,
                capacity,
                string_capacity,
                nested,
            }
        })
        .collect()
}

fn definition(type_name: &str) -> Option<&'static str> {
    DEFINITIONS
        .iter()
        .find(|(n, _)| *n == type_name)
        .map(|(_, d)| *d)
}

/// `{"type_name": …, "fields": [...]}` as `json.dumps` writes it. ROS names
/// and field names are ASCII identifiers, so no character needs escaping.
fn describe(type_name: &str, fields: &[Field]) -> String {
    let mut out = format!("{{\"type_name\": \"{type_name}\", \"fields\": [");
    for (i, f) in fields.iter().enumerate() {
        if i > 0 {
            out.push_str(", ");
        }
        let _ = write!(
            out,
            "{{\"name\": \"{}\", \"type\": {{\"type_id\": {}, \"capacity\": {}, \"string_capacity\": {}, \"nested_type_name\": \"{}\"}}}}",
            f.name, f.type_id, f.capacity, f.string_capacity, f.nested
        );
    }
    out.push_str("]}");
    out
}

/// The RIHS01 hash of `type_name` (`vision_msgs/msg/Classification`), or
/// `None` for a type hoi has no definition of.
pub fn rihs01(type_name: &str) -> Option<String> {
    let own = fields(type_name, definition(type_name)?);
    // Every type referred to, transitively, by name (so sorted).
    let mut referenced: BTreeMap<String, Vec<Field>> = BTreeMap::new();
    let mut pending: Vec<String> = own.iter().map(|f| f.nested.clone()).collect();
    while let Some(name) = pending.pop() {
        if name.is_empty() || referenced.contains_key(&name) {
            continue;
        }
        let f = fields(&name, definition(&name)?);
        pending.extend(f.iter().map(|f| f.nested.clone()));
        referenced.insert(name, f);
    }
    let references: Vec<String> = referenced.iter().map(|(n, f)| describe(n, f)).collect();
    let json = format!(
        "{{\"type_description\": {}, \"referenced_type_descriptions\": [{}]}}",
        describe(type_name, &own),
        references.join(", ")
    );
    let digest = Sha256::digest(json.as_bytes());
    let mut out = String::from("RIHS01_");
    for b in digest {
        let _ = write!(out, "{b:02x}");
    }
    Some(out)
}

/// `vision_msgs/msg/Detection3DArray` as DDS and rmw_zenoh name it:
/// `vision_msgs::msg::dds_::Detection3DArray_`.
pub fn dds_type_name(type_name: &str) -> String {
    let mut parts: Vec<&str> = type_name.split('/').collect();
    let last = parts.pop().unwrap_or_default();
    format!("{}::dds_::{last}_", parts.join("::"))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Hashes ROS 2 Jazzy ships, as `ros2 topic info --verbose` prints them:
    /// std_msgs/String's is the one rmw_zenoh's own documentation quotes.
    /// The others are checked against an independent implementation
    /// (PyPI `rosbags`) in tests/ros2.rs.
    #[test]
    fn std_msgs_string_has_the_hash_jazzy_ships() {
        assert_eq!(
            rihs01("std_msgs/msg/String").unwrap(),
            "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
        );
    }

    /// The hashes of the types hoi publishes and reads, as PyPI `rosbags`
    /// 0.11.9 computes them (`Typestore.hash_rihs01`): from the definitions
    /// of its ROS 2 Jazzy store for std_msgs and diagnostic_msgs, and from
    /// vision_msgs 4's `.msg` files for vision_msgs
    /// (`tests/peers/rmw_zenoh_peer.py hashes`, which tests/ros2.rs runs too).
    #[test]
    fn the_types_hoi_speaks_hash_as_an_independent_implementation_does() {
        for (name, hash) in [
            (
                "vision_msgs/msg/Detection3DArray",
                "RIHS01_793f5eab9595ac1c0da07873cc859db42eae51f0ee76056db8562515d830e018",
            ),
            (
                "vision_msgs/msg/Classification",
                "RIHS01_f74db28d0eaef3afb78f48bf2161cd709a1383a0309d3454383b25be11345143",
            ),
            (
                "std_msgs/msg/Float32MultiArray",
                "RIHS01_0599f6f85b4bfca379873a0b4375a0aca022156bd2d7021275d116ed1fa8bfe0",
            ),
            (
                "diagnostic_msgs/msg/DiagnosticArray",
                "RIHS01_5a8a36efb05fb25070fa0fb3810290c0e6cd4862b54a8fb975a1ee8dc55a333e",
            ),
        ] {
            assert_eq!(rihs01(name).unwrap(), hash, "{name}");
        }
    }

    #[test]
    fn every_type_has_a_hash_and_unknown_types_none() {
        for (name, _) in DEFINITIONS {
            let h = rihs01(name).unwrap();
            assert_eq!(h.len(), 7 + 64, "{name}");
        }
        assert_ne!(
            rihs01("geometry_msgs/msg/Point"),
            rihs01("geometry_msgs/msg/Vector3"),
            "the name is hashed with the fields"
        );
        assert_eq!(rihs01("sensor_msgs/msg/Image"), None);
    }

    #[test]
    fn fields_parse_arrays_sequences_and_nested_types() {
        let f = fields(
            "a/msg/B",
            "float64[36] c\nC[] d\npkg/E[<=4] e\nstring<=8 s\nbyte b",
        );
        assert_eq!((f[0].type_id, f[0].capacity), (11 + 48, 36));
        assert_eq!((f[1].type_id, f[1].nested.as_str()), (1 + 144, "a/msg/C"));
        assert_eq!((f[2].type_id, f[2].capacity), (1 + 96, 4));
        assert_eq!(f[2].nested, "pkg/msg/E");
        assert_eq!((f[3].type_id, f[3].string_capacity), (21, 8));
        assert_eq!(f[4].type_id, 16);
    }

    #[test]
    fn dds_names_are_mangled_as_ros2_does() {
        assert_eq!(
            dds_type_name("vision_msgs/msg/Detection3DArray"),
            "vision_msgs::msg::dds_::Detection3DArray_"
        );
    }
}
