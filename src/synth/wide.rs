//! Homecare recordings in the seed's wide format (`hoi synth homecare
//! --wide`): scenes held for a number of frames while their detections
//! jitter and drop out, and the id-to-name map of such files.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::homecare::{gaussian, homecare_of, scene};
use super::scenarios::{OBJECTS, SCENARIOS, Scenario};

/// One activity's recording in the seed's wide format: `scenes` scenes of it
/// one after another, each held for `frames` frames while its detections
/// jitter (σ = 1 cm a frame) and, now and then (5 %), one drops out: what a
/// robot at 2 Hz records of a person who sits a while, then moves.
pub struct Recording {
    pub activity: String,
    /// Frames in order, each a list of detections.
    pub frames: Vec<Vec<(String, [f32; 3])>>,
}

/// A recording per activity (both scenarios alternate), deterministic for `seed`.
pub fn wide_recordings(
    activities: &[&str],
    scenes: usize,
    frames: usize,
    seed: u64,
) -> anyhow::Result<Vec<Recording>> {
    homecare_of(activities, 1, seed)?; // the activities exist
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut out = Vec::new();
    for a in activities {
        let chosen: Vec<&Scenario> = SCENARIOS.iter().filter(|s| s.activity == *a).collect();
        let mut recording = Recording {
            activity: a.to_string(),
            frames: Vec::with_capacity(scenes * frames),
        };
        for k in 0..scenes {
            let mut held = scene(&mut rng, chosen[k % chosen.len()]);
            while held.nodes.len() < 2 {
                held = scene(&mut rng, chosen[k % chosen.len()]);
            }
            for _ in 0..frames {
                let mut frame: Vec<(String, [f32; 3])> = Vec::new();
                for (i, n) in held.nodes.iter().enumerate() {
                    // The face is always detected; another object may drop out.
                    if i > 0 && rng.random_bool(0.05) {
                        continue;
                    }
                    let j = [gaussian(&mut rng), gaussian(&mut rng), gaussian(&mut rng)];
                    frame.push((n.object.clone(), [0, 1, 2].map(|d| n.pos[d] + 0.01 * j[d])));
                }
                if frame.len() < 2 {
                    frame = held
                        .nodes
                        .iter()
                        .map(|n| (n.object.clone(), n.pos))
                        .collect();
                }
                recording.frames.push(frame);
            }
        }
        out.push(recording);
    }
    Ok(out)
}

/// The id-to-name map of [`wide_recordings`] files: the face, then Table 1's
/// classes, as the seed's JSON maps ids.
pub fn wide_id_map() -> Vec<&'static str> {
    std::iter::once("face").chain(OBJECTS).collect()
}
