//! The body keypoints hoi names: COCO's 17, the set most ROS 2 pose estimators
//! publish. Keypoints are nodes of the scene graph like objects, their class
//! the keypoint's name (`docs/data-format.md`, "Body keypoints").

/// COCO-17 in COCO's order (index = COCO keypoint id); "left" is the person's left.
pub const COCO_17: [&str; 17] = [
    "nose",
    "left_eye",
    "right_eye",
    "left_ear",
    "right_ear",
    "left_shoulder",
    "right_shoulder",
    "left_elbow",
    "right_elbow",
    "left_wrist",
    "right_wrist",
    "left_hip",
    "right_hip",
    "left_knee",
    "right_knee",
    "left_ankle",
    "right_ankle",
];

/// Whether `object` names a COCO-17 keypoint (not a detected object).
pub fn is_keypoint(object: &str) -> bool {
    COCO_17.contains(&object)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seventeen_distinct_names_in_coco_order() {
        let mut sorted = COCO_17.to_vec();
        sorted.sort_unstable();
        sorted.dedup();
        assert_eq!(sorted.len(), 17);
        assert_eq!(
            (COCO_17[0], COCO_17[9], COCO_17[16]),
            ("nose", "left_wrist", "right_ankle")
        );
        assert!(is_keypoint("left_knee") && !is_keypoint("face") && !is_keypoint("book"));
    }
}
