//! ROS 2 messages off the wire or out of a bag (`ros2::msgs::from_cdr`): any
//! payload is a Detection3DArray or an error, never a panic or an allocation
//! past the payload; one that decodes maps to a graph or a counted skip, and
//! encodes and decodes to itself.
#![no_main]

use hoi::ros2::Ros2Config;
use hoi::ros2::mapping::{Mapping, Skipped};
use hoi::ros2::msgs::{self, Detection3DArray};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|bytes: &[u8]| {
    let Ok(msg) = msgs::from_cdr::<Detection3DArray>(bytes) else {
        return;
    };
    let mapping = Mapping::new(&Ros2Config::default(), &[], 64).expect("the default mapping");
    let mut skipped = Skipped::new();
    if let Some(g) = mapping.graph(&msg, "s".into(), None, &mut skipped) {
        assert!(g.nodes.iter().all(|n| n.pos.iter().all(|v| v.is_finite())));
    }
    let again: Detection3DArray =
        msgs::from_cdr(&msgs::to_cdr(&msg).expect("encodes")).expect("decodes");
    // NaN positions compare unequal; their bits do not.
    assert_eq!(format!("{again:?}"), format!("{msg:?}"));
});
