//! `hoi synth`: generated datasets.

use std::path::PathBuf;

use anyhow::Result;
use clap::Subcommand;

use crate::data;
use crate::synth::{
    self,
    factory::{self, FactoryOptions, Starts},
};

#[derive(Subcommand, Debug)]
pub enum SynthKind {
    /// A worker walking to one of four factory stations, seen by 1-5 robots
    /// (the industrial seed): sequences with frame, robot and pose columns.
    Factory {
        #[arg(long)]
        out: PathBuf,
        #[arg(long, default_value_t = 200)]
        sequences: usize,
        /// Robots watching (1-5 in the seed; any number works).
        #[arg(long, default_value_t = 5)]
        robots: usize,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Seeds where the standing robots are: keep it for a test set of the
        /// same floor.
        #[arg(long, default_value_t = 0)]
        layout_seed: u64,
        /// Robots start anywhere and drive at a constant velocity (the seed's
        /// "real-time" rows).
        #[arg(long)]
        moving_robots: bool,
        /// Start positions: all, or one half of the floor's cells (seen) or the
        /// other (unseen), to hold start positions out of training.
        #[arg(long, value_enum, default_value = "all")]
        starts: Starts,
        /// Keep every k-th frame (1 = 30 fps; 3 = 10 fps, a third of the rows).
        #[arg(long, default_value_t = 1)]
        frame_step: u64,
    },
    /// Homecare scenes after the seed's Table 1 (eating / reading / working);
    /// with --skeleton, a body in each and two pairs only the body separates.
    Homecare {
        #[arg(long)]
        out: PathBuf,
        #[arg(long, default_value_t = 1000)]
        per_scenario: usize,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Comma-separated activities: eating, reading, working (Table 1), studying
        /// [default: eating,reading,working]. With --skeleton: eating,
        /// clearing_table, reading, arranging_books, working [default: all five].
        #[arg(long, value_delimiter = ',')]
        activities: Option<Vec<String>>,
        /// Give every scene the person's body: COCO-17 keypoints (3-D, metres,
        /// with a `confidence` column) posed by the activity, with jitter, missed
        /// points and an occluded limb; eating / clearing_table and reading /
        /// arranging_books share their objects' layout, so only the body tells
        /// them apart (docs/skeleton.md).
        #[arg(long, conflicts_with = "wide")]
        skeleton: bool,
        /// Write the seed's wide format instead: --out is a folder with one
        /// pattern file per activity, each a recording of --per-scenario scenes
        /// held for --frames frames (2 Hz), detections jittering frame to frame.
        #[arg(long)]
        wide: bool,
        /// With --wide: frames each scene is held for.
        #[arg(long, default_value_t = 20, value_parser = super::flags::at_least_one, requires = "wide")]
        frames: usize,
        /// Add this many objects to every scene, of classes no activity uses
        /// (`clutter-0` … `clutter-7`), anywhere in view: larger graphs of the
        /// same activities, for measuring how cost grows with graph size.
        #[arg(long, default_value_t = 0, conflicts_with = "wide")]
        extra_objects: usize,
    },
}

pub fn run(kind: SynthKind) -> Result<()> {
    match kind {
        SynthKind::Homecare {
            out,
            per_scenario,
            seed,
            activities,
            wide,
            frames,
            extra_objects,
            skeleton,
        } => {
            if per_scenario == 0 {
                anyhow::bail!("--per-scenario 0: expected at least 1 graph per scenario");
            }
            let names: Vec<&str> = match &activities {
                Some(a) => a.iter().map(String::as_str).collect(),
                None if skeleton => synth::skeleton::SKELETON_ACTIVITIES.to_vec(),
                None => synth::TABLE_ONE.to_vec(),
            };
            if let Some(twice) = names
                .iter()
                .enumerate()
                .find_map(|(i, a)| names[..i].contains(a).then_some(*a))
            {
                anyhow::bail!("--activities names {twice:?} twice: name each activity once");
            }
            if wide {
                return write_wide(&out, &names, per_scenario, frames, seed);
            }
            let mut graphs = if skeleton {
                synth::skeleton::homecare_skeleton(&names, per_scenario, seed)?
            } else {
                synth::homecare_of(&names, per_scenario, seed)?
            };
            synth::add_clutter(&mut graphs, extra_objects, seed);
            let mut bytes = Vec::new();
            data::write_canonical(&mut bytes, &graphs)?;
            crate::files::write_data(&out, &bytes)?;
            eprintln!(
                "wrote {} graphs ({} per scenario × {} scenarios of {}) to {}",
                graphs.len(),
                per_scenario,
                graphs.len() / per_scenario,
                names.join(", "),
                out.display()
            );
        }
        SynthKind::Factory {
            out,
            sequences,
            robots,
            seed,
            layout_seed,
            moving_robots,
            starts,
            frame_step,
        } => {
            if sequences == 0 || robots == 0 || frame_step == 0 {
                anyhow::bail!("--sequences, --robots and --frame-step must be at least 1");
            }
            let graphs = factory::factory(&FactoryOptions {
                sequences,
                robots,
                seed,
                layout_seed,
                moving: moving_robots,
                starts,
                frame_step,
            });
            let mut bytes = Vec::new();
            data::write_canonical(&mut bytes, &graphs)?;
            crate::files::write_data(&out, &bytes)?;
            // The goals the file holds, which a few sequences may not cover.
            let goals =
                data::Vocabulary::from_names(graphs.iter().filter_map(|g| g.label.as_deref()));
            eprintln!(
                "wrote {} seen by {} ({} robot graphs, goals {}) to {}",
                crate::report::plural(sequences, "sequence"),
                crate::report::plural(robots, "robot"),
                graphs.len(),
                goals.names().join(", "),
                out.display()
            );
        }
    }
    Ok(())
}

/// `synth homecare --wide`: pattern files, `state.csv` and the id map.
fn write_wide(
    out: &std::path::Path,
    activities: &[&str],
    scenes: usize,
    frames: usize,
    seed: u64,
) -> Result<()> {
    let recordings = synth::wide_recordings(activities, scenes, frames, seed)?;
    let names = synth::wide_id_map();
    std::fs::create_dir_all(out)?;
    let mut state = String::from("state\n");
    for (i, r) in recordings.iter().enumerate() {
        let mut text = String::new();
        for (t, frame) in r.frames.iter().enumerate() {
            text.push_str(&format!("{:.3}", 1_700_000_000.0 + 0.5 * t as f64));
            for (object, p) in frame {
                let id = names
                    .iter()
                    .position(|n| n == object)
                    .expect("a mapped class");
                text.push_str(&format!(",{id}.0,{:.4},{:.4},{:.4}", p[0], p[1], p[2]));
            }
            text.push('\n');
        }
        crate::files::write_data(&out.join(format!("pattern{i}.csv")), text.as_bytes())?;
        state.push_str(&r.activity);
        state.push('\n');
    }
    crate::files::write_data(&out.join("state.csv"), state.as_bytes())?;
    let map: serde_json::Map<String, serde_json::Value> = names
        .iter()
        .enumerate()
        .map(|(i, n)| (i.to_string(), serde_json::Value::from(*n)))
        .collect();
    crate::files::write_data(
        &out.join("names.json"),
        serde_json::to_string(&map)?.as_bytes(),
    )?;
    eprintln!(
        "wrote {} in the seed's wide format to {}: {} of {} scenes held {} frames each",
        crate::report::plural(recordings.len(), "recording"),
        out.display(),
        crate::report::plural(scenes * frames, "frame"),
        scenes,
        frames
    );
    Ok(())
}
