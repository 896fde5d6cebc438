//! `hoi synth homecare --skeleton`: the homecare scenes with a body. Every
//! scene gets the person's COCO-17 keypoints (3-D, metres, camera frame, with a
//! `confidence`), posed by the activity, and two pairs of activities share one
//! object layout, so that only the body tells them apart:
//!
//! | pair | shared objects | body |
//! |---|---|---|
//! | `reading` / `arranging_books` | a book in hand, a bookshelf beside | seated, both hands on the book, looking at it / standing, one hand reaching to the shelf, looking at it |
//! | `eating` / `clearing_table` | a plate, a cup and cutlery on the table | seated, a hand at the mouth / standing, both hands at the dishes |
//!
//! `working` keeps Table 1's desk scenes, the hands typing. The rules, and
//! why objects alone cannot separate a pair, are in `docs/skeleton.md`.

use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::homecare::{Layout, observe, scene_with_layout};
use super::scenarios::{ASIDE, SCENARIOS, Scenario, Use, place};
use crate::data::keypoints::COCO_17;
use crate::data::{Graph, Node};

/// The activities `--skeleton` generates by default: two confusable pairs and
/// Table 1's `working`.
pub const SKELETON_ACTIVITIES: [&str; 5] = [
    "eating",
    "clearing_table",
    "reading",
    "arranging_books",
    "working",
];

/// The pairs of [`SKELETON_ACTIVITIES`] whose objects and layout are drawn
/// from one distribution: only the body tells them apart.
pub const CONFUSABLE_PAIRS: [(&str, &str); 2] =
    [("reading", "arranging_books"), ("eating", "clearing_table")];

/// The books pair's objects: one list, so both activities draw the same layout.
const BOOKS: &[(&str, Use, super::scenarios::Place)] = &[
    // Held in the hands in front of the chest, for reading or to be shelved.
    (
        "book",
        Use::Always,
        place((0.22, 0.38), (-0.12, 0.12), (0.15, 0.32), false),
    ),
    // Beside the person, its middle between eye and waist height.
    (
        "bookshelf",
        Use::Always,
        place((0.00, 0.35), (0.35, 0.65), (-0.15, 0.35), true),
    ),
    ("cup", Use::Sometimes, ASIDE),
];

/// The meal pair's objects: the dishes on the table in front.
const MEAL: &[(&str, Use, super::scenarios::Place)] = &[
    (
        "plate",
        Use::Always,
        place((0.25, 0.45), (-0.15, 0.15), (0.35, 0.50), false),
    ),
    (
        "cup",
        Use::Sometimes,
        place((0.25, 0.45), (0.15, 0.35), (0.35, 0.48), true),
    ),
    (
        "cutlery",
        Use::Sometimes,
        place((0.20, 0.35), (0.10, 0.25), (0.40, 0.50), true),
    ),
    ("book", Use::Sometimes, ASIDE),
];

/// The scenes of `--skeleton`: each pair's two activities share one object list.
const PAIRED: [Scenario; 4] = [
    Scenario {
        activity: "reading",
        objects: BOOKS,
    },
    Scenario {
        activity: "arranging_books",
        objects: BOOKS,
    },
    Scenario {
        activity: "eating",
        objects: MEAL,
    },
    Scenario {
        activity: "clearing_table",
        objects: MEAL,
    },
];

/// The scenarios of `activity` in skeleton scenes: the pairs' own, Table 1's
/// for `working`. Two each, so that every activity has as many scenes.
fn scenarios_of(activity: &str) -> Vec<&'static Scenario> {
    match PAIRED.iter().find(|s| s.activity == activity) {
        Some(s) => vec![s, s],
        None => SCENARIOS
            .iter()
            .filter(|s| s.activity == activity && activity == "working")
            .collect(),
    }
}

/// Scenes of the chosen activities (of [`SKELETON_ACTIVITIES`]) with a body
/// each: `2 × per_scenario` graphs an activity, deterministic for `seed`.
pub fn homecare_skeleton(
    activities: &[&str],
    per_scenario: usize,
    seed: u64,
) -> anyhow::Result<Vec<Graph>> {
    for a in activities {
        if !SKELETON_ACTIVITIES.contains(a) {
            anyhow::bail!(
                "--activities with --skeleton: no scenes of {a:?}; known: {}",
                SKELETON_ACTIVITIES.join(", ")
            );
        }
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut out = Vec::new();
    for a in activities {
        for scenario in scenarios_of(a) {
            for _ in 0..per_scenario {
                let (mut g, mut layout) = scene_with_layout(&mut rng, scenario);
                // The camera missed every object: the body alone is no sample.
                while g.nodes.len() < 2 {
                    (g, layout) = scene_with_layout(&mut rng, scenario);
                }
                add_body(&mut rng, &mut g, &layout, scenario.activity);
                out.push(g);
            }
        }
    }
    rand::seq::SliceRandom::shuffle(out.as_mut_slice(), &mut rng);
    for (i, g) in out.iter_mut().enumerate() {
        g.sample = format!("s{i:05}");
    }
    Ok(out)
}

/// Segment lengths of an adult, in metres, before the per-person scale.
const UPPER_ARM: f32 = 0.29;
const FOREARM: f32 = 0.27;
const THIGH: f32 = 0.44;
const SHIN: f32 = 0.43;

/// The pose an activity puts the body in.
struct Pose {
    seated: bool,
    /// How far the hips sit behind the shoulders (a forward lean), metres.
    lean: f32,
    left_wrist: Vector3<f32>,
    right_wrist: Vector3<f32>,
    /// What the head looks at.
    gaze: Vector3<f32>,
}

fn gaussian3(rng: &mut ChaCha8Rng, sigma: f32) -> Vector3<f32> {
    Vector3::new(
        super::homecare::gaussian(rng),
        super::homecare::gaussian(rng),
        super::homecare::gaussian(rng),
    ) * sigma
}

/// The true position of the first placed `name`, if the scene placed one.
fn placed(layout: &Layout, name: &str) -> Option<Vector3<f32>> {
    layout
        .placed
        .iter()
        .find(|(n, _)| *n == name)
        .map(|(_, p)| *p)
}

fn pose_of(rng: &mut ChaCha8Rng, layout: &Layout, activity: &str) -> Pose {
    let (f, fwd, left) = (layout.face, layout.forward, layout.left);
    let down = Vector3::new(0.0, 1.0, 0.0);
    // Which hand does the one-handed part (the reach, the fork).
    let side = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
    let hand = |at: Vector3<f32>, s: f32| at + left * (0.09 * s);
    let one_and_other = |one: Vector3<f32>, other: Vector3<f32>| {
        if side > 0.0 {
            (one, other)
        } else {
            (other, one)
        }
    };
    let chest = f + fwd * 0.30 + down * 0.30;
    match activity {
        "reading" => {
            let book = placed(layout, "book").unwrap_or(chest);
            Pose {
                seated: true,
                lean: rng.random_range(-0.05..0.05),
                left_wrist: hand(book, 1.0),
                right_wrist: hand(book, -1.0),
                gaze: book,
            }
        }
        "arranging_books" => {
            let book = placed(layout, "book").unwrap_or(chest);
            let shelf = placed(layout, "bookshelf").unwrap_or(f + left * 0.5);
            let (l, r) = one_and_other(shelf, hand(book, -side));
            Pose {
                seated: false,
                lean: rng.random_range(-0.05..0.05),
                left_wrist: l,
                right_wrist: r,
                gaze: shelf,
            }
        }
        "eating" => {
            let plate = placed(layout, "plate").unwrap_or(chest);
            let mouth = f + down * 0.07 + fwd * 0.05;
            let (l, r) = one_and_other(mouth, hand(plate, -side));
            Pose {
                seated: true,
                lean: rng.random_range(-0.08..0.0),
                left_wrist: l,
                right_wrist: r,
                gaze: plate,
            }
        }
        "clearing_table" => {
            let plate = placed(layout, "plate").unwrap_or(chest);
            let other = placed(layout, "cup")
                .or_else(|| placed(layout, "cutlery"))
                .unwrap_or(hand(plate, -side * 2.0));
            let (l, r) = one_and_other(hand(plate, side), other);
            Pose {
                seated: false,
                lean: rng.random_range(-0.20..-0.08),
                left_wrist: l,
                right_wrist: r,
                gaze: plate,
            }
        }
        // Working: typing at the keyboard (or the laptop's), eyes on a screen.
        _ => {
            let laptop = placed(layout, "laptop").unwrap_or(chest);
            let keys = placed(layout, "keyboard").unwrap_or(laptop);
            let screen = placed(layout, "tvmonitor").unwrap_or(laptop);
            Pose {
                seated: true,
                lean: rng.random_range(-0.05..0.05),
                left_wrist: hand(keys, 1.3),
                right_wrist: hand(keys, -1.3),
                gaze: screen,
            }
        }
    }
}

/// The elbow of an arm from `shoulder` to (towards) `target`: the wrist stops at
/// the arm's reach, the elbow bends down and outwards (`out`).
fn arm(
    shoulder: Vector3<f32>,
    target: Vector3<f32>,
    scale: f32,
    out: Vector3<f32>,
) -> (Vector3<f32>, Vector3<f32>) {
    let (a, b) = (UPPER_ARM * scale, FOREARM * scale);
    let to = target - shoulder;
    let d = to.norm().clamp(0.05, (a + b) * 0.98);
    let dir = to.normalize();
    let wrist = shoulder + dir * d;
    // The elbow on the circle of the two segments, on the side of `out`.
    let along = (a * a - b * b + d * d) / (2.0 * d);
    let h = (a * a - along * along).max(0.0).sqrt();
    let bend = out - dir * out.dot(&dir);
    let bend = if bend.norm() > 1e-4 {
        bend.normalize()
    } else {
        out
    };
    (shoulder + dir * along + bend * h, wrist)
}

/// Adds the person's keypoints to `g`, after its face and objects: the pose of
/// `activity` in `layout`, then what a pose estimator makes of it (jitter, a
/// missed point now and then, sometimes a whole limb occluded).
fn add_body(rng: &mut ChaCha8Rng, g: &mut Graph, layout: &Layout, activity: &str) {
    let pose = pose_of(rng, layout, activity);
    let (fwd, left) = (layout.forward, layout.left);
    let down = Vector3::new(0.0, 1.0, 0.0);
    let up = -down;
    let scale = rng.random_range(0.9f32..1.1);
    // The face detection is the front of the head.
    let head = layout.face - fwd * 0.06;
    let look = (pose.gaze - head)
        .try_normalize(1e-4)
        .unwrap_or(fwd)
        .lerp(&fwd, 0.25)
        .normalize();
    let head_left = up.cross(&look).try_normalize(1e-4).unwrap_or(left);
    let head_up = look.cross(&head_left);
    let neck = head + down * (0.21 * scale);
    let shoulder = |s: f32| neck + left * (0.18 * s * scale) + down * 0.03;
    let hips = neck + down * (0.50 * scale) - fwd * pose.lean;
    let hip = |s: f32| hips + left * (0.11 * s * scale);
    let leg = |s: f32| {
        let h = hip(s);
        if pose.seated {
            let knee = h + fwd * (THIGH * scale) + down * 0.03;
            (knee, knee + down * (SHIN * scale) + fwd * 0.05)
        } else {
            let knee = h + down * (THIGH * scale) + fwd * 0.04 + fwd * pose.lean * 0.3;
            (knee, knee + down * (SHIN * scale) - fwd * 0.02)
        }
    };
    let (l_elbow, l_wrist) = arm(shoulder(1.0), pose.left_wrist, scale, down + left * 0.6);
    let (r_elbow, r_wrist) = arm(shoulder(-1.0), pose.right_wrist, scale, down - left * 0.6);
    let (l_knee, l_ankle) = leg(1.0);
    let (r_knee, r_ankle) = leg(-1.0);
    let eye = |s: f32| head + look * 0.075 + head_left * (0.033 * s) + head_up * 0.035;
    let ear = |s: f32| head + head_left * (0.075 * s) - look * 0.01 + head_up * 0.01;
    let truth: [Vector3<f32>; 17] = [
        head + look * 0.10,
        eye(1.0),
        eye(-1.0),
        ear(1.0),
        ear(-1.0),
        shoulder(1.0),
        shoulder(-1.0),
        l_elbow,
        r_elbow,
        l_wrist,
        r_wrist,
        hip(1.0),
        hip(-1.0),
        l_knee,
        r_knee,
        l_ankle,
        r_ankle,
    ];
    // One limb hidden (by the table, the shelf, the person's own turn) in 30 %
    // of scenes: COCO ids of its two far joints.
    const LIMBS: [[usize; 2]; 4] = [[7, 9], [8, 10], [13, 15], [14, 16]];
    let occluded: &[usize] = if rng.random_bool(0.3) {
        &LIMBS[rng.random_range(0..LIMBS.len())]
    } else {
        &[]
    };
    for (k, at) in truth.iter().enumerate() {
        let hidden = occluded.contains(&k);
        // A keypoint the estimator missed outright: no row.
        if !hidden && rng.random_bool(0.05) {
            continue;
        }
        // Outside the camera's view, as for objects.
        if at.z < 0.3 || at.x.abs() > at.z || at.y.abs() > at.z {
            continue;
        }
        // Hidden or unsure: a guess far from the truth, with a low score
        // (below `data.min_keypoint_confidence`, 0.3, so the reader drops it).
        let unsure = hidden || rng.random_bool(0.03);
        let (guess, confidence) = if unsure {
            (*at + gaussian3(rng, 0.15), rng.random_range(0.02f32..0.28))
        } else {
            // Scores fall with distance, as a detector's do.
            let c = rng.random_range(0.65f32..0.99) - 0.05 * (at.z - 1.0).max(0.0);
            (*at, c.clamp(0.35, 1.0))
        };
        let (object, pos) = observe(rng, COCO_17[k], guess);
        g.nodes.push(Node {
            object,
            pos,
            confidence: Some((confidence * 1000.0).round() / 1000.0),
            ..Node::default()
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::keypoints::is_keypoint;

    fn of<'a>(gs: &'a [Graph], label: &str) -> Vec<&'a Graph> {
        gs.iter()
            .filter(|g| g.label.as_deref() == Some(label))
            .collect()
    }

    fn at(g: &Graph, name: &str) -> Option<Vector3<f32>> {
        g.nodes
            .iter()
            .find(|n| n.object == name && n.confidence.is_some_and(|c| c >= 0.3))
            .map(|n| Vector3::from(n.pos))
    }

    #[test]
    fn every_scene_has_a_body_with_scores_and_gaps() {
        let gs = homecare_skeleton(&SKELETON_ACTIVITIES, 100, 1).unwrap();
        assert_eq!(gs.len(), 1000);
        assert_eq!(homecare_skeleton(&SKELETON_ACTIVITIES, 100, 1).unwrap(), gs);
        let (mut keypoints, mut low) = (0usize, 0usize);
        for g in &gs {
            assert_eq!(g.nodes[0].object, "face");
            let body: Vec<&Node> = g.nodes.iter().filter(|n| is_keypoint(&n.object)).collect();
            assert!(body.len() >= 8, "{}: {} keypoints", g.sample, body.len());
            assert!(body.len() <= 17);
            for n in &body {
                let c = n.confidence.expect("every keypoint has a score");
                assert!((0.0..=1.0).contains(&c));
                low += usize::from(c < 0.3);
                assert!(n.pos.iter().any(|v| v.abs() > 0.05), "never at the origin");
            }
            keypoints += body.len();
            // Objects give no score.
            assert!(
                g.nodes
                    .iter()
                    .filter(|n| !is_keypoint(&n.object))
                    .all(|n| n.confidence.is_none())
            );
        }
        // Missed points are absent rows; occluded ones low scores.
        assert!(keypoints < 17 * gs.len() * 97 / 100, "{keypoints}");
        assert!(low > gs.len() / 10, "{low} low-confidence keypoints");
        assert!(
            homecare_skeleton(&["studying"], 5, 1)
                .unwrap_err()
                .to_string()
                .contains("studying")
        );
    }

    /// Each pair's objects come from one list, so their layouts are one
    /// distribution: an object-set classifier stays at chance, and so does the
    /// mean place of each object relative to the face.
    #[test]
    fn the_pairs_objects_alone_do_not_tell_them_apart() {
        for (a, b) in [("reading", "arranging_books"), ("eating", "clearing_table")] {
            let (sa, sb) = (scenarios_of(a), scenarios_of(b));
            assert!(std::ptr::eq(sa[0].objects, sb[0].objects), "{a} / {b}");
            let mut gs = homecare_skeleton(&[a, b], 600, 5).unwrap();
            for g in &mut gs {
                g.nodes.retain(|n| !is_keypoint(&n.object));
            }
            let (train, test) = gs.split_at(1200);
            let acc = crate::eval::object_set_baseline(train, test);
            assert!(acc < 0.58, "{a} / {b}: object-set accuracy {acc}");
            // Where each object sits relative to the face: the same on both sides.
            for object in sa[0].objects.iter().map(|(o, _, _)| *o) {
                let mean = |label: &str| {
                    let offsets: Vec<Vector3<f32>> = of(&gs, label)
                        .iter()
                        .filter_map(|g| Some(at_obj(g, object)? - Vector3::from(g.nodes[0].pos)))
                        .collect();
                    offsets.iter().sum::<Vector3<f32>>() / offsets.len().max(1) as f32
                };
                let gap = (mean(a) - mean(b)).norm();
                assert!(gap < 0.03, "{object}: {a} and {b} differ by {gap} m");
            }
        }
    }

    fn at_obj(g: &Graph, name: &str) -> Option<Vector3<f32>> {
        g.nodes
            .iter()
            .find(|n| n.object == name)
            .map(|n| Vector3::from(n.pos))
    }

    /// The body does: a seated person's knees are about level with the hips, a
    /// standing one's well below, and an eater's hand is at the mouth.
    #[test]
    fn the_body_tells_each_pair_apart() {
        let gs = homecare_skeleton(&SKELETON_ACTIVITIES, 200, 9).unwrap();
        let knee_drop = |g: &Graph| {
            let hip = at(g, "left_hip").or_else(|| at(g, "right_hip"))?;
            let knee = at(g, "left_knee").or_else(|| at(g, "right_knee"))?;
            Some(knee.y - hip.y)
        };
        for (seated, standing) in [("reading", "arranging_books"), ("eating", "clearing_table")] {
            let right = |label: &str, want_seated: bool| {
                let drops: Vec<f32> = of(&gs, label).iter().filter_map(|g| knee_drop(g)).collect();
                assert!(
                    drops.len() > 300,
                    "{label}: {} bodies with hip and knee",
                    drops.len()
                );
                let ok = drops.iter().filter(|&&d| (d < 0.22) == want_seated).count();
                ok as f64 / drops.len() as f64
            };
            assert!(right(seated, true) > 0.95, "{seated}");
            assert!(right(standing, false) > 0.95, "{standing}");
        }
        let hand_at_mouth = |g: &Graph| {
            let face = Vector3::from(g.nodes[0].pos);
            ["left_wrist", "right_wrist"]
                .iter()
                .filter_map(|w| at(g, w))
                .any(|w| (w - face).norm() < 0.2)
        };
        let share = |label: &str| {
            let g = of(&gs, label);
            g.iter().filter(|g| hand_at_mouth(g)).count() as f64 / g.len() as f64
        };
        assert!(share("eating") > 0.7, "eating {}", share("eating"));
        assert!(
            share("clearing_table") < 0.1,
            "clearing {}",
            share("clearing_table")
        );
    }
}
