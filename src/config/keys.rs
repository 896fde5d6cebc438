//! Errors that name the key at fault: a value of the wrong type with its
//! line, an unknown key with the closest known one.

use anyhow::{Result, bail};

use super::schema;

/// A value of the wrong type, named by its key (`train.epochs: expected a whole
/// number, found string "two" (line 2)`), where the error points at one.
pub(super) fn type_error(text: &str, e: &toml::de::Error) -> anyhow::Error {
    let plain = e.message().to_string();
    let Some(span) = e.span() else {
        return anyhow::anyhow!("{e}");
    };
    let line_no = text[..span.start.min(text.len())].matches('\n').count();
    let lines: Vec<&str> = text.lines().collect();
    let Some((key, _)) = lines.get(line_no).and_then(|l| l.split_once('=')) else {
        return anyhow::anyhow!("{e}");
    };
    let table = lines[..line_no]
        .iter()
        .rev()
        .map(|l| l.trim())
        .find(|l| l.starts_with('[') && l.ends_with(']'))
        .map(|l| l.trim_matches(|c| c == '[' || c == ']').trim());
    let key = key.trim().trim_matches('"');
    let name = table.map_or(key.to_string(), |t| format!("{t}.{key}"));
    let wanted = [
        ("expected usize", "expected a whole number of 0 or more"),
        ("expected u64", "expected a whole number of 0 or more"),
        ("expected u32", "expected a whole number of 0 or more"),
        ("expected u16", "expected a whole number of 0 or more"),
        ("expected f64", "expected a number"),
        ("expected f32", "expected a number"),
        ("expected a boolean", "expected true or false"),
        (
            "untagged enum ClassWeights",
            "expected \"none\", \"balanced\" or a table {label = weight}",
        ),
    ];
    // A whole section given a value (`--set train=3`).
    if let Some(rest) = plain.strip_prefix("invalid type: ")
        && let Some((found, wanted_struct)) = rest.split_once(", expected struct ")
        && wanted_struct.ends_with("Config")
    {
        return anyhow::anyhow!(
            "{name}: is a section of keys (`[{name}]`, or --set {name}.KEY=VALUE), found {found} (line {})",
            line_no + 1
        );
    }
    // Counts whose range starts at 1 say so already for a negative value.
    const AT_LEAST_ONE: &[&str] = &[
        "data.min_nodes",
        "data.max_rows",
        "data.max_line_bytes",
        "train.epochs",
        "train.batch_size",
        "train.step_epochs",
        "train.save_top_k",
    ];
    let counts_from_one = AT_LEAST_ONE.contains(&name.as_str())
        || super::families::section_specs().any(|spec| spec.counts.contains(&name.as_str()));
    let whole = if counts_from_one {
        "expected a whole number of at least 1"
    } else {
        "expected a whole number of 0 or more"
    };
    let wanted = wanted.map(|(serde, human)| {
        if human.starts_with("expected a whole number") {
            (serde, whole)
        } else {
            (serde, human)
        }
    });
    let message = wanted
        .iter()
        .find(|(serde, _)| plain.contains(serde))
        .map_or(plain.clone(), |(serde, human)| {
            let found = plain
                .strip_prefix("invalid type: ")
                .or_else(|| plain.strip_prefix("invalid value: "))
                .and_then(|r| r.split_once(", ").map(|(f, _)| f.to_string()));
            match found {
                Some(f) => format!("{human}, found {f}"),
                // serde's "data did not match any variant of untagged enum …"
                None if serde.starts_with("untagged") => human.to_string(),
                None => plain.replace(serde, human),
            }
        });
    anyhow::anyhow!("{name}: {message} (line {})", line_no + 1)
}

/// Rejects an unknown key with its full name and the closest valid one (serde
/// alone would list every valid key of the table, without a suggestion).
pub(super) fn check_keys(value: &toml::Table) -> Result<()> {
    // Every documented key and every section name.
    let mut known: Vec<String> = Vec::new();
    for k in schema::keys() {
        known.push(k.name.to_string());
        if let Some((section, _)) = k.name.split_once('.')
            && !known.iter().any(|s| s == section)
        {
            known.push(section.to_string());
        }
    }
    let mut given = Vec::new();
    for (k, v) in value {
        given.push(k.clone());
        if let toml::Value::Table(t) = v {
            given.extend(t.keys().map(|sub| format!("{k}.{sub}")));
        }
    }
    for key in given {
        if known.contains(&key) {
            continue;
        }
        let closest = known
            .iter()
            .min_by_key(|k| edit_distance(k, &key))
            .expect("keys");
        bail!(
            "unknown key `{key}`: did you mean `{closest}`? (`hoi config schema` lists every key)"
        );
    }
    Ok(())
}

fn edit_distance(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut row: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.chars().enumerate() {
        let mut prev = row[0];
        row[0] = i + 1;
        for (j, &cb) in b.iter().enumerate() {
            let cur = row[j + 1];
            row[j + 1] = (prev + usize::from(ca != cb)).min(row[j] + 1).min(cur + 1);
            prev = cur;
        }
    }
    row[b.len()]
}
