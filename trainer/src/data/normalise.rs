//! The network's input: the cloud resampled to the network's point count ([`resample`]), in a
//! frame centred on its centroid and scaled so the farthest point is at distance 1
//! ([`normalise`]). Training and inference share these functions, so the data loading does not
//! depend on the inference.

use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// The translation and scale from a cloud's frame to the network's.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Normalisation {
    /// The cloud's centroid, subtracted first.
    pub centroid: [f32; 3],
    /// Multiplies centred coordinates.
    pub scale: f32,
}

impl Normalisation {
    /// The normalisation of `points`: their centroid and 1 / the largest distance from it.
    pub fn of(points: &[[f32; 3]]) -> Self {
        let n = points.len().max(1) as f64;
        let mut c = [0f64; 3];
        for p in points {
            for a in 0..3 {
                c[a] += f64::from(p[a]);
            }
        }
        let c = c.map(|x| x / n);
        let r = points
            .iter()
            .map(|p| {
                (0..3)
                    .map(|a| (f64::from(p[a]) - c[a]).powi(2))
                    .sum::<f64>()
                    .sqrt()
            })
            .fold(0.0, f64::max);
        Normalisation {
            centroid: c.map(|x| x as f32),
            scale: if r > 0.0 { (1.0 / r) as f32 } else { 1.0 },
        }
    }

    /// Maps one point into the network's frame.
    pub fn apply(&self, p: [f32; 3]) -> [f32; 3] {
        [0, 1, 2].map(|a| (p[a] - self.centroid[a]) * self.scale)
    }
}

/// Normalises `points` in place.
pub fn normalise(points: &mut [[f32; 3]]) -> Normalisation {
    let n = Normalisation::of(points);
    for p in points.iter_mut() {
        *p = n.apply(*p);
    }
    n
}

/// `want` indices into `0..have`: a seeded subset without repeats when there are enough
/// points, otherwise every point once and seeded repeats to fill up.
pub fn resample(have: usize, want: usize, seed: u64) -> Vec<usize> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut all: Vec<usize> = (0..have).collect();
    all.shuffle(&mut rng);
    if have >= want {
        all.truncate(want);
        all
    } else {
        use rand::Rng;
        let mut out = all;
        while out.len() < want {
            out.push(rng.gen_range(0..have));
        }
        out
    }
}

/// The rotation (rows: the axes) into the principal frame of centred `points`: the
/// eigenvectors of their covariance, largest variance first, each signed so that the points'
/// third moment along it is not negative, the last the cross product of the first two (a proper
/// rotation). A turned copy of a cloud has the same principal frame turned with it, so the cloud
/// seen in that frame is the same whatever its rotation (up to ties of variance or of skew).
pub fn principal_frame(points: &[[f32; 3]]) -> glam::DMat3 {
    use glam::DVec3;
    let v = |p: &[f32; 3]| DVec3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
    let n = points.len().max(1) as f64;
    let centre = points.iter().map(v).sum::<DVec3>() / n;
    let mut c = nalgebra::Matrix3::<f64>::zeros();
    for p in points {
        let d = v(p) - centre;
        let d = nalgebra::Vector3::new(d.x, d.y, d.z);
        c += d * d.transpose();
    }
    let e = nalgebra::SymmetricEigen::new(c / n);
    let mut order = [0usize, 1, 2];
    order.sort_by(|&a, &b| e.eigenvalues[b].total_cmp(&e.eigenvalues[a]));
    let axis = |i: usize| {
        let col = e.eigenvectors.column(order[i]);
        let a = DVec3::new(col[0], col[1], col[2]).normalize_or_zero();
        let skew: f64 = points.iter().map(|p| (v(p) - centre).dot(a).powi(3)).sum();
        if skew < 0.0 {
            -a
        } else {
            a
        }
    };
    let (x, y) = (axis(0), axis(1));
    let z = x.cross(y);
    if !(x.is_finite() && y.is_finite() && z.length_squared() > 0.5) {
        return glam::DMat3::IDENTITY;
    }
    glam::DMat3::from_cols(x, y, z).transpose()
}

/// `points` turned into their [`principal_frame`], in place.
pub fn to_principal_frame(points: &mut [[f32; 3]]) -> glam::DMat3 {
    let r = principal_frame(points);
    for p in points.iter_mut() {
        let q = r * glam::DVec3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
        *p = [q.x as f32, q.y as f32, q.z as f32];
    }
    r
}
