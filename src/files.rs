//! Files hoi writes: atomically (a reader, or a restart after a kill, sees the
//! old file or the new one, never a torn one) and only its own.
//!
//! Every folder hoi writes into gets a manifest, [`MANIFEST`], naming the files
//! hoi created there and what they are ([`Role`]). hoi replaces a file only when
//! the manifest of its folder names it, and `hoi train --force` removes only the
//! run files the manifests name: a file hoi did not write is never removed or
//! overwritten, whatever its name.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Component, Path, PathBuf};
use std::sync::Mutex;

use anyhow::{Context, Result, bail};

/// The manifest's file name, in each folder hoi wrote into.
pub const MANIFEST: &str = ".hoi-files";

/// What a file hoi wrote is for: `--force` replaces run files, never data.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Role {
    /// Written by a run or a report (checkpoints, metrics, plots, exports).
    Run,
    /// A dataset hoi generated (`hoi synth`, `hoi augment`): the user's data
    /// once written, so never removed.
    Data,
}

impl Role {
    fn word(self) -> &'static str {
        match self {
            Role::Run => "run",
            Role::Data => "data",
        }
    }
}

/// One process updates a manifest at a time (threads of one process write
/// into the same folder; other processes write into their own run folders).
static MANIFEST_LOCK: Mutex<()> = Mutex::new(());

/// Writes a run file (see [`Role::Run`]); refuses to replace a file hoi did not
/// write.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    write_owned(path, bytes, Role::Run)
}

/// Writes a generated dataset (see [`Role::Data`]); refuses to replace a file
/// hoi did not write.
pub fn write_data(path: &Path, bytes: &[u8]) -> Result<()> {
    write_owned(path, bytes, Role::Data)
}

/// A dataset hoi grows row by row (`hoi record`): created and named in its
/// folder's manifest, or, when hoi wrote it before, opened to append after its
/// last byte (a resumed recording). A file hoi did not write is refused.
/// Whether it was resumed comes with it.
pub fn append_data(path: &Path) -> Result<(std::fs::File, bool)> {
    let (dir, name) = split(path)?;
    let existing = std::fs::symlink_metadata(path).ok();
    if existing.is_some() && !is_hoi_file(path) {
        bail!(
            "{} exists and was not written by hoi, which never appends to a file it did not create: move it away or choose another output path",
            path.display()
        );
    }
    // A link (or anything but a plain file) where hoi's file was would lead
    // the appends to a file hoi did not create.
    if existing.as_ref().is_some_and(|m| !m.file_type().is_file()) {
        bail!(
            "{} is not a plain file (a link?): hoi appends only to the file it wrote",
            path.display()
        );
    }
    if existing.is_none() {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
        record(dir, &name, Role::Data)?;
    }
    let file = std::fs::OpenOptions::new()
        .append(true)
        .create_new(existing.is_none())
        .open(path)
        .with_context(|| format!("cannot open {}", path.display()))?;
    Ok((file, existing.is_some()))
}

/// Whether hoi may write `path` (it is free, or a file hoi wrote): checked
/// before a command does its work, so that a refusal comes before output.
pub fn check_replaceable(path: &Path) -> Result<()> {
    if std::fs::symlink_metadata(path).is_ok() && !is_hoi_file(path) {
        bail!(
            "{} exists and was not written by hoi, which never replaces a file it did not create: move it away or choose another output path",
            path.display()
        );
    }
    Ok(())
}

/// Writes `bytes` to a temporary file beside `path`, syncs it, and renames it
/// over `path`, once `path` is recorded in its folder's manifest.
fn write_owned(path: &Path, bytes: &[u8], role: Role) -> Result<()> {
    let (dir, name) = split(path)?;
    check_replaceable(path)?;
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    // Recorded before the file exists: a kill between the two leaves a name
    // with no file (harmless), never a file of hoi's that hoi disowns.
    record(dir, &name, role)?;
    replace(dir, &name, bytes).with_context(|| format!("cannot write {}", path.display()))
}

/// The folder of `path` and its file name.
fn split(path: &Path) -> Result<(&Path, String)> {
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let Some(name) = path.file_name().and_then(|n| n.to_str()) else {
        bail!("{}: not a file name hoi can write", path.display());
    };
    if name == MANIFEST {
        bail!("{}: the name {MANIFEST} is hoi's manifest", path.display());
    }
    Ok((dir, name.to_string()))
}

/// Writes `dir/name` through a temporary file and a rename.
fn replace(dir: &Path, name: &str, bytes: &[u8]) -> std::io::Result<()> {
    let tmp = dir.join(temporary_name(name));
    let result = (|| -> std::io::Result<()> {
        // A temporary of this process's id left by a killed earlier process is
        // hoi's by its name (see `is_temporary`).
        let _ = std::fs::remove_file(&tmp);
        let mut f = std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, dir.join(name))?;
        // The rename is durable only once the directory entry is.
        if let Ok(d) = std::fs::File::open(dir) {
            let _ = d.sync_all();
        }
        Ok(())
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

fn temporary_name(name: &str) -> String {
    format!(".{name}.tmp-{}", std::process::id())
}

/// A temporary [`replace`] writes (and leaves behind when killed mid-write).
fn is_temporary(name: &str) -> bool {
    name.starts_with('.')
        && name
            .rsplit_once(".tmp-")
            .is_some_and(|(_, pid)| !pid.is_empty() && pid.bytes().all(|b| b.is_ascii_digit()))
}

/// The manifest of `dir`: file name → role. Lines hoi cannot read, and names
/// that are not plain file names (an edited manifest naming `../x`), are
/// ignored, so they are treated as files hoi did not write.
fn manifest(dir: &Path) -> BTreeMap<String, Role> {
    let Ok(text) = std::fs::read_to_string(dir.join(MANIFEST)) else {
        return BTreeMap::new();
    };
    text.lines()
        .filter_map(|line| {
            let (role, name) = line.split_once(' ')?;
            let role = match role {
                "run" => Role::Run,
                "data" => Role::Data,
                _ => return None,
            };
            let plain = matches!(
                Path::new(name).components().collect::<Vec<_>>().as_slice(),
                [Component::Normal(n)] if n.to_str() == Some(name)
            );
            (plain && name != MANIFEST).then(|| (name.to_string(), role))
        })
        .collect()
}

fn write_manifest(dir: &Path, entries: &BTreeMap<String, Role>) -> Result<()> {
    let path = dir.join(MANIFEST);
    if entries.is_empty() {
        return match std::fs::remove_file(&path) {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                Err(e).with_context(|| format!("cannot remove {}", path.display()))
            }
            _ => Ok(()),
        };
    }
    let mut text =
        String::from("# The files hoi wrote in this folder: it replaces or removes only these.\n");
    for (name, role) in entries {
        text.push_str(&format!("{} {name}\n", role.word()));
    }
    replace(dir, MANIFEST, text.as_bytes())
        .with_context(|| format!("cannot write {}", path.display()))
}

fn record(dir: &Path, name: &str, role: Role) -> Result<()> {
    let _guard = MANIFEST_LOCK.lock().unwrap_or_else(|e| e.into_inner());
    let mut entries = manifest(dir);
    if entries.get(name) == Some(&role) {
        return Ok(());
    }
    entries.insert(name.to_string(), role);
    write_manifest(dir, &entries)
}

/// Whether hoi wrote `path` (its folder's manifest names it).
pub fn is_hoi_file(path: &Path) -> bool {
    match split(path) {
        Ok((dir, name)) => manifest(dir).contains_key(&name),
        Err(_) => false,
    }
}

/// Whether `dir` holds a run hoi wrote: its manifest names the run's
/// `config.toml`, and the file is there.
pub fn is_run(dir: &Path) -> bool {
    manifest(dir).get("config.toml") == Some(&Role::Run) && dir.join("config.toml").is_file()
}

/// The files and links below `dir` that hoi did not write, relative to `dir`
/// and sorted (manifests and hoi's temporaries are hoi's). Empty folders are
/// nobody's files.
pub fn foreign_files(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut found = Vec::new();
    collect_foreign(dir, Path::new(""), &mut found)?;
    found.sort();
    Ok(found)
}

fn collect_foreign(dir: &Path, rel: &Path, found: &mut Vec<PathBuf>) -> Result<()> {
    let own = manifest(dir);
    let entries =
        std::fs::read_dir(dir).with_context(|| format!("cannot read {}", dir.display()))?;
    for entry in entries {
        let entry = entry.with_context(|| format!("cannot read {}", dir.display()))?;
        let name = entry.file_name();
        let name = name.to_string_lossy();
        let kind = entry.file_type()?;
        if kind.is_dir() {
            collect_foreign(&entry.path(), &rel.join(&*name), found)?;
        } else if !(name == MANIFEST || is_temporary(&name) || own.contains_key(&*name)) {
            found.push(rel.join(&*name));
        }
    }
    Ok(())
}

/// Removes the run files hoi wrote below `dir` ([`Role::Run`] in the
/// manifests), except the files in `keep`, and then the folders left empty
/// below `dir`. Data files and files hoi did not write stay.
pub fn remove_run_files(dir: &Path, keep: &[PathBuf]) -> Result<()> {
    let keep: Vec<PathBuf> = keep
        .iter()
        .filter_map(|p| std::fs::canonicalize(p).ok())
        .collect();
    remove_below(dir, &keep, false)
}

fn remove_below(dir: &Path, keep: &[PathBuf], is_sub: bool) -> Result<()> {
    let entries =
        std::fs::read_dir(dir).with_context(|| format!("cannot read {}", dir.display()))?;
    for entry in entries {
        let entry = entry.with_context(|| format!("cannot read {}", dir.display()))?;
        if entry.file_type()?.is_dir() {
            remove_below(&entry.path(), keep, true)?;
        }
    }
    let _guard = MANIFEST_LOCK.lock().unwrap_or_else(|e| e.into_inner());
    let mut own = manifest(dir);
    own.retain(|name, role| {
        let path = dir.join(name);
        let kept = std::fs::canonicalize(&path).is_ok_and(|c| keep.contains(&c));
        if *role == Role::Data || kept {
            return true;
        }
        match std::fs::symlink_metadata(&path) {
            Ok(m) if m.is_file() => std::fs::remove_file(&path).is_err(),
            // A name recorded by a write that a kill cut short.
            Err(_) => false,
            Ok(_) => true,
        }
    });
    write_manifest(dir, &own)?;
    if is_sub {
        // Fails, harmlessly, where anything is left.
        let _ = std::fs::remove_dir(dir);
    }
    Ok(())
}

/// Removes one run file hoi wrote (its manifest names it, as [`Role::Run`]);
/// anything else at `path` stays, and saying so is an error.
pub fn remove_own(path: &Path) -> Result<()> {
    let (dir, name) = split(path)?;
    let _guard = MANIFEST_LOCK.lock().unwrap_or_else(|e| e.into_inner());
    let mut own = manifest(dir);
    if own.get(&name) != Some(&Role::Run) {
        bail!(
            "{}: not a file hoi wrote for a run; it stays",
            path.display()
        );
    }
    match std::fs::remove_file(path) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
        Err(e) => return Err(e).with_context(|| format!("cannot remove {}", path.display())),
    }
    own.remove(&name);
    write_manifest(dir, &own)
}

/// Removes the temporaries [`write_atomic`] leaves when killed mid-write, in `dir`
/// and its subfolders.
pub fn remove_temporaries(dir: &Path) -> Result<()> {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Ok(());
    };
    for entry in entries {
        let path = entry?.path();
        let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("");
        if path.is_dir() {
            remove_temporaries(&path)?;
        } else if is_temporary(name) {
            std::fs::remove_file(&path)
                .with_context(|| format!("cannot remove {}", path.display()))?;
        }
    }
    Ok(())
}

/// The SHA-256 of `bytes` in lower-case hex: a checkpoint's card and
/// export, a data file `hoi bench --compare` checks.
pub fn sha256_hex(bytes: &[u8]) -> String {
    use sha2::{Digest, Sha256};
    Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names(dir: &Path) -> Vec<String> {
        let mut v: Vec<_> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    }

    /// `remove_own` removes a run file hoi wrote, and nothing else: not a
    /// file of the user's beside it, not a dataset hoi generated.
    #[test]
    fn remove_own_removes_only_run_files_hoi_wrote() {
        let dir = crate::testutil::tempdir();
        let (mine, theirs, data) = (
            dir.path().join("epoch-0001.safetensors"),
            dir.path().join("notes.txt"),
            dir.path().join("generated.csv"),
        );
        write_atomic(&mine, b"x").unwrap();
        write_data(&data, b"a,b\n").unwrap();
        std::fs::write(&theirs, b"mine").unwrap();
        remove_own(&mine).unwrap();
        assert!(!mine.exists());
        for other in [&theirs, &data] {
            let e = remove_own(other).unwrap_err().to_string();
            assert!(e.contains("not a file hoi wrote for a run"), "{e}");
            assert!(other.exists());
        }
        assert_eq!(names(dir.path()), [MANIFEST, "generated.csv", "notes.txt"]);
    }

    #[test]
    fn replaces_whole_file_and_leaves_no_temporary() {
        let dir = crate::testutil::tempdir();
        let p = dir.path().join("sub/a.txt");
        write_atomic(&p, b"first version").unwrap();
        write_atomic(&p, b"second").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"second");
        assert_eq!(names(p.parent().unwrap()), [MANIFEST, "a.txt"]);
    }

    #[test]
    fn never_replaces_a_file_hoi_did_not_write() {
        let dir = crate::testutil::tempdir();
        let p = dir.path().join("mine.csv");
        std::fs::write(&p, b"the user's data").unwrap();
        let err = write_data(&p, b"generated").unwrap_err().to_string();
        assert!(err.contains("not written by hoi"), "{err}");
        assert_eq!(std::fs::read(&p).unwrap(), b"the user's data");
        assert!(!is_hoi_file(&p));
    }

    #[test]
    fn force_removes_run_files_only() {
        let dir = crate::testutil::tempdir();
        let d = dir.path();
        write_atomic(&d.join("config.toml"), b"x").unwrap();
        write_atomic(&d.join("checkpoints/best.safetensors"), b"x").unwrap();
        write_data(&d.join("generated.csv"), b"x").unwrap();
        write_atomic(&d.join("metrics.csv"), b"x").unwrap();
        std::fs::write(d.join("notes.txt"), b"mine").unwrap();
        assert!(is_run(d));
        assert_eq!(foreign_files(d).unwrap(), [PathBuf::from("notes.txt")]);
        // metrics.csv stands in for a data file that a run's config names.
        remove_run_files(d, &[d.join("metrics.csv")]).unwrap();
        assert_eq!(
            names(d),
            [MANIFEST, "generated.csv", "metrics.csv", "notes.txt"]
        );
        assert!(!is_run(d));
        assert!(is_hoi_file(&d.join("generated.csv")));
    }

    #[test]
    fn an_edited_manifest_cannot_point_outside_its_folder() {
        let dir = crate::testutil::tempdir();
        let d = dir.path();
        std::fs::create_dir(d.join("run")).unwrap();
        std::fs::write(d.join("outside.txt"), b"mine").unwrap();
        std::fs::write(
            d.join("run").join(MANIFEST),
            "run ../outside.txt\nrun config.toml\n",
        )
        .unwrap();
        remove_run_files(&d.join("run"), &[]).unwrap();
        assert!(d.join("outside.txt").exists());
        let err = write_atomic(&d.join("outside.txt"), b"x").unwrap_err();
        assert!(err.to_string().contains("not written by hoi"));
    }

    #[test]
    fn temporaries_are_recognised_by_their_whole_name() {
        assert!(is_temporary(".a.csv.tmp-123"));
        assert!(!is_temporary(".a.csv.tmp-"));
        assert!(!is_temporary("a.csv.tmp-1"));
        assert!(!is_temporary(".notes.tmp-draft"));
    }
}
