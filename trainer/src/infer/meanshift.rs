//! Flat-kernel mean-shift on instance embeddings, with the bandwidth estimated from the data
//! (the rule of scikit-learn's `estimate_bandwidth`, which the reference code calls).
//!
//! Both loops run in parallel over points / seeds and combine the results in input order, so
//! the result does not depend on the thread count.

use std::collections::HashMap;
use std::sync::Mutex;

use rayon::prelude::*;

/// Points whose distances to one embedding are computed together, one f64 vector lane each:
/// four AVX-512 registers of sums, enough to hide the latency of each addition.
const LANES: usize = 32;

/// Squared Euclidean distance of two embeddings, in f64, dimension after dimension.
fn dist2(a: &[f32], b: &[f32]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| {
            let d = f64::from(*x) - f64::from(*y);
            d * d
        })
        .sum()
}

/// Embeddings in f64, twice: point after point (to add them up) and dimension after dimension
/// (to measure many points against one embedding at once).
///
/// The distances are the same bits as [`dist2`]'s: each lane is one point's sum, taken in the
/// same order over dimensions (Rust does not fuse or reorder float operations), so clustering
/// is unchanged; what changes is that eight sums run side by side instead of one long chain of
/// dependent additions.
#[derive(Debug, Clone)]
pub struct Embeddings {
    n: usize,
    dim: usize,
    /// `[n][dim]`.
    rows: Vec<f64>,
    /// `[dim][n_padded]`; the padding lanes are never read back.
    cols: Vec<f64>,
    padded: usize,
}

impl Embeddings {
    /// `points`, all of one dimension.
    pub fn new(points: &[&[f32]]) -> Self {
        let n = points.len();
        let dim = points.first().map_or(0, |p| p.len());
        let padded = n.div_ceil(LANES) * LANES;
        let mut rows = Vec::with_capacity(n * dim);
        let mut cols = vec![0f64; dim * padded];
        for (i, p) in points.iter().enumerate() {
            assert_eq!(p.len(), dim, "embeddings of one dimension");
            for (d, &x) in p.iter().enumerate() {
                rows.push(f64::from(x));
                cols[d * padded + i] = f64::from(x);
            }
        }
        Embeddings {
            n,
            dim,
            rows,
            cols,
            padded,
        }
    }

    /// Points.
    pub fn len(&self) -> usize {
        self.n
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    fn row(&self, i: usize) -> &[f64] {
        &self.rows[i * self.dim..(i + 1) * self.dim]
    }

    /// `out[i]` = the squared distance of point `i` to `q` (f64, `dim` values), for every point.
    fn distances_to(&self, q: &[f64], out: &mut Vec<f64>) {
        out.clear();
        out.resize(self.padded, 0.0);
        column_distances(&self.cols, self.padded, q, out);
        out.truncate(self.n);
    }
}

/// `out[i] = Σ_d (cols[d · padded + i] − q[d])²`, summed over `d` in order, for `padded`
/// (a multiple of [`LANES`]) points.
// Rust never fuses a multiply and an add, so every target gives the same bits.
#[multiversion::multiversion(targets("x86_64+avx512f", "x86_64+avx2"))]
fn column_distances(cols: &[f64], padded: usize, q: &[f64], out: &mut [f64]) {
    for (block, out) in out.chunks_exact_mut(LANES).enumerate() {
        let mut acc = [0f64; LANES];
        for (d, &qd) in q.iter().enumerate() {
            let col = &cols[d * padded + block * LANES..][..LANES];
            for (a, &x) in acc.iter_mut().zip(col) {
                let t = x - qd;
                *a += t * t;
            }
        }
        out.copy_from_slice(&acc);
    }
}

/// Mean over points of the distance to their `⌈quantile · n⌉`-th nearest neighbour (itself
/// counted first, as scikit-learn does).
pub fn estimate_bandwidth(points: &Embeddings, quantile: f64) -> f64 {
    let n = points.len();
    if n < 2 {
        return 0.0;
    }
    let k = ((quantile * n as f64).ceil() as usize).clamp(1, n);
    let kth: Vec<f64> = (0..n)
        .into_par_iter()
        .map_init(Vec::new, |row, i| {
            points.distances_to(points.row(i), row);
            let (_, kth, _) = row.select_nth_unstable_by(k - 1, f64::total_cmp);
            kth.sqrt()
        })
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

/// Clusters `points` with bandwidth `bw` > 0. Every point is assigned to its nearest mode.
pub fn mean_shift(points: &Embeddings, bw: f64) -> Clusters {
    let n = points.len();
    if n == 0 {
        return Clusters {
            labels: vec![],
            modes: vec![],
        };
    }
    let bw2 = bw * bw;
    let stride = n.div_ceil(MAX_SEEDS).max(1);
    let seeds: Vec<usize> = (0..n).step_by(stride).collect();
    let known = Mutex::new(HashMap::new());
    // (mode, points within bandwidth of it), in seed order.
    let mut found: Vec<(Vec<f32>, usize)> = seeds
        .par_iter()
        .filter_map(|&seed| shift_to_mode(points, seed, bw2, &known))
        .collect();
    // Strongest modes first; a mode within one bandwidth of a stronger one is the same cluster.
    found.sort_by_key(|f| std::cmp::Reverse(f.1));
    let mut modes: Vec<Vec<f32>> = Vec::new();
    for (m, _) in found {
        if modes.iter().all(|k| dist2(k, &m) > bw2) {
            modes.push(m);
        }
    }
    let mut dist = Vec::new();
    let mut best = vec![(0usize, f64::INFINITY); n];
    for (j, m) in modes.iter().enumerate() {
        let m: Vec<f64> = m.iter().map(|&x| f64::from(x)).collect();
        points.distances_to(&m, &mut dist);
        for (b, &d) in best.iter_mut().zip(&dist) {
            // The first of equally near modes, as a scan of the modes in order keeps.
            if d < b.1 {
                *b = (j, d);
            }
        }
    }
    let labels = best.into_iter().map(|(j, _)| j).collect();
    Clusters { labels, modes }
}

/// Where a mean-shift goes from a mean it passed through: what it ends with, and in how many
/// steps from that mean (counting the one taken from it).
#[derive(Debug, Clone)]
struct Ending {
    result: Option<(Vec<f32>, usize)>,
    steps: usize,
}

/// Means already passed through, by their bits, and where the shift went from each.
type Known = Mutex<HashMap<Vec<u32>, Ending>>;

/// Mean-shift from point `seed` until it settles: the mode and the points within the
/// bandwidth of it, or `None` when none are.
///
/// A step depends on nothing but the mean it starts from, so once a seed's mean is bit for
/// bit one that another seed passed through, the rest of its path is that seed's, and is
/// looked up instead of walked (provided it ended within this seed's remaining steps). Seeds in
/// one cluster soon have the same points within reach, hence the same next mean: most paths
/// end after a step or two this way, with the result a full walk gives.
fn shift_to_mode(
    points: &Embeddings,
    seed: usize,
    bw2: f64,
    known: &Known,
) -> Option<(Vec<f32>, usize)> {
    let dim = points.dim;
    let key = |m: &[f32]| m.iter().map(|x| x.to_bits()).collect::<Vec<u32>>();
    // The mean is kept in f32 between steps, as the embeddings are.
    let mut mean: Vec<f32> = points.row(seed).iter().map(|&x| x as f32).collect();
    let mut mean64: Vec<f64> = points.row(seed).to_vec();
    let mut dist = Vec::with_capacity(points.padded);
    let mut acc = vec![0f64; dim];
    let mut within = 0;
    let mut passed: Vec<Vec<u32>> = Vec::new();
    let mut ending = None;
    for step in 0..MAX_ITERS {
        let here = key(&mean);
        let seen = known.lock().ok().and_then(|k| k.get(&here).cloned());
        if let Some(e) = seen.filter(|e| e.steps <= MAX_ITERS - step) {
            ending = Some((e.result, step + e.steps));
            break;
        }
        passed.push(here);
        points.distances_to(&mean64, &mut dist);
        acc.iter_mut().for_each(|a| *a = 0.0);
        within = 0;
        for (i, &d) in dist.iter().enumerate() {
            if d <= bw2 {
                within += 1;
                for (a, x) in acc.iter_mut().zip(points.row(i)) {
                    *a += x;
                }
            }
        }
        if within == 0 {
            ending = Some((None, step + 1));
            break;
        }
        let next: Vec<f32> = acc.iter().map(|a| (a / within as f64) as f32).collect();
        let shift = dist2(&next, &mean);
        mean = next;
        mean64.clear();
        mean64.extend(mean.iter().map(|&x| f64::from(x)));
        if shift <= 1e-6 * bw2 {
            ending = Some((Some((mean.clone(), within)), step + 1));
            break;
        }
    }
    match ending {
        Some((result, end)) => {
            if let Ok(mut k) = known.lock() {
                for (step, here) in passed.into_iter().enumerate() {
                    k.entry(here).or_insert_with(|| Ending {
                        result: result.clone(),
                        steps: end - step,
                    });
                }
            }
            result
        }
        // Out of steps: where it stopped depends on where it started, so nothing is kept.
        None => (within > 0).then_some((mean, within)),
    }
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
        let refs = Embeddings::new(&refs);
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

    /// The mean-shift before its distances were vectorised: one point at a time, [`dist2`]
    /// throughout.
    fn scalar_mean_shift(points: &[&[f32]], bw: f64) -> (f64, Clusters) {
        let n = points.len();
        let k = ((0.3 * n as f64).ceil() as usize).clamp(1, n);
        let est = points
            .iter()
            .map(|p| {
                let mut row: Vec<f64> = points.iter().map(|q| dist2(p, q)).collect();
                *row.select_nth_unstable_by(k - 1, f64::total_cmp).1
            })
            .map(f64::sqrt)
            .sum::<f64>()
            / n as f64;
        let bw2 = bw * bw;
        let stride = n.div_ceil(MAX_SEEDS).max(1);
        let mut found = Vec::new();
        for seed in points.iter().step_by(stride) {
            let mut mean: Vec<f32> = seed.to_vec();
            let mut within = 0;
            for _ in 0..MAX_ITERS {
                let mut acc = vec![0f64; mean.len()];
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
            if within > 0 {
                found.push((mean, within));
            }
        }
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
        (est, Clusters { labels, modes })
    }

    #[test]
    fn vectorised_mean_shift_gives_the_scalar_ones_bits() {
        // Overlapping blobs in 32 dimensions, with counts that leave a partial lane block and
        // (at 600) more points than seeds.
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 40) as f32 / (1u64 << 24) as f32 - 0.5
        };
        for n in [3usize, 13, 97, 600] {
            let pts: Vec<Vec<f32>> = (0..n)
                .map(|i| {
                    let centre = (i % 4) as f32 * 0.6;
                    (0..32).map(|_| centre + 0.4 * next()).collect()
                })
                .collect();
            let refs: Vec<&[f32]> = pts.iter().map(Vec::as_slice).collect();
            let e = Embeddings::new(&refs);
            let mut d = Vec::new();
            e.distances_to(e.row(n / 2), &mut d);
            for (i, p) in refs.iter().enumerate() {
                assert_eq!(d[i].to_bits(), dist2(p, refs[n / 2]).to_bits(), "point {i}");
            }
            for bw in [0.3, 0.9, 2.5] {
                let (est, want) = scalar_mean_shift(&refs, bw);
                assert_eq!(
                    estimate_bandwidth(&e, 0.3).to_bits(),
                    est.to_bits(),
                    "n {n}"
                );
                let got = mean_shift(&e, bw);
                assert_eq!(got, want, "n {n}, bandwidth {bw}");
                if n == 600 && bw == 0.9 {
                    assert!(got.modes.len() >= 2, "{} modes", got.modes.len());
                }
            }
        }
    }
}
