//! `hoi ablate`: the industrial seed's Table II on generated data. One factory
//! training set and one test set (another seed, the same floor); for robots 1..=R, history T in the chosen set, and pose on / off, a
//! GCN-GRU model is trained and tested on the same sequences, always predicting
//! from the first robot's point of view (it fuses what the others share). The
//! table is written as Markdown and CSV, with a check of each of Table II's
//! trends: accuracy grows with robots and with T, and the pose helps.

use crate::models::gcn_gru::config::SequenceConfig;
use crate::models::gcn_gru::config::TemporalConfig;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};

use crate::config::Config;
use crate::data::{self, LabelPolicy};
use crate::files;
use crate::models::family::Family;
use crate::report::plural;
use crate::synth::factory::{self, FactoryOptions};

/// What `hoi ablate` runs with: its flags as plain values (`cli/ablate.rs`).
#[derive(Debug, Clone)]
pub struct AblateOptions {
    /// A gcn-gru config (its data.path is replaced by the generated data).
    pub config: PathBuf,
    /// Use this sequence file instead of generating one.
    pub data: Option<PathBuf>,
    /// Where the runs, the data and the tables go.
    pub out: PathBuf,
    /// Generated training sequences (without --data).
    pub sequences: usize,
    /// Generated test sequences (another seed, the same floor layout): one
    /// test set for every cell, larger than a split would give.
    pub test_sequences: usize,
    /// Keep every k-th generated frame (3 = 10 fps).
    pub frame_step: u64,
    /// Up to this many robots.
    pub robots: usize,
    /// The histories T to compare.
    pub histories: Vec<usize>,
    /// Epochs per run (default: the config's).
    pub epochs: Option<usize>,
    pub quiet: bool,
}

/// One cell of the table.
#[derive(Debug, Clone)]
pub struct Cell {
    pub robots: usize,
    pub history: usize,
    pub pose: bool,
    pub accuracy: f64,
    pub windows: usize,
    pub seconds: f64,
}

pub fn run(opts: &AblateOptions) -> Result<()> {
    let base = Config::load(&opts.config)?;
    if base.model != super::GcnGru.kind() {
        bail!(
            "{}: hoi ablate compares gcn-gru settings; the config's model is {:?}",
            opts.config.display(),
            base.model
        );
    }
    if opts.robots == 0 || opts.histories.is_empty() {
        bail!("--robots and --histories need at least one value");
    }
    let (data_file, test_file) = match &opts.data {
        Some(d) => (d.clone(), None),
        None => (
            generate(opts, "factory.csv", opts.sequences, base.seed)?,
            Some(generate(
                opts,
                "factory-test.csv",
                opts.test_sequences,
                base.seed.wrapping_add(1),
            )?),
        ),
    };
    let view = point_of_view(opts, &data_file, test_file.as_deref())?;
    let mut cells = Vec::new();
    for robots in 1..=opts.robots {
        for &history in &opts.histories {
            for pose in [true, false] {
                let mut c = base.clone();
                c.data.path = Some(data_file.clone());
                c.data.test_path = test_file.clone();
                c.section_mut::<SequenceConfig>().robots = robots;
                c.section_mut::<SequenceConfig>().history = history;
                c.section_mut::<SequenceConfig>().views = vec![view.clone()];
                c.section_mut::<TemporalConfig>().pose = pose;
                if let Some(e) = opts.epochs {
                    c.train.epochs = e;
                }
                let cell = train_cell(c, &run_dir(&opts.out, robots, history, pose))?;
                if !opts.quiet {
                    eprintln!(
                        "{:<14} test accuracy {:>6.2} % on {} windows ({:.1} s)",
                        run_dir(Path::new(""), robots, history, pose).display(),
                        100.0 * cell.accuracy,
                        cell.windows,
                        cell.seconds
                    );
                }
                cells.push(cell);
            }
        }
    }
    let (markdown, csv) = (markdown(&cells, &opts.histories, &view), csv(&cells)?);
    files::write_atomic(&opts.out.join("ablation.md"), markdown.as_bytes())?;
    files::write_atomic(&opts.out.join("ablation.csv"), &csv)?;
    print!("{markdown}");
    eprintln!(
        "\nwrote {} and {}",
        opts.out.join("ablation.md").display(),
        opts.out.join("ablation.csv").display()
    );
    Ok(())
}

/// Writes `sequences` generated sequences to `opts.out/name`.
fn generate(opts: &AblateOptions, name: &str, sequences: usize, seed: u64) -> Result<PathBuf> {
    let file = opts.out.join(name);
    let graphs = factory::factory(&FactoryOptions {
        sequences,
        robots: opts.robots,
        seed,
        frame_step: opts.frame_step,
        ..FactoryOptions::default()
    });
    let mut bytes = Vec::new();
    data::write_canonical(&mut bytes, &graphs)?;
    files::write_data(&file, &bytes)?;
    if !opts.quiet {
        eprintln!(
            "generated {} seen by {} ({}) in {}",
            plural(sequences, "sequence"),
            plural(opts.robots, "robot"),
            plural(graphs.len(), "graph"),
            file.display()
        );
    }
    Ok(file)
}

/// The first robot id (sorted), the point of view of every run, once the data
/// is checked to hold `--robots` robots and every goal of the test data.
fn point_of_view(
    opts: &AblateOptions,
    data_file: &Path,
    test_file: Option<&Path>,
) -> Result<String> {
    let dataset = data::load(
        data_file,
        LabelPolicy::Required,
        None,
        data::Limits::default(),
    )?;
    let robots = crate::models::gcn_gru::encoding::robot_vocabulary(&dataset.graphs, opts.robots);
    // Every goal of the test data must be one the training data walks to,
    // checked before the first of many trainings.
    if let Some(test) = test_file {
        let seen = crate::data::Vocabulary::from_names(
            dataset.graphs.iter().filter_map(|g| g.label.as_deref()),
        );
        let test = data::load(test, LabelPolicy::Required, None, data::Limits::default())?;
        if let Some(missing) = test
            .graphs
            .iter()
            .filter_map(|g| g.label.as_deref())
            .find(|l| seen.get(l).is_none())
        {
            bail!(
                "--sequences {}: the generated training sequences never walk to {missing:?}, which the test sequences do: too few to see every goal (use --sequences 40 or more)",
                opts.sequences
            );
        }
    }
    if robots.len() < opts.robots {
        bail!(
            "{}: {} in the data, --robots asks for {}",
            data_file.display(),
            plural(robots.len(), "robot"),
            opts.robots
        );
    }
    Ok(robots.name(0).to_string())
}

/// Trains one cell's config into `dir` and reads its test report.
fn train_cell(config: Config, dir: &Path) -> Result<Cell> {
    let name = dir
        .file_name()
        .map_or(String::new(), |n| n.to_string_lossy().into_owned());
    let (robots, history, pose) = (
        config.section::<SequenceConfig>().robots,
        config.section::<SequenceConfig>().history,
        config.section::<TemporalConfig>().pose,
    );
    let started = Instant::now();
    crate::train::train_config(config, dir, true, crate::models::DISPATCH)
        .with_context(|| format!("ablation run {name}"))?;
    let seconds = started.elapsed().as_secs_f64();
    let report: serde_json::Value = serde_json::from_slice(
        &std::fs::read(dir.join("test/report.json"))
            .with_context(|| format!("{name}: no test report"))?,
    )?;
    Ok(Cell {
        robots,
        history,
        pose,
        accuracy: report["accuracy"].as_f64().unwrap_or(f64::NAN),
        windows: report["graphs"].as_u64().unwrap_or(0) as usize,
        seconds,
    })
}

fn find(cells: &[Cell], robots: usize, history: usize, pose: bool) -> Option<&Cell> {
    cells
        .iter()
        .find(|c| c.robots == robots && c.history == history && c.pose == pose)
}

/// Table II's layout (rows: robots and pose, columns: T), then the trend checks.
pub fn markdown(cells: &[Cell], histories: &[usize], view: &str) -> String {
    let max_robots = cells.iter().map(|c| c.robots).max().unwrap_or(0);
    let mut s = format!(
        "Test accuracy (%) of robot {view}'s prediction, by robots sharing and history T\n\n| robots | pose |"
    );
    for t in histories {
        s.push_str(&format!(" T-{t} |"));
    }
    s.push_str("\n|---|---|");
    s.push_str(&"---:|".repeat(histories.len()));
    s.push('\n');
    for r in 1..=max_robots {
        for pose in [true, false] {
            s.push_str(&format!("| {r} | {} |", if pose { "yes" } else { "no" }));
            for &t in histories {
                match find(cells, r, t, pose) {
                    Some(c) => s.push_str(&format!(" {:.2} |", 100.0 * c.accuracy)),
                    None => s.push_str(" – |"),
                }
            }
            s.push('\n');
        }
    }
    // Each trend as pairs that hold / pairs compared.
    let trend = |name: &str, pairs: Vec<(&Cell, &Cell)>| {
        if pairs.is_empty() {
            // One robot count, one history or no pose pair: nothing to compare.
            return format!("- {name}: no comparison in this grid\n");
        }
        let holds = pairs
            .iter()
            .filter(|(a, b)| b.accuracy > a.accuracy)
            .count();
        let mean: f64 = pairs
            .iter()
            .map(|(a, b)| b.accuracy - a.accuracy)
            .sum::<f64>()
            / pairs.len() as f64;
        format!(
            "- {name}: higher in {holds} of {} comparisons, by {:+.2} pp on average\n",
            pairs.len(),
            100.0 * mean
        )
    };
    let mut more_robots = Vec::new();
    let mut longer = Vec::new();
    let mut with_pose = Vec::new();
    for c in cells {
        if let Some(n) = find(cells, c.robots + 1, c.history, c.pose) {
            more_robots.push((c, n));
        }
        if let Some(next_t) = histories.iter().filter(|&&t| t > c.history).min()
            && let Some(n) = find(cells, c.robots, *next_t, c.pose)
        {
            longer.push((c, n));
        }
        if !c.pose
            && let Some(p) = find(cells, c.robots, c.history, true)
        {
            with_pose.push((c, p));
        }
    }
    s.push_str("\nTrends of Table II:\n\n");
    s.push_str(&trend("one robot more", more_robots));
    s.push_str(&trend("a longer history (next T)", longer));
    s.push_str(&trend("with the pose", with_pose));
    s
}

fn csv(cells: &[Cell]) -> Result<Vec<u8>> {
    let mut w = csv::Writer::from_writer(Vec::new());
    w.write_record([
        "robots",
        "history",
        "pose",
        "test_accuracy",
        "test_windows",
        "seconds",
    ])?;
    for c in cells {
        w.write_record([
            c.robots.to_string(),
            c.history.to_string(),
            c.pose.to_string(),
            format!("{:.6}", c.accuracy),
            c.windows.to_string(),
            format!("{:.1}", c.seconds),
        ])?;
    }
    Ok(w.into_inner()?)
}

pub fn run_dir(out: &Path, robots: usize, history: usize, pose: bool) -> PathBuf {
    out.join(format!(
        "r{robots}-t{history}-{}",
        if pose { "pose" } else { "nopose" }
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cell(robots: usize, history: usize, pose: bool, accuracy: f64) -> Cell {
        Cell {
            robots,
            history,
            pose,
            accuracy,
            windows: 10,
            seconds: 1.0,
        }
    }

    #[test]
    fn a_trend_with_nothing_to_compare_says_so() {
        // One robot count and one history: only the pose trend has pairs.
        let cells = [cell(1, 2, true, 0.8), cell(1, 2, false, 0.7)];
        let md = markdown(&cells, &[2], "r0");
        assert!(md.contains("no comparison in this grid"), "{md}");
        assert!(!md.contains("0 of 0"), "{md}");
        assert!(
            md.contains("higher in 1 of 1 comparisons, by +10.00 pp"),
            "{md}"
        );
    }
}
