//! Flat-kernel mean-shift on instance embeddings, with the bandwidth estimated from the data
//! (the rule of scikit-learn's `estimate_bandwidth`, which the reference code calls).
//!
//! Both loops run in parallel over points / seeds and combine the results in input order, so
//! the result does not depend on the thread count.

use rayon::prelude::*;

/// Squared Euclidean distance of two embeddings.
fn dist2(a: &[f32], b: &[f32]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| {
            let d = f64::from(*x) - f64::from(*y);
            d * d
        })
        .sum()
}

/// Mean over points of the distance to their `⌈quantile · n⌉`-th nearest neighbour (itself
/// counted first, as scikit-learn does).
pub fn estimate_bandwidth(points: &[&[f32]], quantile: f64) -> f64 {
    let n = points.len();
    if n < 2 {
        return 0.0;
    }
    let k = ((quantile * n as f64).ceil() as usize).clamp(1, n);
    let kth: Vec<f64> = points
        .par_iter()
        .map_init(
            || vec![0f64; n],
            |row, p| {
                for (r, q) in row.iter_mut().zip(points) {
                    *r = dist2(p, q);
                }
                let (_, kth, _) = row.select_nth_unstable_by(k - 1, f64::total_cmp);
                kth.sqrt()
            },
        )
        .collect();
    kth.iter().sum::<f64>() / n as f64
}

/// Result of mean-shift: every point assigned to its nearest mode.
#[derive(Debug, Clone, PartialEq)]
pub struct Clusters {
    /// Per point, the index into `modes` of its nearest mode.
    pub labels: Vec<usize>,
    /// The modes found, strongest first, each an embedding of the input's dimension.
    pub modes: Vec<Vec<f32>>,
}

/// Most seeds: mean-shift from every point costs O(n²) per step, and modes are found from a
/// well-spread subset just as well.
const MAX_SEEDS: usize = 256;
const MAX_ITERS: usize = 300;

/// Clusters `points` (all the same dimension) with bandwidth `bw` > 0. Every point is assigned
/// to its nearest mode.
pub fn mean_shift(points: &[&[f32]], bw: f64) -> Clusters {
    let n = points.len();
    if n == 0 {
        return Clusters {
            labels: vec![],
            modes: vec![],
        };
    }
    let bw2 = bw * bw;
    let stride = n.div_ceil(MAX_SEEDS).max(1);
    let seeds: Vec<&[f32]> = points.iter().step_by(stride).copied().collect();
    // (mode, points within bandwidth of it), in seed order.
    let mut found: Vec<(Vec<f32>, usize)> = seeds
        .par_iter()
        .filter_map(|seed| shift_to_mode(points, seed, bw2))
        .collect();
    // Strongest modes first; a mode within one bandwidth of a stronger one is the same cluster.
    found.sort_by_key(|f| std::cmp::Reverse(f.1));
    let mut modes: Vec<Vec<f32>> = Vec::new();
    for (m, _) in found {
        if modes.iter().all(|k| dist2(k, &m) > bw2) {
            modes.push(m);
        }
    }
    let labels = points
        .iter()
        .map(|p| {
            modes
                .iter()
                .enumerate()
                .map(|(j, m)| (j, dist2(p, m)))
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .map_or(0, |(j, _)| j)
        })
        .collect();
    Clusters { labels, modes }
}

/// Mean-shift from `seed` until it settles: the mode and the points within the bandwidth of it,
/// or `None` when none are.
fn shift_to_mode(points: &[&[f32]], seed: &[f32], bw2: f64) -> Option<(Vec<f32>, usize)> {
    let dim = seed.len();
    let mut mean: Vec<f32> = seed.to_vec();
    let mut within = 0;
    for _ in 0..MAX_ITERS {
        let mut acc = vec![0f64; dim];
        within = 0;
        for p in points {
            if dist2(p, &mean) <= bw2 {
                within += 1;
                for (a, x) in acc.iter_mut().zip(p.iter()) {
                    *a += f64::from(*x);
                }
            }
        }
        if within == 0 {
            break;
        }
        let next: Vec<f32> = acc.iter().map(|a| (a / within as f64) as f32).collect();
        let shift = dist2(&next, &mean);
        mean = next;
        if shift <= 1e-6 * bw2 {
            break;
        }
    }
    (within > 0).then_some((mean, within))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn separates_two_blobs_and_estimates_their_scale() {
        let mut pts: Vec<Vec<f32>> = Vec::new();
        for i in 0..50 {
            let t = i as f32 / 50.0 * 0.2;
            pts.push(vec![t, 0.0]);
            pts.push(vec![5.0 + t, 5.0]);
        }
        let refs: Vec<&[f32]> = pts.iter().map(Vec::as_slice).collect();
        let bw = estimate_bandwidth(&refs, 0.3);
        // 30 % of 100 points stays inside one blob (0.2 wide).
        assert!(bw > 0.0 && bw < 0.2, "bandwidth {bw}");
        let c = mean_shift(&refs, bw.max(0.1));
        assert_eq!(c.modes.len(), 2);
        for i in 0..50 {
            assert_eq!(c.labels[2 * i], c.labels[0]);
            assert_eq!(c.labels[2 * i + 1], c.labels[1]);
        }
        assert_ne!(c.labels[0], c.labels[1]);
    }
}
