//! The label-fidelity audit of one annotation: the planes whose simulated verdict disagrees with
//! the rocking-aware analytic verdict (see [`crate::rocking`]) outside a band around the test
//! tilt, each with the reason the simulation gives, and the analytic faces no drop reached. The
//! rules are [`uop_proto::audit`]'s, which the dataset uses to count them per shard.

use crate::annotate::Annotation;
use crate::record::plane_record;
use serde::Serialize;
pub use uop_proto::audit::{classify, AuditCounts, AuditLimits, Reason, AUDIT_BAND_DEG};

/// One plane (or uncovered face) the audit lists.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Disagreement {
    /// Index into the annotation's `planes`; `None` for an uncovered face.
    pub plane: Option<usize>,
    /// The plane's normal, or the uncovered face's (object → table, input frame).
    pub normal: [f64; 3],
    /// Why the verdicts differ.
    pub reason: Reason,
    /// The simulated verdict (`false` for an uncovered face: it was never tried).
    pub stable: bool,
    /// The rocking-aware margin, degrees (for an uncovered face: at least `tilt + band`).
    pub rocking_margin_deg: f64,
    /// The single-facet margin, degrees (`None` for an uncovered face).
    pub tilt_margin_deg: Option<f64>,
    /// Largest rotation over the simulated trials, degrees (`None` for an uncovered face).
    pub max_trial_rotation_deg: Option<f64>,
}

/// The audit limits of an annotation's parameters.
pub fn limits(a: &Annotation) -> AuditLimits {
    // The slide limit is a fraction of the normalised largest side (in source units with
    // `--keep-units`), as the trials apply it.
    let size = a
        .params
        .target_size
        .unwrap_or_else(|| a.bbox_size.iter().copied().fold(0.0, f64::max));
    AuditLimits {
        tilt_deg: a.params.tilt_deg,
        band_deg: AUDIT_BAND_DEG,
        max_rotation_deg: a.params.tilt_max_rotation_deg,
        max_slide_m: a.params.tilt_max_slide * size,
    }
}

/// The disagreements of one annotation, in plane order, then its uncovered faces.
pub fn audit(a: &Annotation) -> Vec<Disagreement> {
    let l = limits(a);
    let mut out = Vec::new();
    for (i, p) in a.planes.iter().enumerate() {
        if let Some(reason) = classify(&plane_record(p), &l) {
            out.push(Disagreement {
                plane: Some(i),
                normal: p.normal,
                reason,
                stable: p.stable,
                rocking_margin_deg: p.rocking_margin_deg,
                tilt_margin_deg: Some(p.tilt_margin_deg),
                max_trial_rotation_deg: p
                    .tilt_trials
                    .iter()
                    .map(|t| t.rotation_deg)
                    .reduce(f64::max),
            });
        }
    }
    for f in &a.uncovered_faces {
        out.push(Disagreement {
            plane: None,
            normal: *f,
            reason: Reason::NoCandidate,
            stable: false,
            rocking_margin_deg: l.tilt_deg + l.band_deg,
            tilt_margin_deg: None,
            max_trial_rotation_deg: None,
        });
    }
    out
}

/// The counts of one annotation's audit.
pub fn audit_counts(a: &Annotation) -> AuditCounts {
    let mut c = AuditCounts {
        planes: a.planes.len() as u64,
        ..AuditCounts::default()
    };
    for d in audit(a) {
        c.count(d.reason);
    }
    c
}
