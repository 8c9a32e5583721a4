//! The label-fidelity audit: the planes whose simulated verdict disagrees with the
//! rocking-aware analytic verdict (see [`crate::rocking`]) outside a band around the test tilt,
//! each with the reason the simulation gives, and the analytic faces no drop reached.
//!
//! The rules live here, where the labels are made, and are applied once per object
//! ([`audit_counts`], carried in its [`ObjectRecord`](crate::encode::ObjectRecord)); the shard
//! writer, the coordinator and the manifest only add the counts ([`LabelAudit`]'s sums).
//!
//! Within the band (`tilt ± band`) the two verdicts may differ by a hair (an object that rocks
//! exactly to the rotation allowance, a margin a fraction of a degree from the tilt); outside it
//! a disagreement is a fact about the labels an operator should see.

use crate::annotate::{Annotation, Plane};
use serde::{Deserialize, Serialize};
pub use uop_proto::farm::v1::LabelAudit;

pub use crate::params::AUDIT_BAND_DEG;

/// Why the simulated verdict of a plane disagrees with the rocking-aware one.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Reason {
    /// The simulation rejected the plane because a trial turned the object past the rotation
    /// allowance, while the rolled hull holds beyond the band.
    RockedPastAllowance,
    /// The simulation rejected it because the object slid further than the slide limit.
    Slid,
    /// The simulation rejected it because the object never came to rest (`U ≥ ε₂` at the end).
    NeverSettled,
    /// The simulation held a plane on which the rolled hull tips (or rocks past the allowance)
    /// below the band.
    HeldButTips,
    /// A hull face the rolled hull holds beyond the band that no drop came to rest on, so it has
    /// no candidate plane and no simulated verdict at all.
    NoCandidate,
}

impl Reason {
    /// Every reason, in the order summaries list them.
    pub const ALL: [Reason; 5] = [
        Reason::RockedPastAllowance,
        Reason::Slid,
        Reason::NeverSettled,
        Reason::HeldButTips,
        Reason::NoCandidate,
    ];

    /// The snake-case name used in JSON and in summaries.
    pub fn name(self) -> &'static str {
        match self {
            Reason::RockedPastAllowance => "rocked_past_allowance",
            Reason::Slid => "slid",
            Reason::NeverSettled => "never_settled",
            Reason::HeldButTips => "held_but_tips",
            Reason::NoCandidate => "no_candidate",
        }
    }
}

/// The limits an audit judges by: the labelling parameters' tilt and trial limits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AuditLimits {
    /// The test tilt, degrees (`tilt_deg`).
    pub tilt_deg: f64,
    /// Half-width of the band around it, degrees ([`AUDIT_BAND_DEG`]).
    pub band_deg: f64,
    /// The trials' rotation allowance, degrees (`tilt_max_rotation_deg`).
    pub max_rotation_deg: f64,
    /// The trials' slide limit, metres at the normalised scale (`tilt_max_slide` × size).
    pub max_slide_m: f64,
}

/// Why `p`'s simulated verdict disagrees with its rocking-aware one outside the band, or `None`
/// when they agree (within it).
pub fn classify(p: &Plane, l: &AuditLimits) -> Option<Reason> {
    if p.stable && p.rocking_margin_deg < l.tilt_deg - l.band_deg {
        return Some(Reason::HeldButTips);
    }
    if p.stable || p.rocking_margin_deg <= l.tilt_deg + l.band_deg {
        return None;
    }
    // Rejected: the first failing trial's first broken limit.
    Some(match p.tilt_trials.iter().find(|t| !t.stable) {
        Some(t) if t.rotation_deg >= l.max_rotation_deg => Reason::RockedPastAllowance,
        Some(t) if t.slide_m >= l.max_slide_m => Reason::Slid,
        // What is left of a failing trial: `U` at or above ε₂ at the end.
        _ => Reason::NeverSettled,
    })
}

/// Adds one listed disagreement to `c`.
pub fn count(c: &mut LabelAudit, r: Reason) {
    match r {
        Reason::RockedPastAllowance => c.rocked_past_allowance += 1,
        Reason::Slid => c.slid += 1,
        Reason::NeverSettled => c.never_settled += 1,
        Reason::HeldButTips => c.held_but_tips += 1,
        Reason::NoCandidate => c.no_candidate += 1,
    }
    if r != Reason::NoCandidate {
        c.disagreements += 1;
    }
}

/// The count of one reason in `c`.
pub fn of(c: &LabelAudit, r: Reason) -> u64 {
    match r {
        Reason::RockedPastAllowance => c.rocked_past_allowance,
        Reason::Slid => c.slid,
        Reason::NeverSettled => c.never_settled,
        Reason::HeldButTips => c.held_but_tips,
        Reason::NoCandidate => c.no_candidate,
    }
}

/// One line: planes, disagreements (and their share) and the count of every reason.
pub fn summary(c: &LabelAudit) -> String {
    let share = if c.planes == 0 {
        0.0
    } else {
        100.0 * c.disagreements as f64 / c.planes as f64
    };
    let reasons: Vec<String> = Reason::ALL
        .iter()
        .map(|r| format!("{} {}", r.name(), of(c, *r)))
        .collect();
    format!(
        "audit: {} planes, {} disagree outside ±{AUDIT_BAND_DEG}° of the tilt ({share:.1} %): {}",
        c.planes,
        c.disagreements,
        reasons.join(", ")
    )
}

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
        if let Some(reason) = classify(p, &l) {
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

/// The counts of one annotation's audit: its planes, the disagreements by reason, and its
/// uncovered faces.
pub fn audit_counts(a: &Annotation) -> LabelAudit {
    let mut c = LabelAudit {
        planes: a.planes.len() as u64,
        ..LabelAudit::default()
    };
    for d in audit(a) {
        count(&mut c, d.reason);
    }
    c
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::annotate::TiltTrial;

    /// A plane with this verdict and rocking margin, its trials all turning `rotation_deg` and
    /// sliding `slide_m`.
    fn plane(stable: bool, rocking_margin_deg: f64, rotation_deg: f64, slide_m: f64) -> Plane {
        Plane {
            normal: [0.0, 0.0, -1.0],
            drops: 16,
            stable,
            tilt_margin_deg: rocking_margin_deg,
            analytic_stable: rocking_margin_deg > 10.0,
            rocking_margin_deg,
            rocking_stable: rocking_margin_deg > 10.0,
            rocking_azimuth_deg: 0.0,
            rocking_rotation_deg: None,
            rocking_rest_normal: None,
            support_points: 10,
            refined: false,
            weakest_direction: [1.0, 0.0, 0.0],
            tilt_trials: (0..5)
                .map(|k| TiltTrial {
                    azimuth_deg: 72.0 * k as f64,
                    rotation_deg,
                    slide_m,
                    instability: Some(1e-3),
                    stable,
                })
                .collect(),
        }
    }

    #[test]
    fn each_disagreement_gets_the_first_limit_its_first_failing_trial_broke() {
        let l = AuditLimits {
            tilt_deg: 10.0,
            band_deg: AUDIT_BAND_DEG,
            max_rotation_deg: 2.0,
            max_slide_m: 0.005,
        };
        // Held although the rolled hull tips at 4°.
        assert_eq!(
            classify(&plane(true, 4.0, 0.5, 1e-4), &l),
            Some(Reason::HeldButTips)
        );
        // Rejected after turning 3° where the rolled hull holds to 20°.
        assert_eq!(
            classify(&plane(false, 20.0, 3.0, 1e-4), &l),
            Some(Reason::RockedPastAllowance)
        );
        // Rejected after sliding 1 cm.
        assert_eq!(
            classify(&plane(false, 15.0, 0.5, 0.01), &l),
            Some(Reason::Slid)
        );
        // Rejected within both limits: it never came to rest.
        assert_eq!(
            classify(&plane(false, 15.0, 0.5, 1e-4), &l),
            Some(Reason::NeverSettled)
        );
        // Inside the band either way, and agreeing verdicts: nothing to list.
        assert_eq!(classify(&plane(true, 11.0, 0.5, 1e-4), &l), None);
        assert_eq!(classify(&plane(false, 11.9, 3.0, 1e-4), &l), None);
        assert_eq!(classify(&plane(false, 2.0, 3.0, 1e-4), &l), None);
        assert_eq!(classify(&plane(true, 30.0, 0.5, 1e-4), &l), None);
    }

    #[test]
    fn counts_and_their_summary() {
        let mut c = LabelAudit {
            planes: 4,
            ..Default::default()
        };
        for r in [Reason::Slid, Reason::NeverSettled, Reason::NoCandidate] {
            count(&mut c, r);
        }
        // An uncovered face is no disagreement of a candidate plane.
        assert_eq!((c.disagreements, c.no_candidate), (2, 1));
        assert_eq!(of(&c, Reason::Slid), 1);
        assert_eq!(
            summary(&c),
            "audit: 4 planes, 2 disagree outside ±2° of the tilt (50.0 %): rocked_past_allowance 0, \
             slid 1, never_settled 1, held_but_tips 0, no_candidate 1"
        );
    }
}
