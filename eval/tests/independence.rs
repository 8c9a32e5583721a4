//! Every placement trial is independent of the others: a method's trials are the same alone and
//! beside other methods, on fewer views or objects, and a trial run by hand equals the same
//! trial inside a full evaluation.

mod common;

use glam::DVec3;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use uop_eval::data::{params_of, points, prepare};
use uop_eval::report::write_trials_csv;
use uop_eval::{
    evaluate, run_placement, Bbf, Chsa, EvalConfig, EvalRun, PlacementMethod, Rpf, ViewKind,
    ViewSet,
};

type Method = Box<dyn PlacementMethod + Send + Sync>;

/// The labelled dataset, made once for all tests of this file: (meshes root, dataset dir).
fn data() -> &'static (PathBuf, PathBuf) {
    static DATA: OnceLock<(tempfile::TempDir, (PathBuf, PathBuf))> = OnceLock::new();
    let (_, paths) = DATA.get_or_init(|| {
        let tmp = tempfile::tempdir().unwrap();
        let paths = common::dataset(tmp.path());
        (tmp, paths)
    });
    paths
}

fn method(name: &str) -> Method {
    match name {
        "chsa" => Box::new(Chsa),
        "bbf" => Box::new(Bbf),
        "rpf" => Box::new(Rpf::with_seed(7)),
        _ => unreachable!("{name}"),
    }
}

fn config(meshes: &Path, views: ViewSet) -> EvalConfig {
    let mut c = EvalConfig::new(meshes);
    // Long enough that rocking placements take hundreds of steps, where rounding differences
    // between worlds would show.
    c.duration_s = 3.0;
    c.views = views;
    c
}

fn run(names: &[&str], cfg: &EvalConfig, threads: usize) -> EvalRun {
    let methods: Vec<Method> = names.iter().map(|n| method(n)).collect();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    pool.install(|| evaluate(&data().1, cfg, &methods, &()))
        .unwrap()
}

/// The rows of `trials.csv` (without the header) whose method column is `method`.
fn csv_rows(run: &EvalRun, method: &str) -> Vec<String> {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("trials.csv");
    write_trials_csv(&path, run).unwrap();
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = header.iter().position(|h| *h == "method").unwrap();
    // The columns before `method` (ids, source, category, view) hold no commas.
    lines
        .filter(|l| l.split(',').nth(col) == Some(method))
        .map(str::to_string)
        .collect()
}

#[test]
fn a_methods_trials_are_byte_identical_alone_and_beside_other_methods() {
    let (meshes, _) = data();
    let cfg = config(meshes, ViewSet::Both);
    let all = ["chsa", "bbf", "rpf"];
    let together = run(&all, &cfg, 2);
    assert_eq!(together.trials.len(), 3 * 3 * all.len());
    // The trials rock for a while before they rest: otherwise the comparison would be easy.
    assert!(
        together
            .trials
            .iter()
            .filter_map(|t| t.outcome.as_ref())
            .any(|o| o.steps > 400),
        "no placement moved for long"
    );
    for m in all {
        let alone = run(&[m], &cfg, 1);
        let rows = csv_rows(&alone, m);
        assert_eq!(rows.len(), 3 * 3, "{m}");
        assert_eq!(
            rows,
            csv_rows(&together, m),
            "{m}: alone vs beside the others"
        );
    }
    // In the other order, the rows of each method are still the same.
    let reversed = run(&["rpf", "bbf", "chsa"], &cfg, 2);
    for m in all {
        assert_eq!(csv_rows(&reversed, m), csv_rows(&together, m), "{m}");
    }
}

#[test]
fn a_trial_does_not_depend_on_the_other_views_and_objects() {
    let (meshes, _) = data();
    let full = run(&["chsa", "rpf"], &config(meshes, ViewSet::Both), 2);
    // Partial views only, at most one per object, and the first object left out.
    let mut cfg = config(meshes, ViewSet::Partial);
    cfg.max_views = Some(1);
    let first = full.trials[0].object_id.clone();
    cfg.exclude.insert(first.clone());
    let part = run(&["rpf"], &cfg, 1);
    assert_eq!(part.trials.len(), 2);
    for t in &part.trials {
        assert_ne!(t.object_id, first);
        let same = full
            .trials
            .iter()
            .find(|f| {
                f.object_id == t.object_id
                    && f.view == t.view
                    && f.view_index == t.view_index
                    && f.method == t.method
            })
            .expect("the trial is in the full run");
        assert_eq!(t, same);
    }
}

#[test]
fn a_trial_alone_equals_the_same_trial_inside_a_full_evaluation() {
    let (meshes, data_dir) = data();
    let cfg = config(meshes, ViewSet::Both);
    let names = ["chsa", "bbf", "rpf"];
    let full = run(&names, &cfg, 2);
    let records = uop_dataset::ShardReader::open(data_dir.join("shard-00000.mcap"))
        .unwrap()
        .read_objects()
        .into_result()
        .unwrap();
    let mut placed = 0;
    for t in &full.trials {
        let rec = records
            .iter()
            .find(|r| r.annotation.object_id == t.object_id)
            .unwrap();
        let cloud = match t.view {
            ViewKind::Partial => points(
                &rec.views
                    .iter()
                    .find(|v| v.view_index == t.view_index)
                    .unwrap()
                    .points,
            ),
            ViewKind::Whole => points(&rec.surface.points),
        };
        let Some(answer) = method(&t.method).place(&cloud).unwrap() else {
            assert!(t.outcome.is_none());
            continue;
        };
        let model = prepare(meshes, &rec.annotation).unwrap().model;
        let settings = cfg
            .placement_settings(&params_of(&rec.annotation).unwrap())
            .unwrap();
        let alone = run_placement(
            &model,
            DVec3::from_array(answer.normal).normalize(),
            &settings,
        );
        assert_eq!(
            t.outcome.as_ref(),
            Some(&alone),
            "{} {:?} {} {}",
            t.object_id,
            t.view,
            t.view_index,
            t.method
        );
        placed += 1;
    }
    assert!(placed >= 20, "only {placed} trials were placed");
}
