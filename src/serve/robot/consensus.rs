//! How robots agree on one answer for a frame.
//!
//! Rule: the confidence-weighted mean of the class probabilities of every robot
//! that predicted the frame and was heard within the timeout, each weighted by
//! its top probability (a robot that is unsure counts less). On the full mesh
//! of a zenoh peer session every robot hears the same predictions, so one round
//! gives every robot the same decision; on a partial mesh the same step would be
//! iterated over neighbours, which hoi does not do (a bound of one round).

/// The consensus of `(robot, probabilities)` pairs: the mixed probabilities
/// and the robots that took part, sorted.
pub fn consensus(predictions: &[(String, Vec<f32>)]) -> (Vec<f32>, Vec<String>) {
    // Summed in robot order, so that every robot computes the same floats.
    let mut sorted: Vec<&(String, Vec<f32>)> = predictions.iter().collect();
    sorted.sort_by(|a, b| a.0.cmp(&b.0));
    let classes = predictions.first().map_or(0, |(_, p)| p.len());
    let mut mixed = vec![0f64; classes];
    let mut total = 0f64;
    for (_, p) in &sorted {
        let w = f64::from(p.iter().copied().fold(0f32, f32::max));
        for (m, &v) in mixed.iter_mut().zip(p) {
            *m += w * f64::from(v);
        }
        total += w;
    }
    let out = mixed
        .iter()
        .map(|m| (m / total.max(f64::MIN_POSITIVE)) as f32)
        .collect();
    (out, sorted.iter().map(|(r, _)| r.clone()).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn confident_robots_weigh_more_and_order_does_not_matter() {
        let a = ("r0".to_string(), vec![0.9, 0.1]);
        let b = ("r1".to_string(), vec![0.4, 0.6]);
        let (p, robots) = consensus(&[a.clone(), b.clone()]);
        // (0.9·0.9 + 0.6·0.4) / 1.5 = 0.7
        assert!((p[0] - 0.7).abs() < 1e-6, "{p:?}");
        assert!((p[0] + p[1] - 1.0).abs() < 1e-6);
        assert_eq!(robots, ["r0", "r1"]);
        assert_eq!(consensus(&[b, a]), (p, robots));
        let alone = ("r2".to_string(), vec![0.3, 0.7]);
        assert_eq!(consensus(std::slice::from_ref(&alone)).0, alone.1);
    }
}
