//! The model families as the layers below them see them ([`FamilyInfo`]):
//! each family's name, its config sections and their keys, what its
//! trained models answer; installed once a process by the list of families
//! (`hoi::models::install`).
//!
//! Why installed and not named: the families live in `models/`, which
//! builds on `config` (its sections are config types, its learners read
//! `Config`). Were `config` to name `models` back to know which sections a
//! file may have, the two would be one knot. So `config` holds the
//! families' part it needs as plain data, given to it once by the layer
//! above, the way `log` is given its logger. Reading a config before the
//! families are installed is a program's mistake, and says so.

use std::sync::OnceLock;

use anyhow::Result;

use super::Config;
use super::schema::Key;
use super::sections::SectionSpec;

/// What configs, training and serving know of one model family, without
/// loading it: plain data, kept in the family's `config.rs`.
pub struct FamilyInfo {
    /// `model = "…"`: the family's kind as configs and cards write it.
    pub name: &'static str,
    /// The family's own sections (`[ecc]`; `[sequence]` + `[gcn]` +
    /// `[temporal]`), written in this order after `[graph]`.
    pub sections: &'static [SectionSpec],
    /// The keys of those sections, documented (`hoi config schema`).
    pub keys: &'static [Key],
    /// Rejects values of the family's sections no run could use, naming
    /// the key; run on every config, whichever model it trains, so that a
    /// wrong value is wrong before it matters.
    pub validate: fn(&Config) -> Result<()>,
    /// What its trained models answer.
    pub answers: Answers,
    /// Whether `hoi train --from` can teach a trained run of it more
    /// classes (its weights carry over to a wider head).
    pub grows: bool,
}

/// What a family's trained model answers, and so which commands it serves.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Answers {
    /// Single scene graphs: one answer a frame (`hoi explain`, `hoi ros2`).
    Graphs,
    /// Windows of frames from several robots: one answer a robot's view
    /// over time (`hoi robot`).
    Windows,
}

static INSTALLED: OnceLock<Vec<&'static FamilyInfo>> = OnceLock::new();

/// Makes `families` the ones every config of this process is read with.
/// The first call decides; later ones change nothing, so that every entry
/// point may call it. Programs call `hoi::models::install`, which gives
/// the one list there is.
pub(crate) fn install(families: impl IntoIterator<Item = &'static FamilyInfo>) {
    INSTALLED.get_or_init(|| families.into_iter().collect());
}

/// The installed families, in the order of their list.
///
/// Panics when none were installed: the program reads a config before it
/// said which models exist (its `main` calls `hoi::models::install`). The
/// lists built from it once a process (the top-level keys, the `model`
/// key's values and doc) then stay unbuilt: a later use panics again, as
/// a poisoned lock.
pub(crate) fn installed() -> &'static [&'static FamilyInfo] {
    #[cfg(test)]
    library_families::install();
    INSTALLED
        .get()
        .map(Vec::as_slice)
        .expect("no model families installed: call hoi::models::install() before reading a config")
}

/// The names of the families that `keep`, in the order of their list,
/// for a message: `ecc`, `ecc and gat` (its `Display`), or joined
/// otherwise ([`Names::joined`]).
pub fn names_where(keep: impl Fn(&FamilyInfo) -> bool) -> Names {
    Names(
        installed()
            .iter()
            .filter(|f| keep(f))
            .map(|f| f.name)
            .collect(),
    )
}

/// Some families' names, as [`names_where`] picks them.
pub struct Names(Vec<&'static str>);

impl Names {
    /// `ecc, gat`.
    pub fn joined(&self, separator: &str) -> String {
        self.0.join(separator)
    }
}

impl std::fmt::Display for Names {
    /// `ecc`, `ecc and gat`, `ecc, gat and x`.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.0.split_last() {
            Some((last, [])) => f.write_str(last),
            Some((last, rest)) => write!(f, "{} and {last}", rest.join(", ")),
            None => Ok(()),
        }
    }
}

/// The installed family called `name`, if there is one.
pub fn named(name: &str) -> Option<&'static FamilyInfo> {
    installed().iter().copied().find(|f| f.name == name)
}

/// Every family's sections, in the order of the families and of each
/// family's list: the order a config is written in.
pub(super) fn section_specs() -> impl Iterator<Item = &'static SectionSpec> {
    installed().iter().flat_map(|f| f.sections)
}

/// The library's own unit tests read configs in every module; they get the
/// library's families without each test installing them. Test builds only:
/// the library itself never names `models` from here.
#[cfg(test)]
mod library_families {
    pub fn install() {
        crate::models::install();
    }
}
