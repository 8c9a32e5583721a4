//! Aggregation of trials into the figures of one table cell: object stability and success
//! rate, per object first, then over objects.

use crate::run::TrialRecord;
use std::collections::BTreeMap;

/// One cell group of a table: a method on a subset of the trials.
#[derive(Debug, Clone, PartialEq)]
pub struct Cell {
    /// Objects with at least one trial in the cell.
    pub objects: usize,
    /// Trials in the cell.
    pub trials: usize,
    /// Trials where the method found no plane.
    pub no_plane: usize,
    /// Object stability: accumulated rotation (°) and translation (cm), per object averaged over
    /// its placed trials, then over objects. `None` when nothing was placed.
    pub rotation_deg: Option<f64>,
    /// Accumulated translation (cm), averaged as `rotation_deg`.
    pub translation_cm: Option<f64>,
    /// Success rate in percent, per object over all its trials (no plane = failure), then over
    /// objects. `None` without trials.
    pub success_pct: Option<f64>,
}

/// Aggregates trials of one method.
pub fn cell<'a>(trials: impl IntoIterator<Item = &'a TrialRecord>) -> Cell {
    struct Obj {
        trials: usize,
        success: usize,
        rot: f64,
        trans: f64,
        placed: usize,
    }
    let mut by_object: BTreeMap<&str, Obj> = BTreeMap::new();
    let mut no_plane = 0;
    let mut n = 0;
    for t in trials {
        n += 1;
        let o = by_object.entry(&t.object_id).or_insert(Obj {
            trials: 0,
            success: 0,
            rot: 0.0,
            trans: 0.0,
            placed: 0,
        });
        o.trials += 1;
        match &t.outcome {
            Some(out) => {
                o.placed += 1;
                o.rot += out.rotation_deg;
                o.trans += out.translation_cm;
                o.success += out.success as usize;
            }
            None => no_plane += 1,
        }
    }
    let placed: Vec<&Obj> = by_object.values().filter(|o| o.placed > 0).collect();
    let mean = |f: &dyn Fn(&Obj) -> f64| {
        (!placed.is_empty()).then(|| {
            placed.iter().map(|o| f(o) / o.placed as f64).sum::<f64>() / placed.len() as f64
        })
    };
    Cell {
        objects: by_object.len(),
        trials: n,
        no_plane,
        rotation_deg: mean(&|o| o.rot),
        translation_cm: mean(&|o| o.trans),
        success_pct: (!by_object.is_empty()).then(|| {
            100.0
                * by_object
                    .values()
                    .map(|o| o.success as f64 / o.trials as f64)
                    .sum::<f64>()
                / by_object.len() as f64
        }),
    }
}
