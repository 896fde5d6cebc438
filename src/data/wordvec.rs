//! Word vectors as node inputs (`ecc.word_vectors`): a text file of `word v1 … vd`
//! lines, fastText `.vec` style (an optional first line `count dim` is skipped).
//! The seed used fixed 300-d fastText vectors; with them, a class never seen in
//! training still gets a meaningful input vector at inference time.

use std::collections::{HashMap, HashSet};
use std::io::{BufRead, BufReader};
use std::path::Path;

use anyhow::{Context, Result};

use crate::data::DataError;

/// The vectors of `wanted` words, streaming through the file so that a
/// multi-gigabyte vocabulary costs only the rows asked for.
pub fn load(path: &Path, wanted: &[&str], dim: usize) -> Result<HashMap<String, Vec<f32>>> {
    let file = std::fs::File::open(path)
        .with_context(|| format!("cannot open word vectors {}", path.display()))?;
    let wanted: HashSet<&str> = wanted.iter().copied().collect();
    let mut out = HashMap::new();
    let fail = |line: u64, column: usize, message: String| DataError {
        file: path.to_path_buf(),
        line,
        column,
        message,
    };
    for (i, line) in BufReader::new(file).lines().enumerate() {
        let n = i as u64 + 1;
        let line = line.map_err(|e| fail(n, 0, format!("read error: {e}")))?;
        let mut fields = line.split_whitespace();
        let Some(word) = fields.next() else { continue };
        let rest: Vec<&str> = fields.collect();
        if n == 1 && rest.len() == 1 && word.parse::<u64>().is_ok() {
            continue; // the fastText header: count and dimension
        }
        if !wanted.contains(word) {
            continue;
        }
        if rest.len() != dim {
            return Err(fail(
                n,
                0,
                format!(
                    "{} values for {word:?}: expected {dim} (ecc.embedding_dim)",
                    rest.len()
                ),
            )
            .into());
        }
        let mut v = Vec::with_capacity(dim);
        for (k, x) in rest.iter().enumerate() {
            match x.parse::<f32>() {
                Ok(f) if f.is_finite() => v.push(f),
                _ => {
                    return Err(
                        fail(n, k + 2, format!("expected a finite number, found {x:?}")).into(),
                    );
                }
            }
        }
        out.insert(word.to_string(), v);
    }
    Ok(out)
}

/// Rows for `names`, in order; every name must have a vector.
pub fn table(path: &Path, names: &[&str], dim: usize) -> Result<Vec<f32>> {
    let vectors = load(path, names, dim)?;
    let mut rows = Vec::with_capacity(names.len() * dim);
    for name in names {
        let v = vectors.get(*name).with_context(|| {
            format!(
                "object class {name:?} has no vector in {} (ecc.word_vectors)",
                path.display()
            )
        })?;
        rows.extend_from_slice(v);
    }
    Ok(rows)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_wanted_rows_and_skips_the_header() {
        let dir = crate::testutil::tempdir();
        let p = dir.path().join("v.vec");
        std::fs::write(&p, "3 2\nface 1 2\nbook 3 4\nlaptop 5 6\n").unwrap();
        assert_eq!(
            table(&p, &["laptop", "face"], 2).unwrap(),
            vec![5.0, 6.0, 1.0, 2.0]
        );
        let e = format!("{:#}", table(&p, &["cup"], 2).unwrap_err());
        assert!(e.contains("\"cup\" has no vector"), "{e}");
        let e = format!("{:#}", table(&p, &["face"], 3).unwrap_err());
        assert!(e.contains("v.vec:2") && e.contains("expected 3"), "{e}");
    }
}
