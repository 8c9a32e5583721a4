//! Choosing the inference setting on the validation split: the stable-point threshold, the
//! points a cloud is resampled to, whether to fall back to lower thresholds, and whether to rest
//! the planes on the cloud's hull ([`super::settle`]). The network's
//! stable probabilities are not calibrated: a model trained for an epoch or a few rarely says
//! more than 0.5 about anything, and at 0.5 finds no plane in most views. These are inference
//! parameters like mean-shift's bandwidth, so they are chosen on validation views and stored in
//! the checkpoint, never on the objects a model is evaluated on.

use glam::DVec3;
use indicatif::ProgressBar;

use super::params::{ThresholdCalibration, ThresholdScore};
use super::settle::{placement_normal, RestingHull};
use super::{
    cloud_points, extract_planes, fallback_planes, InferError, InferParams, PredictedPlane,
    Predictor,
};

/// The thresholds tried: 0.05, 0.10, …, 0.90.
pub fn threshold_grid() -> Vec<f64> {
    (1..=18).map(|i| f64::from(i) * 0.05).collect()
}

/// A validation view: its points and the outward normals of the stable planes seen in it.
#[derive(Debug)]
pub struct LabelledView {
    /// Points, object frame.
    pub points: Vec<[f32; 3]>,
    /// Outward normals of the stable planes with support points in the view, object frame.
    pub stable_normals: Vec<DVec3>,
}

/// Runs the network once per view and point count of `point_counts`, and the post-processing at
/// every threshold of `grid`, with and without the fallback and the resting step;
/// views without a visible stable plane are skipped (no threshold can place them right).
/// `progress` advances by one per view tried.
pub fn calibrate_threshold(
    predictor: &Predictor,
    views: &[LabelledView],
    point_counts: &[usize],
    grid: &[f64],
    success_deg: f64,
    progress: &ProgressBar,
) -> Result<ThresholdCalibration, InferError> {
    let mut scores: Vec<ThresholdScore> = point_counts
        .iter()
        .flat_map(|&points| grid.iter().map(move |&t| (points, t)))
        .map(|(points, threshold)| ThresholdScore {
            points,
            threshold,
            placed: 0,
            no_plane: 0,
            placed_with_fallback: 0,
            placed_settled: 0,
            placed_with_fallback_settled: 0,
        })
        .collect();
    let mut clouds = 0;
    for view in views.iter().filter(|v| !v.stable_normals.is_empty()) {
        clouds += 1;
        progress.inc(1);
        let hull = RestingHull::of(&cloud_points(&view.points));
        for &points in point_counts {
            let evidence = predictor.evidence_at(&view.points, points)?;
            let evidence = evidence.as_point_evidence();
            let placed = |n: DVec3| {
                view.stable_normals
                    .iter()
                    .any(|t| n.angle_between(*t).to_degrees() <= success_deg)
            };
            // (placed as fitted, placed rested). Only the best plane is placed, so only it is
            // rested.
            let verdict = |planes: &[PredictedPlane]| {
                planes.first().map_or((false, false), |best| {
                    let fitted = DVec3::from_array(best.fitted_normal);
                    (
                        placed(fitted),
                        placed(placement_normal(hull.as_ref(), fitted)),
                    )
                })
            };
            for score in scores.iter_mut().filter(|s| s.points == points) {
                let params = InferParams {
                    stable_threshold: score.threshold,
                    fallback: false,
                    ..predictor.params.clone()
                };
                let planes = extract_planes(&evidence, &params);
                score.no_plane += usize::from(planes.is_empty());
                let plain = verdict(&planes);
                // The fallback changes only views without a plane.
                let with_fallback = if planes.is_empty() {
                    verdict(&fallback_planes(&evidence, &params))
                } else {
                    plain
                };
                score.placed += usize::from(plain.0);
                score.placed_settled += usize::from(plain.1);
                score.placed_with_fallback += usize::from(with_fallback.0);
                score.placed_with_fallback_settled += usize::from(with_fallback.1);
            }
        }
    }
    // Candidates in order of preference on a tie: fewer points (faster) first, then nearer 0.5,
    // then no fallback, then no resting step.
    let mut candidates: Vec<Candidate> = scores
        .iter()
        .flat_map(|s| {
            [
                (false, false, s.placed),
                (true, false, s.placed_with_fallback),
                (false, true, s.placed_settled),
                (true, true, s.placed_with_fallback_settled),
            ]
            .map(|(fallback, settle, placed)| Candidate {
                points: s.points,
                threshold: s.threshold,
                fallback,
                settle,
                placed,
            })
        })
        .collect();
    candidates.sort_by(|a, b| {
        a.points
            .cmp(&b.points)
            .then(
                (a.threshold - 0.5)
                    .abs()
                    .total_cmp(&(b.threshold - 0.5).abs()),
            )
            .then(a.fallback.cmp(&b.fallback))
            .then(a.settle.cmp(&b.settle))
    });
    let best = candidates
        .iter()
        .fold(None, |best: Option<&Candidate>, c| match best {
            Some(b) if b.placed >= c.placed => Some(b),
            _ => Some(c),
        });
    let p = &predictor.params;
    let (points, threshold, fallback, settle) = best
        .map_or((p.points, p.stable_threshold, p.fallback, p.settle), |b| {
            (b.points, b.threshold, b.fallback, b.settle)
        });
    Ok(ThresholdCalibration {
        threshold,
        fallback,
        settle,
        points,
        clouds,
        success_deg,
        grid: scores,
    })
}

/// One setting of the grid with what it placed.
struct Candidate {
    points: usize,
    threshold: f64,
    fallback: bool,
    settle: bool,
    placed: usize,
}
