//! `hoi synth factory`: a worker walks to one of four stations on a factory floor
//! while 1–5 robots watch, after the industrial seed (its Table I and §III).
//!
//! The floor is 16 m × 11 m (world frame: x east, y north, z up) with the four
//! stations near its corners. Each sequence draws a start (away from the goal), a
//! curved path through a random waypoint, a walking speed and a short dwell at
//! the goal, at 30 frames per second, 80–400 frames. The robots stand where the
//! floor's layout puts them (the same for every sequence of a `layout_seed`, as
//! the seed's fixed Carter robots), or, with `moving`, start anywhere and drive
//! at a constant velocity (its "real-time" tests). Each sees what lies in its
//! camera's field of view and range, in its own frame (x forward, y left, z up). Its detections get noisier and more often
//! dropped with distance; a frame where it missed the worker gives no graph.
//! The worker's detection carries a 17-keypoint × 2 pose vector as a pose
//! detector would report it from that robot: keypoints projected into its image
//! and normalised by the person's box, so that heading and gait show.

use nalgebra::{Rotation3, Vector2, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::homecare::gaussian;
use crate::data::{Graph, Node};

const FLOOR: (f32, f32) = (16.0, 11.0);
const FPS: f32 = 30.0;
/// Half the horizontal field of view: 90° in all.
const FOV_HALF: f32 = std::f32::consts::FRAC_PI_4;
const RANGE: f32 = 10.0;
const CAMERA_HEIGHT: f32 = 0.6;
/// The person's class (the star graph's centre; `data.anchor = "person"`).
pub const PERSON: &str = "person";

/// One station of Table I: a goal label and its objects (name, offset from the
/// station's centre, height).
struct Station {
    label: &'static str,
    centre: (f32, f32),
    objects: &'static [(&'static str, (f32, f32), f32)],
}

const STATIONS: [Station; 4] = [
    Station {
        label: "storage_area",
        centre: (2.5, 8.5),
        objects: &[
            ("crate", (-1.2, 0.8), 0.4),
            ("crate", (-0.2, 1.4), 0.4),
            ("box", (0.9, 0.9), 0.3),
            ("box", (-1.4, -0.4), 0.3),
            ("palette", (0.3, -0.2), 0.1),
        ],
    },
    Station {
        label: "workstation",
        centre: (13.5, 8.5),
        objects: &[
            ("desk", (0.0, 0.8), 0.75),
            ("chair", (0.0, -0.1), 0.45),
            ("storage_drawer", (1.2, 0.9), 0.5),
            ("computer", (0.2, 1.0), 1.0),
        ],
    },
    Station {
        label: "assembly_station",
        centre: (2.5, 2.5),
        objects: &[
            ("assembly_desk", (-0.4, -0.8), 0.9),
            ("chair", (0.4, 0.1), 0.45),
        ],
    },
    Station {
        label: "manufacturing_station",
        centre: (13.5, 2.5),
        objects: &[("machine", (0.6, -1.0), 1.2), ("table", (-0.8, -0.3), 0.8)],
    },
];

/// Where sequences may start: every cell of a 4 × 3 grid over the floor, or only
/// half of them (a checkerboard), so that a test set can hold out start positions.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Starts {
    All,
    /// Cells with an even (column + row): for training.
    Seen,
    /// The other cells: start positions training never saw.
    Unseen,
}

/// What to generate.
#[derive(Debug, Clone)]
pub struct FactoryOptions {
    pub sequences: usize,
    pub robots: usize,
    pub seed: u64,
    /// Seeds where the standing robots are (the same layout for train and test).
    pub layout_seed: u64,
    /// Robots drive at a constant velocity instead of standing still.
    pub moving: bool,
    pub starts: Starts,
    /// Keep every k-th frame (1 = 30 fps).
    pub frame_step: u64,
}

impl Default for FactoryOptions {
    fn default() -> Self {
        Self {
            sequences: 200,
            robots: 5,
            seed: 0,
            layout_seed: 0,
            moving: false,
            starts: Starts::All,
            frame_step: 1,
        }
    }
}

/// The station labels, in generation order.
pub fn labels() -> Vec<&'static str> {
    STATIONS.iter().map(|s| s.label).collect()
}

struct Robot {
    position: Vector2<f32>,
    velocity: Vector2<f32>,
    heading: f32,
}

impl Robot {
    fn at_frame(&self, frame: f32) -> Vector2<f32> {
        // Constant velocity, reflected at the floor's edges (1 m margin).
        let raw = self.position + self.velocity * (frame / FPS);
        let fold = |v: f32, lo: f32, hi: f32| {
            let span = hi - lo;
            let t = (v - lo).rem_euclid(2.0 * span);
            lo + if t > span { 2.0 * span - t } else { t }
        };
        Vector2::new(
            fold(raw.x, 1.0, FLOOR.0 - 1.0),
            fold(raw.y, 1.0, FLOOR.1 - 1.0),
        )
    }

    /// A world point in the robot's frame (x forward, y left, z up from the floor).
    fn to_local(&self, at: Vector2<f32>, world: Vector3<f32>) -> Vector3<f32> {
        let d = Vector3::new(world.x - at.x, world.y - at.y, world.z);
        Rotation3::from_axis_angle(&Vector3::z_axis(), -self.heading) * d
    }
}

fn sample_start(rng: &mut ChaCha8Rng, starts: Starts) -> Vector2<f32> {
    loop {
        let p = Vector2::new(
            rng.random_range(0.8..FLOOR.0 - 0.8),
            rng.random_range(0.8..FLOOR.1 - 0.8),
        );
        let cell = (p.x / (FLOOR.0 / 4.0)) as usize + (p.y / (FLOOR.1 / 3.0)) as usize;
        let ok = match starts {
            Starts::All => true,
            Starts::Seen => cell.is_multiple_of(2),
            Starts::Unseen => !cell.is_multiple_of(2),
        };
        if ok {
            return p;
        }
    }
}

/// The worker's path: positions, headings and gait phase per frame.
struct Walk {
    positions: Vec<Vector2<f32>>,
    headings: Vec<f32>,
    /// Gait phase (radians) and swing amplitude (0 when standing).
    gait: Vec<(f32, f32)>,
}

fn walk(rng: &mut ChaCha8Rng, goal: usize, starts: Starts) -> Walk {
    let station = &STATIONS[goal];
    let c = Vector2::new(station.centre.0, station.centre.1);
    // Arrive on the side of the station that faces the floor's centre.
    let centre = Vector2::new(FLOOR.0 / 2.0, FLOOR.1 / 2.0);
    let target = c + (centre - c).normalize() * 1.3;
    for _ in 0..200 {
        let start = sample_start(rng, starts);
        let speed: f32 = rng.random_range(0.9..1.5);
        let dwell = rng.random_range(15..60);
        let chord = target - start;
        let length = chord.norm();
        if length < 2.5 {
            continue;
        }
        let normal = Vector2::new(-chord.y, chord.x) / length;
        let waypoint = start
            + chord * rng.random_range(0.3..0.7)
            + normal * (length * rng.random_range(-0.3..0.3));
        // A quadratic Bézier through the waypoint's pull, sampled by arc length.
        let point = |t: f32| {
            start * ((1.0 - t) * (1.0 - t)) + waypoint * (2.0 * t * (1.0 - t)) + target * (t * t)
        };
        let mut dense: Vec<Vector2<f32>> = Vec::new();
        let mut arc = vec![0f32];
        for i in 0..=400 {
            let p = point(i as f32 / 400.0);
            if let Some(&q) = dense.last() {
                arc.push(arc.last().copied().unwrap_or(0.0) + (p - q).norm());
            }
            dense.push(p);
        }
        let total = *arc.last().expect("points");
        let walking = (total / speed * FPS).ceil() as usize;
        let frames = walking + dwell;
        if !(80..=400).contains(&frames) {
            continue;
        }
        let mut w = Walk {
            positions: Vec::with_capacity(frames),
            headings: Vec::with_capacity(frames),
            gait: Vec::with_capacity(frames),
        };
        let sway = rng.random_range(0.02..0.06);
        let mut phase: f32 = rng.random_range(0.0..std::f32::consts::TAU);
        for f in 0..frames {
            let s = (f as f32 * speed / FPS).min(total);
            let k = arc.partition_point(|&a| a < s).min(dense.len() - 1);
            let ahead = dense[(k + 1).min(dense.len() - 1)] - dense[k.saturating_sub(1)];
            let heading = ahead.y.atan2(ahead.x);
            let moving = f < walking;
            if moving {
                phase += std::f32::consts::TAU * speed / 1.4 / FPS;
            }
            let side = Vector2::new(-heading.sin(), heading.cos());
            let p = dense[k] + side * (sway * phase.sin() * f32::from(u8::from(moving)));
            w.positions.push(p);
            w.headings.push(match w.headings.last() {
                Some(&h) if !moving => h,
                _ => heading,
            });
            w.gait.push((phase, if moving { 1.0 } else { 0.0 }));
        }
        return w;
    }
    unreachable!("a start 80-400 frames from the goal exists for every station")
}

/// The 17 COCO keypoints of a person in their own frame (x forward, y left, z up).
fn skeleton(phase: f32, amplitude: f32) -> [Vector3<f32>; 17] {
    let leg = 0.3 * amplitude * phase.sin();
    let arm = -0.22 * amplitude * phase.sin();
    let v = Vector3::new;
    [
        v(0.10, 0.0, 1.62),       // nose
        v(0.08, 0.035, 1.66),     // left eye
        v(0.08, -0.035, 1.66),    // right eye
        v(0.0, 0.08, 1.63),       // left ear
        v(0.0, -0.08, 1.63),      // right ear
        v(0.0, 0.20, 1.42),       // left shoulder
        v(0.0, -0.20, 1.42),      // right shoulder
        v(0.5 * arm, 0.23, 1.13), // left elbow
        v(-0.5 * arm, -0.23, 1.13),
        v(arm, 0.24, 0.86), // left wrist
        v(-arm, -0.24, 0.86),
        v(0.0, 0.12, 0.95), // left hip
        v(0.0, -0.12, 0.95),
        v(0.5 * leg, 0.12, 0.50), // left knee
        v(-0.5 * leg, -0.12, 0.50),
        v(leg, 0.12, 0.08), // left ankle
        v(-leg, -0.12, 0.08),
    ]
}

/// The pose vector a detector would report: keypoints projected by a pinhole
/// camera at the robot, relative to the box centre, divided by the box height.
fn pose_seen(
    rng: &mut ChaCha8Rng,
    robot: &Robot,
    robot_at: Vector2<f32>,
    worker: Vector2<f32>,
    heading: f32,
    gait: (f32, f32),
) -> Vec<f32> {
    let body = Rotation3::from_axis_angle(&Vector3::z_axis(), heading);
    let image: Vec<(f32, f32)> = skeleton(gait.0, gait.1)
        .iter()
        .map(|k| {
            let world = Vector3::new(worker.x, worker.y, 0.0) + body * k;
            let local = robot.to_local(robot_at, world);
            let depth = local.x.max(0.3);
            (-local.y / depth, -(local.z - CAMERA_HEIGHT) / depth)
        })
        .collect();
    let (mut lo, mut hi) = ((f32::MAX, f32::MAX), (f32::MIN, f32::MIN));
    for &(u, v) in &image {
        lo = (lo.0.min(u), lo.1.min(v));
        hi = (hi.0.max(u), hi.1.max(v));
    }
    let (cu, cv) = ((lo.0 + hi.0) / 2.0, (lo.1 + hi.1) / 2.0);
    let h = (hi.1 - lo.1).max(1e-3);
    image
        .iter()
        .flat_map(|&(u, v)| [(u - cu) / h, (v - cv) / h])
        .map(|x| x + 0.04 * gaussian(rng))
        .collect()
}

/// A detection of `world` by `robot`: `None` when out of view or dropped.
fn detect(
    rng: &mut ChaCha8Rng,
    robot: &Robot,
    robot_at: Vector2<f32>,
    world: Vector3<f32>,
) -> Option<[f32; 3]> {
    let local = robot.to_local(robot_at, world);
    let d = local.norm();
    if d > RANGE || local.x <= 0.2 || local.y.atan2(local.x).abs() > FOV_HALF {
        return None;
    }
    if rng.random::<f32>() < 0.02 + 0.04 * d {
        return None;
    }
    let sigma = 0.03 + 0.04 * d;
    Some([
        local.x + sigma * gaussian(rng),
        local.y + sigma * gaussian(rng),
        local.z + sigma * gaussian(rng),
    ])
}

/// Where robot k of a fixed layout stands and looks (x, y, heading in degrees):
/// the middle of the south wall looking at the two western stations, the
/// middle of the north wall looking at the two eastern ones, then the west and
/// east walls looking along the floor, then its centre; jittered by the
/// layout's RNG. Robots beyond five stand at random places facing the centre.
const LAYOUT: [(f32, f32, f32); 5] = [
    (8.0, 0.8, 150.0),
    (8.0, 10.2, -30.0),
    (0.8, 5.5, 0.0),
    (15.2, 5.5, 180.0),
    (8.0, 5.5, 150.0),
];

fn fixed_robots(rng: &mut ChaCha8Rng, n: usize) -> Vec<Robot> {
    let centre = Vector2::new(FLOOR.0 / 2.0, FLOOR.1 / 2.0);
    (0..n)
        .map(|k| {
            let (position, heading) = match LAYOUT.get(k) {
                Some(&(x, y, degrees)) => (
                    Vector2::new(
                        x + rng.random_range(-0.5..0.5),
                        y + rng.random_range(-0.3..0.3),
                    ),
                    degrees.to_radians() + rng.random_range(-0.17..0.17),
                ),
                None => {
                    let p = Vector2::new(
                        rng.random_range(1.0..FLOOR.0 - 1.0),
                        rng.random_range(1.0..FLOOR.1 - 1.0),
                    );
                    let to_centre = centre - p;
                    (p, to_centre.y.atan2(to_centre.x))
                }
            };
            Robot {
                position,
                velocity: Vector2::zeros(),
                heading,
            }
        })
        .collect()
}

/// Robots anywhere on the floor, facing its centre (± 25°), driving at a
/// constant 0.3–0.6 m/s in a random direction.
fn moving_robots(rng: &mut ChaCha8Rng, n: usize) -> Vec<Robot> {
    let centre = Vector2::new(FLOOR.0 / 2.0, FLOOR.1 / 2.0);
    (0..n)
        .map(|_| {
            let position = Vector2::new(
                rng.random_range(1.0..FLOOR.0 - 1.0),
                rng.random_range(1.0..FLOOR.1 - 1.0),
            );
            let to_centre = centre - position;
            let heading = to_centre.y.atan2(to_centre.x) + rng.random_range(-0.44..0.44);
            let a: f32 = rng.random_range(0.0..std::f32::consts::TAU);
            Robot {
                position,
                velocity: Vector2::new(a.cos(), a.sin()) * rng.random_range(0.3..0.6),
                heading,
            }
        })
        .collect()
}

/// Robot ids as written in the `robot` column.
pub fn robot_id(r: usize) -> String {
    format!("r{r}")
}

/// The sequences (one sample each, goals in turn), one graph per frame and robot
/// that saw the worker. Deterministic for the options.
pub fn factory(opts: &FactoryOptions) -> Vec<Graph> {
    let mut out = Vec::new();
    let mut layout_rng = ChaCha8Rng::seed_from_u64(opts.layout_seed);
    layout_rng.set_stream(u64::MAX);
    let layout = fixed_robots(&mut layout_rng, opts.robots);
    for s in 0..opts.sequences {
        // One stream per sequence: a sequence does not depend on how many precede it.
        let mut rng = ChaCha8Rng::seed_from_u64(opts.seed);
        rng.set_stream(s as u64);
        let goal = s % STATIONS.len();
        let w = walk(&mut rng, goal, opts.starts);
        let moving;
        let robots = if opts.moving {
            moving = moving_robots(&mut rng, opts.robots);
            &moving
        } else {
            &layout
        };
        // The stations' objects, jittered a little per sequence.
        let objects: Vec<(&str, Vector3<f32>)> = STATIONS
            .iter()
            .flat_map(|st| {
                st.objects.iter().map(|&(name, (dx, dy), z)| {
                    (name, Vector3::new(st.centre.0 + dx, st.centre.1 + dy, z))
                })
            })
            .collect::<Vec<_>>()
            .into_iter()
            .map(|(name, p)| {
                let j = Vector3::new(0.1 * gaussian(&mut rng), 0.1 * gaussian(&mut rng), 0.0);
                (name, p + j)
            })
            .collect();
        let sample = format!("q{s:05}");
        for f in (0..w.positions.len()).step_by(opts.frame_step.max(1) as usize) {
            for (r, robot) in robots.iter().enumerate() {
                let at = robot.at_frame(f as f32);
                let worker = w.positions[f];
                let Some(pos) = detect(&mut rng, robot, at, Vector3::new(worker.x, worker.y, 0.9))
                else {
                    continue;
                };
                // The pose detector fails more often than the person detector,
                // and more often far away.
                let pose = pose_seen(&mut rng, robot, at, worker, w.headings[f], w.gait[f]);
                let d = (worker - at).norm();
                let pose = if rng.random::<f32>() < 0.1 + 0.02 * d {
                    Vec::new()
                } else {
                    pose
                };
                let mut nodes = vec![Node {
                    object: PERSON.into(),
                    pos,
                    pose,
                    ..Node::default()
                }];
                for &(name, p) in &objects {
                    if let Some(pos) = detect(&mut rng, robot, at, p) {
                        nodes.push(Node {
                            object: name.into(),
                            pos,
                            ..Node::default()
                        });
                    }
                }
                out.push(Graph {
                    sample: sample.clone(),
                    frame: f as u64,
                    robot: robot_id(r),
                    label: Some(STATIONS[goal].label.to_string()),
                    nodes,
                });
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn small(seed: u64) -> FactoryOptions {
        FactoryOptions {
            sequences: 8,
            robots: 3,
            seed,
            ..FactoryOptions::default()
        }
    }

    #[test]
    fn deterministic_for_a_seed() {
        assert_eq!(factory(&small(1)), factory(&small(1)));
        assert_ne!(factory(&small(1)), factory(&small(2)));
    }

    #[test]
    fn sequences_are_80_to_400_frames_and_every_graph_has_the_worker() {
        let gs = factory(&small(3));
        for s in 0..8 {
            let frames: Vec<u64> = gs
                .iter()
                .filter(|g| g.sample == format!("q{s:05}"))
                .map(|g| g.frame)
                .collect();
            let last = *frames.iter().max().unwrap();
            assert!(last < 400, "sequence {s}: frame {last}");
        }
        for g in &gs {
            assert_eq!(g.nodes[0].object, PERSON);
            assert!(g.nodes[0].pose.is_empty() || g.nodes[0].pose.len() == 34);
            assert!(g.nodes[0].pose.iter().all(|v| v.is_finite()));
            // In the robot's own frame: in front of it, within range.
            for n in &g.nodes {
                assert!(n.pos[0] > 0.0 && n.pos[0] < RANGE + 1.0, "{n:?}");
            }
        }
    }

    #[test]
    fn more_robots_see_more_frames() {
        let frames_seen = |robots| {
            let gs = factory(&FactoryOptions {
                sequences: 12,
                robots,
                ..FactoryOptions::default()
            });
            let mut keys: Vec<(String, u64)> =
                gs.into_iter().map(|g| (g.sample, g.frame)).collect();
            keys.sort();
            keys.dedup();
            keys.len()
        };
        assert!(frames_seen(1) < frames_seen(3));
    }

    #[test]
    fn moving_robots_see_a_standing_object_move() {
        // A palette seen by the same robot: still in the world, so its
        // position in the robot's frame changes only when the robot drives.
        let spread = |moving| {
            let gs = factory(&FactoryOptions {
                sequences: 8,
                robots: 3,
                moving,
                ..FactoryOptions::default()
            });
            let mut by_robot: std::collections::HashMap<(String, String), Vec<[f32; 3]>> =
                std::collections::HashMap::new();
            for g in &gs {
                for n in g.nodes.iter().filter(|n| n.object == "palette") {
                    by_robot
                        .entry((g.sample.clone(), g.robot.clone()))
                        .or_default()
                        .push(n.pos);
                }
            }
            by_robot
                .values()
                .filter(|p| p.len() > 10)
                .map(|p| {
                    let (a, b) = (p[0], p[p.len() - 1]);
                    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
                })
                .fold(0f32, f32::max)
        };
        let (still, moving) = (spread(false), spread(true));
        assert!(moving > 1.0 && still < moving / 2.0, "{still} vs {moving}");
    }

    #[test]
    fn held_out_starts_differ_from_seen_ones() {
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let cell = |p: Vector2<f32>| (p.x / 4.0) as usize + (p.y / (11.0 / 3.0)) as usize;
        for _ in 0..100 {
            assert_eq!(cell(sample_start(&mut rng, Starts::Seen)) % 2, 0);
            assert_eq!(cell(sample_start(&mut rng, Starts::Unseen)) % 2, 1);
        }
    }
}
