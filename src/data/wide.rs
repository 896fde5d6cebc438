//! The homecare seed's "wide" folder format: `pattern*.csv` files without a
//! header, one activity each, rows of `timestamp, id, x, y, z, id, x, y, z, …`,
//! with an optional `state.csv` and id-to-name map. See `docs/data-format.md`.

use std::collections::HashMap;
use std::io::Read;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};

use super::error::{DataError, csv_error, err};
use super::limits::{Limits, LineGuard};
use super::{Dataset, Graph, Grouping, Node};

/// The seed repository's default id-to-name map (its `names.json`).
pub const SEED_ID_MAP: [&str; 11] = [
    "face",
    "tvmonitor",
    "laptop",
    "mouse",
    "keyboard",
    "book",
    "banana",
    "apple",
    "orange",
    "pizza",
    "cup",
];

/// Where a graph's rows came from, for an error message: `file` and `line` for
/// a canonical file; for a wide folder, the pattern file the graph's sample
/// (`<stem>:<line>`) was read from, or, for its label, `state.csv`, which gave
/// the label (line 0: the file as a whole).
pub fn source_of(file: &Path, g: &Graph, line: u64, about_label: bool) -> (PathBuf, u64) {
    if file.is_dir()
        && let Some((stem, _)) = g.sample.rsplit_once(':')
    {
        let state = file.join("state.csv");
        if about_label && state.is_file() {
            return (state, 0);
        }
        return (file.join(format!("{stem}.csv")), line);
    }
    (file.to_path_buf(), line)
}

/// Reads a folder of `pattern*.csv` files (one activity each, no header, rows of
/// `timestamp, id, x, y, z, id, x, y, z, ...`), with optional `state.csv` (activity
/// names in pattern order) and one optional `*.json` id-to-name map.
pub fn load_wide_folder(dir: &Path, limits: Limits) -> Result<Dataset> {
    let (patterns, maps) = wide_folder_files(dir)?;
    let names = id_map(dir, &maps)?;
    let states = read_states(&dir.join("state.csv"))?;
    if let Some(states) = &states
        && states.len() < patterns.len()
    {
        return Err(err(
            &dir.join("state.csv"),
            0,
            0,
            format!(
                "{} activity names for {} pattern files: expected one per pattern, in pattern order",
                states.len(),
                patterns.len()
            ),
        )
        .into());
    }
    let mut data = Dataset {
        groups: Grouping::PatternFiles,
        ..Dataset::default()
    };
    for (order, (_, path)) in patterns.iter().enumerate() {
        let stem = path
            .file_stem()
            .and_then(|s| s.to_str())
            .unwrap_or("pattern")
            .to_string();
        let label = states.as_ref().map_or(stem.clone(), |s| s[order].clone());
        let file =
            std::fs::File::open(path).with_context(|| format!("cannot open {}", path.display()))?;
        let wide = WideFile {
            path,
            stem: &stem,
            label: &label,
            names: &names,
        };
        read_wide(file, &wide, limits, &mut data)?;
    }
    if data.graphs.is_empty() {
        return Err(err(
            dir,
            0,
            0,
            format!("no usable rows ({} skipped)", data.skipped_rows),
        )
        .into());
    }
    Ok(data)
}

/// A pattern file and its number (`pattern_12.csv`: 12).
type NumberedFile = (u64, PathBuf);

/// A wide folder's pattern files (sorted by number) and its JSON id maps.
fn wide_folder_files(dir: &Path) -> Result<(Vec<NumberedFile>, Vec<PathBuf>)> {
    let mut patterns: Vec<NumberedFile> = Vec::new();
    let mut maps: Vec<PathBuf> = Vec::new();
    for entry in
        std::fs::read_dir(dir).with_context(|| format!("cannot read folder {}", dir.display()))?
    {
        let path = entry?.path();
        let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("");
        if let Some(rest) = name
            .strip_prefix("pattern")
            .and_then(|r| r.strip_suffix(".csv"))
        {
            let digits = rest.trim_start_matches('_');
            if let Ok(n) = digits.parse::<u64>() {
                patterns.push((n, path));
            }
        } else if name.ends_with(".json") {
            maps.push(path);
        }
    }
    if patterns.is_empty() {
        return Err(err(
            dir,
            0,
            0,
            "no pattern*.csv files: expected a canonical CSV file or a folder in the seed's wide format",
        )
        .into());
    }
    patterns.sort();
    Ok((patterns, maps))
}

/// The folder's id-to-name map: its one JSON file, or the seed's map.
fn id_map(dir: &Path, maps: &[PathBuf]) -> Result<HashMap<u64, String>> {
    Ok(match maps {
        [] => SEED_ID_MAP
            .iter()
            .enumerate()
            .map(|(i, s)| (i as u64, s.to_string()))
            .collect(),
        [one] => read_id_map(one)?,
        many => {
            return Err(err(
                dir,
                0,
                0,
                format!(
                    "{} id-to-name JSON files ({}): expected at most one",
                    many.len(),
                    many.iter()
                        .map(|p| p.display().to_string())
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            )
            .into());
        }
    })
}

fn read_id_map(path: &Path) -> Result<HashMap<u64, String>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let raw: HashMap<String, String> = serde_json::from_str(&text).map_err(|e| {
        err(
            path,
            e.line() as u64,
            e.column(),
            format!("expected a JSON object of id -> name strings: {e}"),
        )
    })?;
    raw.into_iter()
        .map(|(k, v)| {
            k.trim()
                .parse::<u64>()
                .map(|id| (id, v))
                .map_err(|_| err(path, 0, 0, format!("key {k:?}: expected an integer id")).into())
        })
        .collect()
}

fn read_states(path: &Path) -> Result<Option<Vec<String>>> {
    if !path.exists() {
        return Ok(None);
    }
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let mut lines = text.lines().map(str::trim);
    if lines.next() != Some("state") {
        return Err(err(path, 1, 1, "expected the header `state`").into());
    }
    Ok(Some(
        lines
            .filter(|l| !l.is_empty())
            .map(str::to_string)
            .collect(),
    ))
}

/// One pattern file of the wide format: where it is, what its rows are.
pub struct WideFile<'a> {
    pub path: &'a Path,
    /// Sample names are `<stem>:<line>`.
    pub stem: &'a str,
    pub label: &'a str,
    pub names: &'a HashMap<u64, String>,
}

/// Appends the graphs of one wide-format pattern file, read from `input`.
pub fn read_wide(
    input: impl Read,
    file: &WideFile,
    limits: Limits,
    data: &mut Dataset,
) -> Result<()> {
    let WideFile {
        path,
        stem,
        label,
        names,
    } = *file;
    let mut csv = csv::ReaderBuilder::new()
        .has_headers(false)
        .flexible(true)
        .trim(csv::Trim::All)
        .from_reader(LineGuard::new(input, limits.max_line_bytes));
    let mut record = csv::StringRecord::new();
    let mut rows = 0usize;
    loop {
        match csv.read_record(&mut record) {
            Ok(false) => break,
            Ok(true) => {}
            Err(e) => return Err(csv_error(path, e).into()),
        }
        rows += 1;
        let line = record.position().map_or(0, |p| p.line());
        // Trailing commas leave empty fields at the end; they carry nothing.
        let mut fields: Vec<&str> = record.iter().collect();
        while fields.last() == Some(&"") && fields.len() > 1 {
            fields.pop();
        }
        if !fields.len().saturating_sub(1).is_multiple_of(4) || fields.len() < 2 {
            return Err(err(
                path,
                line,
                fields.len(),
                format!(
                    "ragged row: {} fields; expected a timestamp then groups of 4 (id, x, y, z)",
                    fields.len()
                ),
            )
            .into());
        }
        if fields.iter().any(|f| f.is_empty()) {
            data.skipped_rows += 1;
            continue;
        }
        let nodes = wide_nodes(&fields[1..], names, path, line)?;
        if nodes.len() < 2 {
            data.skipped_rows += 1;
            continue;
        }
        if data.graphs.len() >= limits.max_rows {
            return Err(err(
                path,
                line,
                0,
                format!(
                    "more than {} rows (data.max_rows): raise the limit in the config",
                    limits.max_rows
                ),
            )
            .into());
        }
        data.graphs.push(Graph {
            sample: format!("{stem}:{line}"),
            frame: 0,
            robot: "0".into(),
            label: Some(label.to_string()),
            nodes,
        });
    }
    if rows == 0 {
        return Err(err(
            path,
            0,
            0,
            "the file is empty: expected rows of timestamp, id, x, y, z, ...",
        )
        .into());
    }
    Ok(())
}

/// The nodes of one wide row's `id, x, y, z` groups (after the timestamp),
/// named by the id-to-name map.
fn wide_nodes(
    groups: &[&str],
    names: &HashMap<u64, String>,
    path: &Path,
    line: u64,
) -> Result<Vec<Node>, DataError> {
    let mut nodes = Vec::new();
    for (g, group) in groups.chunks(4).enumerate() {
        let col = 2 + g * 4;
        let id = group[0]
            .parse::<f64>()
            .ok()
            .filter(|v| v.fract() == 0.0 && *v >= 0.0)
            .ok_or_else(|| {
                err(
                    path,
                    line,
                    col,
                    format!("expected an integer object id, found {:?}", group[0]),
                )
            })?;
        let object = names.get(&(id as u64)).ok_or_else(|| {
            err(
                path,
                line,
                col,
                format!("object id {id} is not in the id-to-name map"),
            )
        })?;
        let mut pos = [0f32; 3];
        for a in 0..3 {
            pos[a] = group[1 + a]
                .parse::<f32>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| {
                    err(
                        path,
                        line,
                        col + 1 + a,
                        format!("expected a finite number, found {:?}", group[1 + a]),
                    )
                })?;
        }
        nodes.push(Node {
            object: object.clone(),
            pos,
            line,
            ..Node::default()
        });
    }
    Ok(nodes)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wide_rows_have_the_same_line_limit() {
        let names: HashMap<u64, String> = [(0, "face".to_string())].into();
        let file = WideFile {
            path: Path::new("pattern1.csv"),
            stem: "pattern1",
            label: "eat",
            names: &names,
        };
        let row = format!("1{}\n", ",0,0.1,0.2,0.3".repeat(100_000));
        let mut data = Dataset::default();
        let e = read_wide(row.as_bytes(), &file, Limits::default(), &mut data).unwrap_err();
        let e = e.downcast::<DataError>().unwrap();
        assert!(e.message.contains("(data.max_line_bytes)"), "{e}");
    }
}
