//! An evaluation run: every object, every cloud, every method, one placement trial each.

use crate::category::Categories;
use crate::data::{params_of, points, prepare, read_checked_mesh, read_shard};
use crate::methods::PlacementMethod;
use crate::protocol::{MethodProtocol, Protocol};
use crate::trial::{run_placement, InvalidSetting, Physics, PlacementSettings, TrialOutcome};
use crate::EvalError;
use glam::DVec3;
use rayon::prelude::*;
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};
use uop_dataset::ObjectRecord;
use uop_labeler::Params;

/// Which cloud a method is shown.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum ViewKind {
    /// One partial view from the virtual depth camera (one trial per view).
    Partial,
    /// The whole labelled surface cloud (one trial per object).
    Whole,
}

impl ViewKind {
    /// The kind's name in tables, plots and `trials.csv`.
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
    /// The partial views only.
    Partial,
    /// The whole surface clouds only.
    Whole,
    /// Partial views and whole clouds.
    Both,
}

impl ViewSet {
    /// The kinds of cloud in the set, partial first.
    pub fn kinds(self) -> Vec<ViewKind> {
        match self {
            ViewSet::Partial => vec![ViewKind::Partial],
            ViewSet::Whole => vec![ViewKind::Whole],
            ViewSet::Both => vec![ViewKind::Partial, ViewKind::Whole],
        }
    }
}

/// What to evaluate and how each placement runs.
#[derive(Debug, Clone)]
pub struct EvalConfig {
    /// Catalog root: each annotation's `source_path` is relative to it.
    pub meshes_root: PathBuf,
    /// The clouds the methods are shown.
    pub views: ViewSet,
    /// Simulated seconds per placement.
    pub duration_s: f64,
    /// Table tilt, degrees.
    pub tilt_deg: f64,
    /// End a placement after this long at rest (`None`: always the full duration).
    pub rest_hold_s: Option<f64>,
    /// Partial views per object at most (the first ones).
    pub max_views: Option<usize>,
    /// Objects at most, in shard order.
    pub limit: Option<usize>,
    /// Object ids to leave out (e.g. the training set).
    pub exclude: BTreeSet<String>,
    /// Categories (see [`crate::category`]) that count as unseen.
    pub unseen_categories: BTreeSet<String>,
}

impl EvalConfig {
    /// The defaults (both cloud kinds, a minute per placement, level table, early stop after
    /// 1 s at rest, every object and view) for meshes under `meshes_root`.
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

impl EvalConfig {
    /// The placement settings of an object labelled with `params`: the labeler's physics and
    /// this configuration's duration, tilt and early stop.
    pub fn placement_settings(&self, params: &Params) -> Result<PlacementSettings, EvalError> {
        let mut s = PlacementSettings::from_params(params, self.duration_s, self.tilt_deg);
        s.rest_hold_s = self.rest_hold_s;
        s.validate()?;
        Ok(s)
    }
}

/// One placement of one object by one method.
#[derive(Debug, Clone, PartialEq)]
pub struct TrialRecord {
    /// The object's id in the dataset.
    pub object_id: String,
    /// Its source collection.
    pub source: String,
    /// Its category (see [`crate::category`]).
    pub category: String,
    /// Whether its category counts as seen in training.
    pub seen: bool,
    /// The kind of cloud the method was shown.
    pub view: ViewKind,
    /// Index of the partial view (0 for the whole cloud).
    pub view_index: u32,
    /// The method's name.
    pub method: String,
    /// `None`: the method found no plane (or could not work on this cloud): a failure.
    pub outcome: Option<TrialOutcome>,
    /// Why there is no outcome.
    pub failure: Option<String>,
}

impl TrialRecord {
    /// Whether the object was placed and stayed put (no plane is a failure).
    pub fn success(&self) -> bool {
        self.outcome.as_ref().is_some_and(|o| o.success)
    }
}

/// The result of [`evaluate`].
#[derive(Debug, Clone)]
pub struct EvalRun {
    /// The methods, in the order given.
    pub methods: Vec<String>,
    /// The kinds of cloud evaluated.
    pub views: Vec<ViewKind>,
    /// Every setting that fixes the numbers (duration, tilt, early stop, physics, methods).
    pub protocol: Protocol,
    /// Sorted by object id, view, view index and method (in the order given).
    pub trials: Vec<TrialRecord>,
    /// Objects evaluated.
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
    /// `trials` more trials are done.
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

/// A shard and the objects to evaluate in it, each with its category.
type ShardWork = (PathBuf, BTreeMap<String, String>);

/// The objects to evaluate, in shard order, with their categories: annotations only, to count
/// trials and check every mesh before any physics runs.
fn plan(
    shards: &[PathBuf],
    cfg: &EvalConfig,
    methods: usize,
) -> Result<(Vec<ShardWork>, u64), EvalError> {
    let mut out = Vec::new();
    let mut total = 0u64;
    let mut taken = 0usize;
    let mut categories = Categories::new(&cfg.meshes_root);
    for path in shards {
        let anns = uop_dataset::ShardReader::open(path)?
            .read_annotations()
            .into_result()?;
        let mut ids = BTreeMap::new();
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
            let category = categories.of(&a)?;
            ids.insert(a.object_id, category);
        }
        if !ids.is_empty() {
            out.push((path.clone(), ids));
        }
    }
    Ok((out, total))
}

struct ObjectResult {
    trials: Vec<TrialRecord>,
    physics: Physics,
    steps: u64,
    busy: Duration,
}

/// Why a method gave no normal to put a cloud down on; recorded as the trial's failure.
#[derive(Debug, thiserror::Error)]
enum NoAnswer {
    #[error("answered a non-unit normal {0:?}")]
    NonUnitNormal([f64; 3]),
    #[error("no plane found")]
    NoPlane,
    #[error("{0}")]
    Failed(String),
}

/// A method's answer for one cloud: the normal to put down, or why there is none.
fn answer(m: &(dyn PlacementMethod + Send + Sync), cloud: &[[f32; 3]]) -> Result<DVec3, NoAnswer> {
    match m.place(cloud) {
        Ok(Some(p)) => {
            let n = DVec3::from_array(p.normal);
            if n.is_finite() && n.length() > 0.5 {
                Ok(n.normalize())
            } else {
                Err(NoAnswer::NonUnitNormal(p.normal))
            }
        }
        Ok(None) => Err(NoAnswer::NoPlane),
        Err(e) => Err(NoAnswer::Failed(e.to_string())),
    }
}

/// Every trial of one object. Each (cloud, method) answer and each placement is its own task
/// on the rayon pool, and each placement its own physics world, so a trial's outcome does not
/// depend on the other trials, their number or their order.
fn evaluate_object(
    rec: &ObjectRecord,
    category: &str,
    cfg: &EvalConfig,
    methods: &[Box<dyn PlacementMethod + Send + Sync>],
    progress: &dyn Progress,
) -> Result<ObjectResult, EvalError> {
    let t0 = Instant::now();
    let ann = &rec.annotation;
    let prepared = prepare(&cfg.meshes_root, ann)?;
    let settings = cfg.placement_settings(&params_of(ann)?)?;
    let seen = !cfg.unseen_categories.contains(category);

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
    let mut busy = t0.elapsed();
    let cells: Vec<(usize, usize)> = (0..clouds.len())
        .flat_map(|c| (0..methods.len()).map(move |m| (c, m)))
        .collect();
    let results: Vec<(Result<TrialOutcome, NoAnswer>, Duration)> = cells
        .par_iter()
        .map(|&(c, m)| {
            let t = Instant::now();
            let r = answer(methods[m].as_ref(), &clouds[c].2)
                .map(|normal| run_placement(&prepared.model, normal, &settings));
            progress.advance(1);
            (r, t.elapsed())
        })
        .collect();
    let mut trials = Vec::with_capacity(results.len());
    let mut steps = 0u64;
    for (&(c, m), (r, t)) in cells.iter().zip(results) {
        busy += t;
        let (kind, index, _) = &clouds[c];
        let (outcome, failure) = match r {
            Ok(o) => {
                steps += o.steps as u64;
                (Some(o), None)
            }
            Err(why) => (None, Some(why.to_string())),
        };
        trials.push(TrialRecord {
            object_id: ann.object_id.clone(),
            source: ann.source.clone(),
            category: category.to_string(),
            seen,
            view: *kind,
            view_index: *index,
            method: methods[m].name().to_string(),
            outcome,
            failure,
        });
    }
    Ok(ObjectResult {
        trials,
        physics: settings.physics,
        steps,
        busy,
    })
}

/// Evaluates every method on every object of `data` (a shard or a directory of shards). Objects,
/// answers and placements run in parallel on the current rayon pool; every placement is
/// simulated in a world of its own, so each trial's result depends only on its mesh, cloud,
/// method, the method's seed and the physics settings: not on the thread count, nor on which
/// other methods, views or objects are evaluated beside it.
pub fn evaluate(
    data: &Path,
    cfg: &EvalConfig,
    methods: &[Box<dyn PlacementMethod + Send + Sync>],
    progress: &dyn Progress,
) -> Result<EvalRun, EvalError> {
    if methods.is_empty() {
        return Err(InvalidSetting::NoMethods.into());
    }
    let names: Vec<String> = methods.iter().map(|m| m.name().to_string()).collect();
    let unique: BTreeSet<&String> = names.iter().collect();
    if unique.len() != names.len() {
        return Err(InvalidSetting::DuplicateMethods(names).into());
    }
    let shards = shard_objects(data)?;
    let (work, total) = plan(&shards, cfg, methods.len())?;
    if work.is_empty() {
        return Err(EvalError::NoObjects(data.to_path_buf()));
    }
    let base = cfg.placement_settings(&Params::default())?;
    let mut protocol = Protocol::new(
        &base,
        methods
            .iter()
            .map(|m| MethodProtocol {
                name: m.name().to_string(),
                settings: m.protocol(),
            })
            .collect(),
    );
    progress.start(total);
    let mut trials = Vec::new();
    let mut steps = 0u64;
    let mut busy = Duration::ZERO;
    let mut objects = 0usize;
    // One shard in memory at a time; its objects in parallel.
    for (path, ids) in &work {
        let recs: Vec<ObjectRecord> = read_shard(path)?
            .into_iter()
            .filter(|r| ids.contains_key(r.object_id()))
            .collect();
        let results: Vec<Result<ObjectResult, EvalError>> = recs
            .par_iter()
            .map(|r| {
                let category = ids.get(r.object_id()).map_or("", String::as_str);
                evaluate_object(r, category, cfg, methods, progress)
            })
            .collect();
        for r in results {
            let r = r?;
            objects += 1;
            steps += r.steps;
            busy += r.busy;
            protocol.count_physics(r.physics);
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
    Ok(EvalRun {
        methods: names,
        views: cfg.views.kinds(),
        protocol,
        trials,
        objects,
        sim_steps: steps,
        busy,
    })
}
