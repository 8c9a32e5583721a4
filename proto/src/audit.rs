//! The label-fidelity audit's rules, shared by the labeler (which prints the audit) and the
//! dataset (which counts it per shard): a plane whose simulated verdict disagrees with the
//! rocking-aware analytic verdict outside a band around the test tilt, and why.
//!
//! Within the band (`tilt ± band`) the two may differ by a hair (an object that rocks exactly to
//! the rotation allowance, a margin a fraction of a degree from the tilt); outside it a
//! disagreement is a fact about the labels an operator should see.

use crate::dataset::v1 as pb;
use serde::{Deserialize, Serialize};

/// Half-width of the band around the test tilt inside which a disagreement is not counted,
/// degrees.
pub const AUDIT_BAND_DEG: f64 = 2.0;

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

impl AuditLimits {
    /// The limits of the labelling parameters given as their JSON (an annotation's
    /// `params_json`); `None` when it lacks a tilt or trial limit.
    pub fn from_params_json(json: &str) -> Option<Self> {
        #[derive(Deserialize)]
        struct P {
            tilt_deg: f64,
            tilt_max_rotation_deg: f64,
            tilt_max_slide: f64,
            target_size: Option<f64>,
        }
        let p: P = serde_json::from_str(json).ok()?;
        Some(AuditLimits {
            tilt_deg: p.tilt_deg,
            band_deg: AUDIT_BAND_DEG,
            max_rotation_deg: p.tilt_max_rotation_deg,
            // With source units kept (no target size) the limit depends on the mesh; a metre
            // stands in, which only matters for telling `slid` from `never_settled`.
            max_slide_m: p.tilt_max_slide * p.target_size.unwrap_or(1.0),
        })
    }
}

/// Why `p`'s simulated verdict disagrees with its rocking-aware one outside the band, or `None`
/// when they agree (within it).
pub fn classify(p: &pb::Plane, l: &AuditLimits) -> Option<Reason> {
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

/// Counts of an audit, additive over objects and shards.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct AuditCounts {
    /// Candidate planes audited.
    pub planes: u64,
    /// Planes whose verdicts disagree outside the band (uncovered faces not included).
    pub disagreements: u64,
    /// Of those: rejected, a trial turned past the allowance.
    pub rocked_past_allowance: u64,
    /// Of those: rejected, the object slid.
    pub slid: u64,
    /// Of those: rejected, never came to rest.
    pub never_settled: u64,
    /// Of those: held although the rolled hull tips.
    pub held_but_tips: u64,
    /// Hull faces the rolled hull holds beyond the band that have no candidate plane.
    pub no_candidate: u64,
}

impl AuditCounts {
    /// Adds one listed disagreement.
    pub fn count(&mut self, r: Reason) {
        match r {
            Reason::RockedPastAllowance => self.rocked_past_allowance += 1,
            Reason::Slid => self.slid += 1,
            Reason::NeverSettled => self.never_settled += 1,
            Reason::HeldButTips => self.held_but_tips += 1,
            Reason::NoCandidate => self.no_candidate += 1,
        }
        if r != Reason::NoCandidate {
            self.disagreements += 1;
        }
    }

    /// The count of one reason.
    pub fn of(&self, r: Reason) -> u64 {
        match r {
            Reason::RockedPastAllowance => self.rocked_past_allowance,
            Reason::Slid => self.slid,
            Reason::NeverSettled => self.never_settled,
            Reason::HeldButTips => self.held_but_tips,
            Reason::NoCandidate => self.no_candidate,
        }
    }

    /// The sum of some audits; `None` when there are none (as for shards written before the
    /// audit existed).
    pub fn sum<'a>(audits: impl IntoIterator<Item = &'a AuditCounts>) -> Option<Self> {
        audits.into_iter().fold(None, |acc, a| {
            let mut t = acc.unwrap_or_default();
            t.add(a);
            Some(t)
        })
    }

    /// Sums two audits.
    pub fn add(&mut self, o: &AuditCounts) {
        self.planes += o.planes;
        self.disagreements += o.disagreements;
        self.rocked_past_allowance += o.rocked_past_allowance;
        self.slid += o.slid;
        self.never_settled += o.never_settled;
        self.held_but_tips += o.held_but_tips;
        self.no_candidate += o.no_candidate;
    }

    /// The counts of one annotation (its planes and its uncovered faces).
    pub fn of_annotation(a: &pb::ObjectAnnotation, l: &AuditLimits) -> Self {
        let mut c = AuditCounts {
            planes: a.planes.len() as u64,
            ..Self::default()
        };
        for r in a.planes.iter().filter_map(|p| classify(p, l)) {
            c.count(r);
        }
        c.no_candidate += (a.uncovered_face_normals.len() / 3) as u64;
        c
    }

    /// One line: planes, disagreements (and their share) and the count of every reason.
    pub fn summary(&self) -> String {
        let share = if self.planes == 0 {
            0.0
        } else {
            100.0 * self.disagreements as f64 / self.planes as f64
        };
        let reasons: Vec<String> = Reason::ALL
            .iter()
            .map(|r| format!("{} {}", r.name(), self.of(*r)))
            .collect();
        format!(
            "audit: {} planes, {} disagree outside ±{AUDIT_BAND_DEG}° of the tilt ({share:.1} %): {}",
            self.planes,
            self.disagreements,
            reasons.join(", ")
        )
    }
}

impl From<AuditCounts> for crate::farm::v1::LabelAudit {
    fn from(c: AuditCounts) -> Self {
        Self {
            planes: c.planes,
            disagreements: c.disagreements,
            rocked_past_allowance: c.rocked_past_allowance,
            slid: c.slid,
            never_settled: c.never_settled,
            held_but_tips: c.held_but_tips,
            no_candidate: c.no_candidate,
        }
    }
}

impl From<crate::farm::v1::LabelAudit> for AuditCounts {
    fn from(c: crate::farm::v1::LabelAudit) -> Self {
        Self {
            planes: c.planes,
            disagreements: c.disagreements,
            rocked_past_allowance: c.rocked_past_allowance,
            slid: c.slid,
            never_settled: c.never_settled,
            held_but_tips: c.held_but_tips,
            no_candidate: c.no_candidate,
        }
    }
}
