//! `hoi synth homecare`: scenes after the homecare seed's Table 1.
//!
//! Three activities × scenarios A and B; each object is "always used", "sometimes
//! used" (present half the time) or absent. A person sits facing the robot's
//! camera (camera frame: x right, y down, z forward, metres); objects in use sit
//! where that activity puts them relative to the face (a book held up close to
//! read, a keyboard at arm's length to work, a bowl just below the face to eat).
//!
//! So that the object *set* alone does not give the answer, tables also hold idle
//! objects pushed aside (a plate left on a desk, a closed laptop beside a reader),
//! the camera misses detections (more often far away), and depth noise grows
//! with distance: the positions relative to the face decide.

use nalgebra::{Rotation3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::scenarios::{ASIDE, OBJECTS, Place, SCENARIOS, Scenario, TABLE_ONE, Use};
use crate::data::{Graph, Node};

const IDLE_PROBABILITY: f64 = 0.3;

fn uniform(rng: &mut ChaCha8Rng, (lo, hi): (f32, f32)) -> f32 {
    rng.random_range(lo..=hi)
}

pub(super) fn gaussian(rng: &mut ChaCha8Rng) -> f32 {
    let u1: f32 = rng.random_range(f32::EPSILON..1.0);
    let u2: f32 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f32::consts::TAU * u2).cos()
}

/// `per_scenario` graphs for each of the 6 scenarios, deterministic for `seed`.
pub fn homecare(per_scenario: usize, seed: u64) -> Vec<Graph> {
    homecare_of(&TABLE_ONE, per_scenario, seed).expect("Table 1's activities exist")
}

/// Scenes of the chosen activities (`eating`, `reading`, `working`, `studying`),
/// both scenarios of each; `per_scenario` graphs each, deterministic for `seed`.
pub fn homecare_of(
    activities: &[&str],
    per_scenario: usize,
    seed: u64,
) -> anyhow::Result<Vec<Graph>> {
    for a in activities {
        if !SCENARIOS.iter().any(|s| s.activity == *a) {
            anyhow::bail!(
                "--activities: no scenes of {a:?}; known: eating, reading, working, studying"
            );
        }
    }
    let chosen: Vec<&Scenario> = SCENARIOS
        .iter()
        .filter(|s| activities.contains(&s.activity))
        .collect();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut out = Vec::with_capacity(per_scenario * chosen.len());
    for scenario in chosen {
        for _ in 0..per_scenario {
            let mut g = scene(&mut rng, scenario);
            // A scene where the camera missed every object is not a sample.
            while g.nodes.len() < 2 {
                g = scene(&mut rng, scenario);
            }
            out.push(g);
        }
    }
    // Interleave the scenarios, so that any head / tail cut of the file (as the
    // PyG reference's `graphs[:4000]`) holds every activity.
    rand::seq::SliceRandom::shuffle(out.as_mut_slice(), &mut rng);
    for (i, g) in out.iter_mut().enumerate() {
        g.sample = format!("s{i:05}");
    }
    Ok(out)
}

pub(super) fn scene(rng: &mut ChaCha8Rng, scenario: &Scenario) -> Graph {
    scene_with_layout(rng, scenario).0
}

/// Where a scene put the person and its objects, before the camera saw them:
/// what a body is posed into (`skeleton.rs`).
pub(super) struct Layout {
    pub(super) face: Vector3<f32>,
    /// The person's forward (towards the camera, turned by the yaw) and left
    /// (the camera's right when facing it).
    pub(super) forward: Vector3<f32>,
    pub(super) left: Vector3<f32>,
    /// Every object placed, seen or missed by the camera, at its true position.
    pub(super) placed: Vec<(&'static str, Vector3<f32>)>,
}

/// A scene and its [`Layout`]. The random draws are exactly [`scene`]'s of
/// before the layout was kept: the default output stays byte for byte the same.
pub(super) fn scene_with_layout(rng: &mut ChaCha8Rng, scenario: &Scenario) -> (Graph, Layout) {
    let face = Vector3::new(
        rng.random_range(-0.35f32..0.35),
        rng.random_range(-0.35f32..-0.10),
        rng.random_range(1.10f32..1.80),
    );
    // The person faces the camera, turned by up to ±50° about the vertical (y) axis.
    let yaw = rng.random_range(-50f32..50f32).to_radians();
    let turn = Rotation3::from_axis_angle(&Vector3::y_axis(), yaw);
    let forward = turn * Vector3::new(0.0, 0.0, -1.0);
    let lateral = turn * Vector3::new(1.0, 0.0, 0.0);
    let down = Vector3::new(0.0, 1.0, 0.0);
    let reach = rng.random_range(0.85f32..1.15);
    let mut objects: Vec<(&'static str, Place)> = scenario
        .objects
        .iter()
        .filter(|(_, u, _)| *u == Use::Always || rng.random_bool(0.5))
        .map(|(name, _, p)| (*name, *p))
        .collect();
    for idle in OBJECTS {
        if !objects.iter().any(|(o, _)| *o == idle) && rng.random_bool(IDLE_PROBABILITY) {
            objects.push((idle, ASIDE));
        }
    }
    let mut nodes = vec![observe(rng, "face", face)];
    let mut placed = Vec::with_capacity(objects.len());
    for (name, p) in objects {
        let mut side = uniform(rng, p.lateral);
        if p.either_side && rng.random_bool(0.5) {
            side = -side;
        }
        let at = face
            + forward * (uniform(rng, p.forward) * reach)
            + lateral * side
            + down * uniform(rng, p.down);
        placed.push((name, at));
        // Outside the camera's view (behind it, too close, or beyond a 90° field).
        if at.z < 0.3 || at.x.abs() > at.z || at.y.abs() > at.z {
            continue;
        }
        // Missed detections grow with distance from the camera.
        let miss = 0.04 + 0.05 * f64::from((at.z - 1.0).max(0.0));
        if rng.random_bool(miss.min(0.5)) {
            continue;
        }
        nodes.push(observe(rng, name, at));
    }
    let graph = Graph {
        sample: String::new(),
        frame: 0,
        robot: "0".into(),
        label: Some(scenario.activity.to_string()),
        nodes: nodes
            .into_iter()
            .map(|(object, pos)| Node {
                object,
                pos,
                line: 0,
                ..Node::default()
            })
            .collect(),
    };
    let layout = Layout {
        face,
        forward,
        left: lateral,
        placed,
    };
    (graph, layout)
}

/// Object classes that no activity uses, for [`add_clutter`].
const CLUTTER: [&str; 8] = [
    "clutter-0",
    "clutter-1",
    "clutter-2",
    "clutter-3",
    "clutter-4",
    "clutter-5",
    "clutter-6",
    "clutter-7",
];

/// Adds `extra` objects to every graph, of classes no activity uses, anywhere
/// in the camera's view (0.6-2.5 m away): larger graphs with the same
/// activities, for measuring how cost grows with graph size (`hoi synth
/// homecare --extra-objects`). Drawn from their own stream of `seed`, so the
/// scenes themselves are those of `extra = 0`.
pub fn add_clutter(graphs: &mut [Graph], extra: usize, seed: u64) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(7);
    for g in graphs {
        for _ in 0..extra {
            let z = rng.random_range(0.6f32..2.5);
            let at = Vector3::new(
                rng.random_range(-0.8f32..0.8) * z,
                rng.random_range(-0.5f32..0.6) * z,
                z,
            );
            let name = CLUTTER[rng.random_range(0..CLUTTER.len())];
            let (object, pos) = observe(&mut rng, name, at);
            g.nodes.push(Node {
                object,
                pos,
                ..Node::default()
            });
        }
    }
}

/// A detection: depth noise grows with distance.
pub(super) fn observe(rng: &mut ChaCha8Rng, name: &str, at: Vector3<f32>) -> (String, [f32; 3]) {
    let sigma = 0.01 + 0.015 * at.z.max(0.0);
    let noisy = at + Vector3::new(gaussian(rng), gaussian(rng), gaussian(rng)) * sigma;
    (name.to_string(), [noisy.x, noisy.y, noisy.z])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clutter_adds_objects_and_keeps_the_scenes() {
        let plain = homecare(20, 3);
        let mut more = plain.clone();
        add_clutter(&mut more, 4, 3);
        for (a, b) in plain.iter().zip(&more) {
            assert_eq!(b.nodes.len(), a.nodes.len() + 4);
            assert_eq!(b.nodes[..a.nodes.len()], a.nodes[..]);
            assert!(
                b.nodes[a.nodes.len()..]
                    .iter()
                    .all(|n| n.object.starts_with("clutter-"))
            );
        }
    }

    /// Without `--skeleton` the generator writes what it wrote before keypoints
    /// existed, byte for byte, so the seed's setup trains to the same figures:
    /// SHA-256 of the canonical CSV the binary of 9291c9d wrote for
    /// `hoi synth homecare` (defaults) and for `--per-scenario 50 --seed 3
    /// --activities eating,reading,working,studying`.
    #[test]
    fn default_output_is_byte_for_byte_unchanged() {
        use sha2::{Digest, Sha256};
        let hash = |graphs: &[Graph]| {
            let mut bytes = Vec::new();
            crate::data::write_canonical(&mut bytes, graphs).unwrap();
            format!("{:x}", Sha256::digest(&bytes))
        };
        assert_eq!(
            hash(&homecare(1000, 0)),
            "4cfd9247a250e84282ca60174cc01f784412c66956dd1254634c049a7a15bcab"
        );
        let four = ["eating", "reading", "working", "studying"];
        assert_eq!(
            hash(&homecare_of(&four, 50, 3).unwrap()),
            "d767d714fdf0d0d26ecea8fe00c76d29fcd89c8cda32dc5efae4843dcfd09c02"
        );
    }

    #[test]
    fn deterministic_for_a_seed() {
        assert_eq!(homecare(20, 3), homecare(20, 3));
        assert_ne!(homecare(20, 3), homecare(20, 4));
    }

    #[test]
    fn follows_table_one() {
        let gs = homecare(200, 1);
        assert_eq!(gs.len(), 1200);
        let has = |g: &Graph, o: &str| g.nodes.iter().any(|n| n.object == o);
        for g in &gs {
            assert_eq!(g.nodes[0].object, "face");
            assert!(g.nodes.len() >= 2);
        }
        // "Always used": salad in eating, book in reading, missing only when the
        // camera missed it.
        let share = |label: &str, o: &str| {
            let of: Vec<&Graph> = gs
                .iter()
                .filter(|g| g.label.as_deref() == Some(label))
                .collect();
            assert_eq!(of.len(), 400);
            of.iter().filter(|g| has(g, o)).count() as f64 / of.len() as f64
        };
        assert!(share("eating", "salad") > 0.85);
        assert!(share("reading", "book") > 0.85);
        // Idle food lies on working desks too, so food alone does not say "eating".
        assert!(share("working", "salad") > 0.2);
        // The scenarios are interleaved: the first sixth is not one scenario.
        assert!(
            gs[..200]
                .iter()
                .any(|g| g.label.as_deref() == Some("reading"))
        );
    }

    #[test]
    fn chosen_activities_only() {
        let gs = homecare_of(&["studying", "reading"], 10, 1).unwrap();
        assert_eq!(gs.len(), 40);
        let studying = gs
            .iter()
            .filter(|g| g.label.as_deref() == Some("studying"))
            .count();
        assert_eq!(studying, 20);
        assert!(
            homecare_of(&["cooking"], 10, 1)
                .unwrap_err()
                .to_string()
                .contains("cooking")
        );
        assert_eq!(homecare_of(&TABLE_ONE, 5, 3).unwrap(), homecare(5, 3));
    }

    /// The object set alone must not solve the task: a classifier that knows only
    /// which objects are present (the majority label of each set) stays far below
    /// what positions allow.
    #[test]
    fn object_set_alone_does_not_solve_it() {
        let mut gs = homecare(500, 2);
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        rand::seq::SliceRandom::shuffle(gs.as_mut_slice(), &mut rng);
        let (train, test) = gs.split_at(2000);
        let acc = crate::eval::object_set_baseline(train, test);
        assert!(acc < 0.85, "object-set-only accuracy {acc}");
    }
}
