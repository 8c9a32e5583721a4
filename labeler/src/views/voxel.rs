//! Voxel downsampling and resampling to a fixed count.

use glam::DVec3;
use rand::Rng;

/// Bits per axis of a packed voxel key: 2²¹ voxels of 5 mm span 10 km, so only absurd voxel
/// sizes or stray points take the slow path.
const KEY_BITS: u32 = 21;

/// One representative per occupied voxel of edge `voxel` (grid anchored at the object origin),
/// as indices into `pts`, ordered by voxel key (x, then y, then z).
///
/// The representative is the point closest to the voxel centre (ties: lowest index), not the
/// centroid: it stays a real sample of the surface (a centroid of points on two faces of an
/// edge lies inside the object, and one across a depth discontinuity floats in the air), and
/// the noise of a noisy view survives point by point instead of being averaged down by a
/// varying number of samples per voxel. Closest-to-centre also spreads the representatives
/// about one voxel apart, like a grid filter, rather than clumping them.
pub(super) fn downsample(pts: &[DVec3], voxel: f64) -> Vec<u32> {
    if pts.is_empty() {
        return Vec::new();
    }
    let inv = 1.0 / voxel;
    let cell = |p: DVec3| -> [i64; 3] { (p * inv).floor().to_array().map(|c| c as i64) };
    let mut lo = [i64::MAX; 3];
    let mut hi = [i64::MIN; 3];
    for &p in pts {
        let k = cell(p);
        for a in 0..3 {
            lo[a] = lo[a].min(k[a]);
            hi[a] = hi[a].max(k[a]);
        }
    }
    // Squared distance to the voxel centre in voxel units, in [0, 0.75].
    let centre_dist = |p: DVec3, k: [i64; 3]| -> f64 {
        let c = (DVec3::new(k[0] as f64, k[1] as f64, k[2] as f64) + 0.5) * voxel;
        (p - c).length_squared() * inv * inv
    };
    let fits = (0..3).all(|a| {
        hi[a]
            .checked_sub(lo[a])
            .is_some_and(|r| r < (1 << KEY_BITS))
    });
    let mut out = Vec::new();
    if fits {
        // Key, distance and index packed into one u128 sort several times faster than tuples;
        // a positive f32's bits order like the value.
        let mut packed: Vec<u128> = pts
            .iter()
            .enumerate()
            .map(|(i, &p)| {
                let k = cell(p);
                let key = (0..3).fold(0u128, |acc, a| (acc << KEY_BITS) | ((k[a] - lo[a]) as u128));
                let d = (centre_dist(p, k) as f32).to_bits();
                (key << 64) | (u128::from(d) << 32) | (i as u128)
            })
            .collect();
        packed.sort_unstable();
        let mut last = None;
        for v in packed {
            let key = v >> 64;
            if last != Some(key) {
                last = Some(key);
                out.push(v as u32);
            }
        }
    } else {
        let mut items: Vec<([i64; 3], f64, u32)> = pts
            .iter()
            .enumerate()
            .map(|(i, &p)| {
                let k = cell(p);
                (k, centre_dist(p, k), i as u32)
            })
            .collect();
        items.sort_unstable_by(|a, b| a.0.cmp(&b.0).then(a.1.total_cmp(&b.1)).then(a.2.cmp(&b.2)));
        let mut last = None;
        for (k, _, i) in items {
            if last != Some(k) {
                last = Some(k);
                out.push(i);
            }
        }
    }
    out
}

/// `n` indices into `0..unique` in random order: a uniform subset when there are enough, else
/// every index once plus draws with replacement (so no distinct point is lost to resampling).
/// Empty when `unique == 0`. Sampling on u32 keeps the stream the same on 32- and 64-bit
/// targets, and the hand-written Fisher–Yates keeps it independent of rand's algorithm choice.
pub(super) fn resample<R: Rng>(unique: usize, n: usize, rng: &mut R) -> Vec<u32> {
    if unique == 0 || n == 0 {
        return Vec::new();
    }
    let u = u32::try_from(unique).unwrap_or(u32::MAX);
    let mut idx: Vec<u32> = (0..u).collect();
    if idx.len() >= n {
        for i in 0..n {
            let j = rng.gen_range(i as u32..u) as usize;
            idx.swap(i, j);
        }
        idx.truncate(n);
    } else {
        while idx.len() < n {
            idx.push(rng.gen_range(0..u));
        }
        for i in (1..idx.len()).rev() {
            let j = rng.gen_range(0..=i as u32) as usize;
            idx.swap(i, j);
        }
    }
    idx
}
