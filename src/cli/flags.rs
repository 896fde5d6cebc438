//! Value parsers that several commands' flags share.

/// A count flag that must be at least 1 (`--epochs 0` would divide by zero or
/// measure nothing): checked by clap, with the range in the message.
pub fn at_least_one(text: &str) -> Result<usize, String> {
    match text.parse::<usize>() {
        Ok(n) if n >= 1 => Ok(n),
        _ => Err(format!(
            "expected a whole number of at least 1, found {text:?}"
        )),
    }
}

/// As [`at_least_one`], for millisecond and frame counts.
pub fn at_least_one_u64(text: &str) -> Result<u64, String> {
    at_least_one(text).map(|n| n as u64)
}
