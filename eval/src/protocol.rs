//! The protocol of a run: every setting that fixes its numbers, so that two tables can be
//! compared without guessing (placement duration, tilt, early stop, the physics, each method's
//! seed or checkpoint).

use crate::trial::{Physics, PlacementSettings, SUCCESS_DEG};
use serde::Serialize;
use std::fmt::Write as _;

/// What a run did to every placement, and what fixed each method's answers.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Protocol {
    /// Simulated seconds per placement.
    pub duration_s: f64,
    /// Table tilt, degrees (down along the world's +x).
    pub tilt_deg: f64,
    /// A placement ends after this long at rest; `None`: always the whole duration.
    pub rest_hold_s: Option<f64>,
    /// Gap under the lowest hull point at the start, as a fraction of the object's size.
    pub clearance: f64,
    /// Seconds between samples of the stability curves.
    pub curve_dt: f64,
    /// A placement succeeds when it turned less than this in all, degrees.
    pub success_deg: f64,
    /// Each method, in the order of the tables, with what fixes its answers.
    pub methods: Vec<MethodProtocol>,
    /// The physics settings met among the objects (from their labelling parameters), each with
    /// the number of objects that use it; one entry when the dataset was labelled uniformly.
    pub physics: Vec<PhysicsCount>,
}

/// One method and what fixes its answers ([`crate::PlacementMethod::protocol`]).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MethodProtocol {
    /// The method's name in the tables.
    pub name: String,
    /// Its seed, checkpoint hash or parameters, in words.
    pub settings: String,
}

/// A physics setting met among the objects, with the number of objects that use it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PhysicsCount {
    /// The setting.
    #[serde(flatten)]
    pub physics: Physics,
    /// Objects evaluated with it.
    pub objects: usize,
}

impl Protocol {
    /// The protocol of placements made with `s` (its physics not counted yet: see
    /// [`Protocol::count_physics`]) by `methods`.
    pub fn new(s: &PlacementSettings, methods: Vec<MethodProtocol>) -> Self {
        Protocol {
            duration_s: s.duration_s,
            tilt_deg: s.tilt_deg,
            rest_hold_s: s.rest_hold_s,
            clearance: s.clearance,
            curve_dt: s.curve_dt,
            success_deg: SUCCESS_DEG,
            methods,
            physics: Vec::new(),
        }
    }

    /// Counts one more object evaluated with the physics `p`.
    pub fn count_physics(&mut self, p: Physics) {
        match self.physics.iter_mut().find(|q| q.physics == p) {
            Some(q) => q.objects += 1,
            None => self.physics.push(PhysicsCount {
                physics: p,
                objects: 1,
            }),
        }
    }

    /// The settings of method `name`, in words (empty for a method the protocol lacks).
    pub fn method_settings(&self, name: &str) -> &str {
        self.methods
            .iter()
            .find(|m| m.name == name)
            .map_or("", |m| m.settings.as_str())
    }

    /// The early-stop setting in words.
    pub fn early_stop(&self) -> String {
        match self.rest_hold_s {
            Some(h) => format!("after {h} s at rest"),
            None => "none (every placement runs the whole duration)".to_string(),
        }
    }

    /// The protocol as a Markdown list.
    pub fn markdown(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(
            s,
            "- Placement: {} s simulated; table tilt {}° (down along +x); early stop: {}; \
             start {:.2} % of the object's size above the table; success: accumulated rotation \
             under {}°; curves sampled every {} s.",
            self.duration_s,
            self.tilt_deg,
            self.early_stop(),
            self.clearance * 100.0,
            self.success_deg,
            self.curve_dt
        );
        for PhysicsCount {
            physics: p,
            objects,
        } in &self.physics
        {
            let _ = writeln!(
                s,
                "- Physics ({} objects, from their labelling parameters): dt {} s, friction {}, \
                 {} solver iterations, support-contact hook {}, rest measure window {} steps \
                 with ε₁ = {}.",
                objects,
                p.dt,
                p.friction,
                p.solver_iterations,
                if p.full_support_contacts { "on" } else { "off" },
                p.window,
                p.eps_rest
            );
        }
        let _ = writeln!(
            s,
            "- Independence: every trial runs in a physics world of its own, so its result \
             depends only on the mesh, the cloud, the method's answer and these settings."
        );
        for m in &self.methods {
            let _ = writeln!(s, "- Method {}: {}.", m.name, m.settings);
        }
        s
    }
}
