//! An evaluation run: every object, every cloud, every method, one placement trial each.

use crate::data::{category_of, points, prepare, read_checked_mesh, read_shard};
use crate::methods::PlacementMethod;
use crate::trial::{run_placements, PlacementSettings, TrialOutcome};
use crate::EvalError;
use glam::DVec3;
use rayon::prelude::*;
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};
use uop_dataset::ObjectRecord;

/// Which cloud a method is shown.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum ViewKind {
    /// One partial view from the virtual depth camera (one trial per view).
    Partial,
    /// The whole labelled surface cloud (one trial per object).
    Whole,
}

impl ViewKind {
    pub fn name(self) -> &'static str {
        match self {
            ViewKind::Partial => "partial",
            ViewKind::Whole => "whole",
        }
    }
}

/// The clouds to evaluate on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ViewSet {
    Partial,
    Whole,
    Both,
}

impl ViewSet {
    pub fn kinds(self) -> Vec<ViewKind> {
        match self {
            ViewSet::Partial => vec![ViewKind::Partial],
            ViewSet::Whole => vec![ViewKind::Whole],
            ViewSet::Both => vec![ViewKind::Partial, ViewKind::Whole],
        }
    }
}

#[derive(Debug, Clone)]
pub struct EvalConfig {
    /// Catalog root: each annotation's `source_path` is relative to it.
    pub meshes_root: PathBuf,
    pub views: ViewSet,
    /// Simulated seconds per placement.
    pub duration_s: f64,
    pub tilt_deg: f64,
    /// End a placement after this long at rest (`None`: always the full duration).
    pub rest_hold_s: Option<f64>,
    /// Partial views per object at most (the first ones).
    pub max_views: Option<usize>,
    /// Objects at most, in shard order.
    pub limit: Option<usize>,
    /// Object ids to leave out (e.g. the training set).
    pub exclude: BTreeSet<String>,
    /// Categories (see [`category_of`]) that count as unseen.
    pub unseen_categories: BTreeSet<String>,
}

impl EvalConfig {
    pub fn new(meshes_root: impl Into<PathBuf>) -> Self {
        EvalConfig {
            meshes_root: meshes_root.into(),
            views: ViewSet::Both,
            duration_s: 60.0,
            tilt_deg: 0.0,
            rest_hold_s: Some(1.0),
            max_views: None,
            limit: None,
            exclude: BTreeSet::new(),
            unseen_categories: BTreeSet::new(),
        }
    }
}

/// One placement of one object by one method.
#[derive(Debug, Clone, PartialEq)]
pub struct TrialRecord {
    pub object_id: String,
    pub source: String,
    pub category: String,
    pub seen: bool,
    pub view: ViewKind,
    /// Index of the partial view (0 for the whole cloud).
    pub view_index: u32,
    pub method: String,
    /// `None`: the method found no plane (or could not work on this cloud): a failure.
    pub outcome: Option<TrialOutcome>,
    /// Why there is no outcome.
    pub failure: Option<String>,
}

impl TrialRecord {
    pub fn success(&self) -> bool {
        self.outcome.as_ref().is_some_and(|o| o.success)
    }
}

#[derive(Debug, Clone)]
pub struct EvalRun {
    pub methods: Vec<String>,
    pub views: Vec<ViewKind>,
    pub duration_s: f64,
    pub tilt_deg: f64,
    /// Seconds between samples of every trial's stability curve.
    pub curve_dt: f64,
    /// Sorted by object id, view, view index and method (in the order given).
    pub trials: Vec<TrialRecord>,
    pub objects: usize,
    /// Physics steps simulated, all trials together.
    pub sim_steps: u64,
    /// Thread time spent on objects (methods and physics), summed over threads.
    pub busy: Duration,
}

/// Told how far a run has got.
pub trait Progress: Sync {
    /// Trials the run will make.
    fn start(&self, _total: u64) {}
    fn advance(&self, _trials: u64) {}
}

impl Progress for () {}

fn shard_objects(data: &Path) -> Result<Vec<PathBuf>, EvalError> {
    if data.is_file() {
        return Ok(vec![data.to_path_buf()]);
    }
    if !data.is_dir() {
        return Err(EvalError::io(
            data,
            std::io::Error::new(
                std::io::ErrorKind::NotFound,
                "no such dataset file or directory",
            ),
        ));
    }
    Ok(uop_dataset::shard_paths(data)?)
}

/// A shard and the ids of the objects to evaluate in it.
type ShardWork = (PathBuf, BTreeSet<String>);

/// The objects to evaluate, in shard order: annotations only, to count trials and check every
/// mesh before any physics runs.
fn plan(
    shards: &[PathBuf],
    cfg: &EvalConfig,
    methods: usize,
) -> Result<(Vec<ShardWork>, u64), EvalError> {
    let mut out = Vec::new();
    let mut total = 0u64;
    let mut taken = 0usize;
    for path in shards {
        let anns = uop_dataset::ShardReader::open(path)?
            .read_annotations()
            .into_result()?;
        let mut ids = BTreeSet::new();
        for a in anns {
            if cfg.exclude.contains(&a.object_id) || cfg.limit.is_some_and(|l| taken >= l) {
                continue;
            }
            // Fails now, clearly, on a missing or changed mesh.
            read_checked_mesh(&cfg.meshes_root, &a)?;
            taken += 1;
            let clouds: u64 = cfg
                .views
                .kinds()
                .iter()
                .map(|k| match k {
                    ViewKind::Partial => cfg
                        .max_views
                        .map_or(a.num_views, |m| a.num_views.min(m as u32))
                        as u64,
                    ViewKind::Whole => 1,
                })
                .sum();
            total += clouds * methods as u64;
            ids.insert(a.object_id);
        }
        if !ids.is_empty() {
            out.push((path.clone(), ids));
        }
    }
    Ok((out, total))
}

struct ObjectResult {
    trials: Vec<TrialRecord>,
    steps: u64,
    busy: Duration,
}

fn evaluate_object(
    rec: &ObjectRecord,
    cfg: &EvalConfig,
    methods: &[Box<dyn PlacementMethod + Send + Sync>],
) -> Result<ObjectResult, EvalError> {
    let t0 = Instant::now();
    let ann = &rec.annotation;
    let prepared = prepare(&cfg.meshes_root, ann)?;
    let params = crate::data::params_of(ann)?;
    let mut settings = PlacementSettings::from_params(&params, cfg.duration_s, cfg.tilt_deg);
    settings.rest_hold_s = cfg.rest_hold_s;
    settings.validate().map_err(EvalError::Settings)?;
    let category = category_of(&ann.source, &ann.source_path);
    let seen = !cfg.unseen_categories.contains(&category);

    let mut clouds: Vec<(ViewKind, u32, Vec<[f32; 3]>)> = Vec::new();
    for kind in cfg.views.kinds() {
        match kind {
            ViewKind::Partial => {
                let n = cfg.max_views.unwrap_or(usize::MAX);
                for v in rec.views.iter().take(n) {
                    clouds.push((kind, v.view_index, points(&v.points)));
                }
            }
            ViewKind::Whole => clouds.push((kind, 0, points(&rec.surface.points))),
        }
    }
    let mut trials = Vec::with_capacity(clouds.len() * methods.len());
    let mut normals = Vec::new();
    let mut slots = Vec::new();
    for (kind, index, cloud) in &clouds {
        for m in methods {
            let (normal, failure) = match m.place(cloud) {
                Ok(Some(p)) => {
                    let n = DVec3::from_array(p.normal);
                    if n.is_finite() && n.length() > 0.5 {
                        (Some(n.normalize()), None)
                    } else {
                        (
                            None,
                            Some(format!("answered a non-unit normal {:?}", p.normal)),
                        )
                    }
                }
                Ok(None) => (None, Some("no plane found".to_string())),
                Err(e) => (None, Some(e.to_string())),
            };
            if let Some(n) = normal {
                slots.push(trials.len());
                normals.push(n);
            }
            trials.push(TrialRecord {
                object_id: ann.object_id.clone(),
                source: ann.source.clone(),
                category: category.clone(),
                seen,
                view: *kind,
                view_index: *index,
                method: m.name().to_string(),
                outcome: None,
                failure,
            });
        }
    }
    let outcomes = run_placements(&prepared.model, &normals, &settings);
    let steps = outcomes.iter().map(|o| o.steps as u64).sum();
    for (slot, o) in slots.into_iter().zip(outcomes) {
        trials[slot].outcome = Some(o);
    }
    Ok(ObjectResult {
        trials,
        steps,
        busy: t0.elapsed(),
    })
}

/// Evaluates every method on every object of `data` (a shard or a directory of shards). Objects
/// run in parallel on the current rayon pool; the result does not depend on the thread count.
pub fn evaluate(
    data: &Path,
    cfg: &EvalConfig,
    methods: &[Box<dyn PlacementMethod + Send + Sync>],
    progress: &dyn Progress,
) -> Result<EvalRun, EvalError> {
    if methods.is_empty() {
        return Err(EvalError::Settings("no placement methods given".into()));
    }
    let names: Vec<String> = methods.iter().map(|m| m.name().to_string()).collect();
    let unique: BTreeSet<&String> = names.iter().collect();
    if unique.len() != names.len() {
        return Err(EvalError::Settings(format!(
            "method names must be distinct: {names:?}"
        )));
    }
    let shards = shard_objects(data)?;
    let (work, total) = plan(&shards, cfg, methods.len())?;
    if work.is_empty() {
        return Err(EvalError::NoObjects(data.to_path_buf()));
    }
    progress.start(total);
    let mut trials = Vec::new();
    let mut steps = 0u64;
    let mut busy = Duration::ZERO;
    let mut objects = 0usize;
    // One shard in memory at a time; its objects in parallel.
    for (path, ids) in &work {
        let recs: Vec<ObjectRecord> = read_shard(path)?
            .into_iter()
            .filter(|r| ids.contains(r.object_id()))
            .collect();
        let results: Vec<Result<ObjectResult, EvalError>> = recs
            .par_iter()
            .map(|r| {
                let res = evaluate_object(r, cfg, methods);
                if let Ok(o) = &res {
                    progress.advance(o.trials.len() as u64);
                }
                res
            })
            .collect();
        for r in results {
            let r = r?;
            objects += 1;
            steps += r.steps;
            busy += r.busy;
            trials.extend(r.trials);
        }
    }
    let order = |m: &str| names.iter().position(|n| n == m).unwrap_or(usize::MAX);
    trials.sort_by(|a, b| {
        a.object_id
            .cmp(&b.object_id)
            .then(a.view.cmp(&b.view))
            .then(a.view_index.cmp(&b.view_index))
            .then(order(&a.method).cmp(&order(&b.method)))
    });
    let curve_dt =
        PlacementSettings::from_params(&uop_labeler::Params::default(), 1.0, 0.0).curve_dt;
    Ok(EvalRun {
        methods: names,
        views: cfg.views.kinds(),
        duration_s: cfg.duration_s,
        tilt_deg: cfg.tilt_deg,
        curve_dt,
        trials,
        objects,
        sim_steps: steps,
        busy,
    })
}
