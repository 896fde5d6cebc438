//! Starting a run: what `hoi train` is asked for ([`TrainOptions`]), the
//! config it resolves to, what the run starts from ([`RunStart`]), the run
//! directory made ready without touching a file hoi did not write, and the
//! model side of it all, passed in from above as a [`Dispatch`] (so that the
//! pipeline names no model).

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};

use super::{Learner, Part, Phases, controls, fit};
use crate::checkpoint::{self, CheckArchitecture};
use crate::config::{Backend, Config};
use crate::data::Vocabulary;
use crate::{device, files};

/// What `hoi train` is asked for (its flags, in `cli/train.rs`): a new run
/// from a config, `resume` an interrupted one, or `from` a trained run taught
/// the new labels and objects of `data`. `None` keeps the config's value.
#[derive(Debug, Clone, Default)]
pub struct TrainOptions {
    pub config: Option<PathBuf>,
    pub data: Option<PathBuf>,
    pub test_data: Option<PathBuf>,
    /// The run directory [default: runs/<config name>].
    pub out: Option<PathBuf>,
    /// Epochs in all; with `resume`, the run's new total.
    pub epochs: Option<usize>,
    pub device: Option<Backend>,
    pub seed: Option<u64>,
    pub split: Option<crate::config::SplitRule>,
    /// `KEY=VALUE` config overrides, checked like the file.
    pub sets: Vec<String>,
    pub resume: Option<PathBuf>,
    pub from: Option<PathBuf>,
    /// Replace the run in `out` (hoi's own files only).
    pub force: bool,
    pub quiet: bool,
}

/// The model families as the pipeline reaches them: given by the layer above
/// ([`crate::models::DISPATCH`]), so that training names no model.
#[derive(Clone, Copy)]
pub struct Dispatch {
    /// Trains a validated config as a [`RunStart`] says: the family of
    /// `config.model` builds its [`Learner`] and calls [`start`].
    pub train: fn(Config, &RunStart) -> Result<()>,
    /// Checks a checkpoint card's architecture ([`checkpoint::load`]).
    pub check_architecture: CheckArchitecture,
}

/// Runs `hoi train` with the families of `models`; returns the run directory.
pub fn run(opts: &TrainOptions, models: Dispatch) -> Result<PathBuf> {
    let started = Instant::now();
    let mut base = None;
    let (mut config, out, resume) = match (&opts.resume, &opts.from) {
        (Some(dir), _) => (Config::load(&dir.join("config.toml"))?, dir.clone(), true),
        (None, Some(from)) => {
            let ck = checkpoint::load(&checkpoint::path(from, "best"), models.check_architecture)?;
            let config = ck.card.config.clone().with_sets(&opts.sets)?;
            base = Some(TaughtFrom {
                objects: ck.card.objects,
                labels: ck.card.labels,
                weights: ck.model,
            });
            let out = opts.out.clone().unwrap_or_else(|| {
                let mut name = from.file_name().unwrap_or_default().to_os_string();
                name.push("-taught");
                from.with_file_name(name)
            });
            (config, out, false)
        }
        (None, None) => {
            let config = Config::resolve(opts.config.as_deref(), &opts.sets)?;
            let out = opts
                .out
                .clone()
                .unwrap_or_else(|| default_run_dir(opts.config.as_deref(), ""));
            (config, out, false)
        }
    };
    if let Some(e) = opts.epochs {
        // The cosine's length is the run's epochs: changed mid-run, the rate
        // would jump back up and a later resume would compute another one.
        if resume
            && config.train.schedule == crate::config::Schedule::Cosine
            && e != config.train.epochs
        {
            bail!(
                "--resume --epochs {e}: this run's cosine schedule spans its {} epochs; a longer run is a new run (hoi train --config {}/config.toml --out NEW)",
                config.train.epochs,
                out.display()
            );
        }
        config.train.epochs = e;
    }
    if !resume {
        opts.override_data(&mut config)?;
    }
    if let Some(d) = opts.device {
        config.train.device = d;
    }
    config.validate()?;
    let run = RunStart {
        out: out.clone(),
        resume,
        force: opts.force,
        quiet: opts.quiet,
        taught_from: base,
        started,
        check_architecture: models.check_architecture,
    };
    (models.train)(config, &run)?;
    Ok(out)
}

/// What a run starts from, besides its config: where it goes, whether it
/// continues one there (`--resume`) or may replace one (`--force`), and the
/// trained run it is taught more from (`--from`).
pub struct RunStart {
    pub out: PathBuf,
    pub resume: bool,
    pub force: bool,
    pub quiet: bool,
    pub taught_from: Option<TaughtFrom>,
    /// When the command started (its time line covers everything).
    pub started: Instant,
    /// How the run's checkpoints are checked when read back ([`Dispatch`]).
    pub check_architecture: CheckArchitecture,
}

/// The vocabularies of a run being taught more (`--from`), and its weights.
pub struct TaughtFrom {
    pub objects: Vocabulary,
    pub labels: Vocabulary,
    pub weights: Vec<checkpoint::weights::NamedTensor>,
}

impl RunStart {
    /// The error of a family that cannot grow a trained run (`kind`;
    /// [`crate::config::FamilyInfo::grows`]).
    pub fn refuse_taught_from(&self, kind: &str) -> Result<()> {
        if self.taught_from.is_some() {
            bail!(
                "--from (teaching a trained run more classes) is for {} models; train a {kind} model afresh on the new data",
                crate::config::families::names_where(|f| f.grows)
            );
        }
        Ok(())
    }
}

impl TrainOptions {
    /// What the flags say of a new run's data and split (`--data`,
    /// `--test-data`, `--seed`, `--split`), over the config's; data paths are
    /// stored absolute in the run's config.toml, so that `--resume` finds the
    /// data from any working folder.
    pub(crate) fn override_data(&self, config: &mut Config) -> Result<()> {
        if let Some(d) = &self.data {
            config.data.path = Some(d.clone());
        }
        if let Some(d) = &self.test_data {
            config.data.test_path = Some(d.clone());
        }
        if let Some(s) = self.seed {
            config.seed = s;
        }
        if let Some(rule) = self.split {
            config.data.split = rule;
        }
        for path in [&mut config.data.path, &mut config.data.test_path]
            .into_iter()
            .flatten()
        {
            *path = std::path::absolute(&*path)
                .with_context(|| format!("cannot resolve {}", path.display()))?;
        }
        Ok(())
    }
}

/// `runs/<config name><suffix>`: where a run goes without `--out`.
pub(crate) fn default_run_dir(config: Option<&Path>, suffix: &str) -> PathBuf {
    let stem = config
        .and_then(|p| p.file_stem())
        .and_then(|s| s.to_str())
        .unwrap_or("run");
    PathBuf::from("runs").join(format!("{stem}{suffix}"))
}

/// Trains `config` into the run directory `out`, replacing a run there (for
/// commands that train many models, such as `hoi ablate`), with the
/// families of `models`.
pub fn train_config(config: Config, out: &Path, quiet: bool, models: Dispatch) -> Result<()> {
    let run = RunStart {
        out: out.to_path_buf(),
        resume: false,
        force: true,
        quiet,
        taught_from: None,
        started: Instant::now(),
        check_architecture: models.check_architecture,
    };
    config.validate()?;
    (models.train)(config, &run)
}

/// Creates (or, resuming, tidies) the run directory, then trains.
pub(crate) fn start<L: Learner>(learner: &L, run: &RunStart) -> Result<()> {
    let (out, resume, force, quiet, started) = (
        run.out.as_path(),
        run.resume,
        run.force,
        run.quiet,
        run.started,
    );
    let taught_from = run.taught_from.as_ref().map(|t| t.weights.clone());
    let device = device::select(learner.config().train.device)?;
    let cfg = learner.config();
    // Before the run directory is touched: a table may name a label the data
    // does not have.
    let weights =
        controls::class_weights(&cfg.train, learner.card_base().2, &learner.train_truth())?;
    if cfg.train.patience > 0 && learner.truth(Part::Val).is_empty() {
        bail!(
            "train.patience = {}: early stopping watches the validation split; set data.val_fraction above 0",
            cfg.train.patience
        );
    }
    if !resume {
        prepare_run_dir(out, force, learner.config())?;
        files::write_atomic(
            &out.join("config.toml"),
            learner.config().to_toml().as_bytes(),
        )?;
    } else {
        // A kill can leave temporaries of files it was replacing; the files
        // themselves are whole (old or new version).
        files::remove_temporaries(out)?;
    }
    // Deterministic from the config, so rewriting it on resume is harmless.
    files::write_atomic(
        &out.join("split.json"),
        serde_json::to_string_pretty(learner.samples())?.as_bytes(),
    )?;
    if !quiet {
        eprintln!("{}", learner.summary());
    }
    let load = started.elapsed().as_secs_f64();
    let phases = fit::fit(learner, run, taught_from, weights, &device)?;
    if !quiet {
        let phases = Phases { load, ..phases };
        eprintln!("{}", phases.line(started.elapsed().as_secs_f64()));
    }
    Ok(())
}

/// Makes `out` ready for a new run without touching a file hoi did not write:
/// refuses the working folder (or one above it) and any folder holding files
/// that are not hoi's, and with `force` removes the run files of an earlier run
/// (never its data, never the data this run reads).
fn prepare_run_dir(out: &Path, force: bool, config: &Config) -> Result<()> {
    if let (Ok(here), Ok(dir)) = (std::env::current_dir(), std::fs::canonicalize(out))
        && here.starts_with(&dir)
    {
        bail!(
            "--out {} is the working folder{}: a run needs a folder of its own, such as --out runs/NAME",
            out.display(),
            if here == dir { "" } else { " or one above it" }
        );
    }
    if !out.exists() {
        return Ok(());
    }
    if !out.is_dir() {
        bail!(
            "--out {} is a file, not a folder: choose a new folder for the run",
            out.display()
        );
    }
    let foreign = files::foreign_files(out)?;
    if !foreign.is_empty() {
        const SHOWN: usize = 5;
        let mut names: Vec<String> = foreign
            .iter()
            .take(SHOWN)
            .map(|p| p.display().to_string())
            .collect();
        if foreign.len() > SHOWN {
            names.push(format!("and {} more", foreign.len() - SHOWN));
        }
        // Runs written before hoi kept manifests are the user's to remove.
        let old_run = foreign.iter().any(|p| p == Path::new("config.toml"))
            && out.join("checkpoints").is_dir()
            && !out.join(files::MANIFEST).exists();
        bail!(
            "{} holds files hoi did not write ({}): hoi trains only into a new or empty folder or over a run of its own, and never removes your files; choose another --out{}",
            out.display(),
            names.join(", "),
            if old_run {
                format!(
                    " (a run written before hoi kept a {} manifest: remove it yourself if it is no longer needed)",
                    files::MANIFEST
                )
            } else {
                String::new()
            }
        );
    }
    if files::is_run(out) {
        if !force {
            bail!(
                "{} already holds a run: pass --resume {} to continue it, --force to replace it, or --out elsewhere",
                out.display(),
                out.display()
            );
        }
        let data: Vec<PathBuf> = [&config.data.path, &config.data.test_path]
            .into_iter()
            .flatten()
            .cloned()
            .collect();
        files::remove_run_files(out, &data)?;
    }
    Ok(())
}
