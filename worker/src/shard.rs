//! From meshes to a shard file: label a shard's objects and write them, with the shard's
//! metadata, as one MCAP shard. The one path the farm worker and `uop label --out FILE.mcap`
//! both take, so a shard's bytes depend only on its objects, parameters and seed.

use rayon::prelude::*;
use std::panic::AssertUnwindSafe;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;
use thiserror::Error;
use uop_dataset::{ObjectRecord, ShardProvenance, ShardSummary, ShardWriter};
use uop_labeler::{label_bytes, label_file, LabelError, MeshError, Params};
use uop_proto::farm::v1::{FailureKind, ObjectFailure};
use uop_proto::rpc::{cap, MAX_REASON_BYTES};

/// Why a shard could not be written: never the fault of its objects' bytes.
#[derive(Debug, Error)]
pub enum ShardError {
    /// Writing the shard file failed (full disk, file size limit, I/O).
    #[error(transparent)]
    Write(#[from] uop_dataset::DatasetError),
    /// The labeller panicked on an object: caught, and the shard abandoned rather than the
    /// worker. The object is a crash suspect (the farm tells the coordinator so).
    #[error("the labeller panicked on {rel_path}: {message}")]
    Panic {
        /// The object's id.
        object_id: String,
        /// The object's catalog path.
        rel_path: String,
        /// The panic's message.
        message: String,
    },
}

/// Where an object's mesh comes from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum MeshSource {
    /// Bytes already in memory (fetched from the coordinator, or read by the caller); labelling
    /// errors name the object's catalog path.
    Bytes(Vec<u8>),
    /// A file, read when the object's turn comes (so only a batch of meshes is in memory at
    /// once); errors name the file as given.
    File(PathBuf),
    /// The mesh could not be had: the object fails with this kind and reason.
    Unavailable {
        /// Why, in a word.
        kind: FailureKind,
        /// Why, naming the object's catalog path.
        reason: String,
    },
}

/// One catalog object to label.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Input {
    /// The object's id in the catalog (and in the shard).
    pub object_id: String,
    /// Its catalog path, `/`-separated: the mesh name the annotation records, so the records do
    /// not depend on where a machine keeps its files.
    pub rel_path: String,
    /// The source data set it belongs to.
    pub source: String,
    /// Its mesh.
    pub mesh: MeshSource,
    /// Label it with no other object in flight (a crash suspect): should it crash the process,
    /// the journal then names it alone.
    pub alone: bool,
}

/// A written shard and the objects that are not in it.
#[derive(Debug, Clone, PartialEq)]
pub struct Labelled {
    /// Where the finished shard file is.
    pub path: PathBuf,
    /// The shard as its writer summarised it: what the completion reports.
    pub summary: ShardSummary,
    /// Objects that could not be labelled, in input order.
    pub failures: Vec<ObjectFailure>,
}

/// The metadata of shard `index` labelled with these parameters (as JSON, their hash, seed),
/// stamped with this labeler's version.
pub fn shard_provenance(
    index: u64,
    params_json: &str,
    params_sha256: &str,
    seed: u64,
) -> ShardProvenance {
    ShardProvenance {
        shard_index: index,
        generator_version: uop_labeler::encode::GENERATOR_VERSION.to_string(),
        params_json: params_json.to_string(),
        params_sha256: params_sha256.to_string(),
        seed,
    }
}

/// Objects labelled in parallel before their records are written: enough to keep every thread
/// busy, few enough that a long input list is never held in memory whole.
fn batch_len(pool: &rayon::ThreadPool) -> usize {
    (2 * pool.current_num_threads()).max(16)
}

/// Labels one object within `budget`; the mesh is named by its catalog path in the record.
fn label_one(
    inp: &Input,
    params: &Params,
    budget: Option<Duration>,
) -> Result<ObjectRecord, ObjectFailure> {
    let fail = |kind: FailureKind, reason: &str| ObjectFailure {
        object_id: inp.object_id.clone(),
        rel_path: inp.rel_path.clone(),
        reason: cap(reason, MAX_REASON_BYTES),
        kind: kind.into(),
    };
    // What cannot be had is never labelled (nor crashes the labeller).
    if let MeshSource::Unavailable { kind, reason } = &inp.mesh {
        return Err(fail(*kind, reason));
    }
    #[cfg(feature = "failpoints")]
    crash_point(&inp.rel_path);
    let within = |f: &dyn Fn() -> Result<uop_labeler::Annotation, LabelError>| {
        uop_labeler::budget::with_budget(budget, f)
    };
    let labelled = match &inp.mesh {
        MeshSource::Bytes(bytes) => within(&|| label_bytes(&inp.rel_path, bytes, params)),
        MeshSource::File(path) => within(&|| label_file(path, params)),
        MeshSource::Unavailable { kind, reason } => return Err(fail(*kind, reason)),
    };
    let mut ann = labelled.map_err(|e| {
        let k = match &e {
            LabelError::Timeout { .. } => FailureKind::Timeout,
            LabelError::Mesh(MeshError::Io { .. }) => FailureKind::Unreadable,
            _ => FailureKind::Mesh,
        };
        fail(k, &e.to_string())
    })?;
    ann.mesh = inp.rel_path.clone();
    Ok(uop_labeler::encode::to_records(
        &ann,
        &inp.object_id,
        &inp.source,
    ))
}

/// The next batch: up to `n` inputs, stopping before one to be labelled alone, which makes a
/// batch by itself.
fn next_batch<I: Iterator<Item = Input>>(
    inputs: &mut std::iter::Peekable<I>,
    n: usize,
) -> Vec<Input> {
    let mut batch = Vec::new();
    while batch.len() < n {
        match inputs.peek() {
            None => break,
            Some(i) if i.alone && !batch.is_empty() => break,
            Some(_) => {}
        }
        let Some(i) = inputs.next() else { break };
        let alone = i.alone;
        batch.push(i);
        if alone {
            break;
        }
    }
    batch
}

/// Fault injection for the crash tests (feature `failpoints`, which release builds leave out):
/// with `FAILPOINTS='label-object:<rel_path>=panic'` the labeller panics on that object, and with
/// `...=return(abort)` the process aborts, as an out-of-memory kill or a native crash would end it.
#[cfg(feature = "failpoints")]
fn crash_point(rel_path: &str) {
    fail::fail_point!(&format!("label-object:{rel_path}"), |how: Option<
        String,
    >| {
        if how.as_deref() == Some("abort") {
            std::process::abort();
        }
    });
}

/// The message a caught panic carries.
fn panic_message(p: &(dyn std::any::Any + Send)) -> String {
    p.downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| p.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "(no message)".into())
}

/// Labels `inputs` on the pool's threads and writes their records, in input order, into
/// `writer` (made with [`ShardWriter::create`] and [`shard_provenance`]), then finishes the shard.
/// Inputs are taken a batch at a time, so an input stream that fetches meshes as it goes holds
/// only a batch of them in memory; an input marked [`Input::alone`] is a batch of its own. Each
/// object may take `budget` (else it fails as "timeout"). From the labelling threads,
/// `on_begin` hears of every object (by id) as its labelling begins and `on_object` once it is
/// labelled (with its failure, if any): the worker journals both, so that a process that dies
/// leaves the objects it was labelling behind.
///
/// Returns `Ok(None)`, leaving no file behind, when `cancel` is set before the end; an object
/// that cannot be labelled is a failure of that object, not of the shard. A panic in the
/// labeller is caught and abandons the shard ([`ShardError::Panic`]).
#[allow(clippy::too_many_arguments)]
pub fn label_shard(
    inputs: impl IntoIterator<Item = Input>,
    params: &Params,
    mut writer: ShardWriter,
    pool: &rayon::ThreadPool,
    cancel: &AtomicBool,
    budget: Option<Duration>,
    on_begin: impl Fn(&str) + Sync,
    on_object: impl Fn(&str, Option<&ObjectFailure>) + Sync,
) -> Result<Option<Labelled>, ShardError> {
    let mut failures = Vec::new();
    let mut inputs = inputs.into_iter().peekable();
    let n = batch_len(pool);
    loop {
        let batch = next_batch(&mut inputs, n);
        if batch.is_empty() {
            break;
        }
        type Outcome = Result<Result<ObjectRecord, ObjectFailure>, ShardError>;
        let results: Vec<Option<Outcome>> = pool.install(|| {
            batch
                .par_iter()
                .map(|inp| {
                    if cancel.load(Ordering::Relaxed) {
                        return None;
                    }
                    on_begin(&inp.object_id);
                    let r = std::panic::catch_unwind(AssertUnwindSafe(|| {
                        label_one(inp, params, budget)
                    }))
                    .map_err(|p| ShardError::Panic {
                        object_id: inp.object_id.clone(),
                        rel_path: inp.rel_path.clone(),
                        message: cap(&panic_message(p.as_ref()), MAX_REASON_BYTES),
                    });
                    if let Ok(r) = &r {
                        on_object(&inp.object_id, r.as_ref().err());
                    }
                    Some(r)
                })
                .collect()
        });
        for r in results {
            // Dropping the writer removes its temporary file.
            let Some(r) = r else { return Ok(None) };
            match r? {
                Ok(record) => writer.write(&record)?,
                Err(f) => failures.push(f),
            }
        }
    }
    if cancel.load(Ordering::Relaxed) {
        return Ok(None);
    }
    let path = writer.path().to_path_buf();
    Ok(Some(Labelled {
        path,
        summary: writer.finish()?,
        failures,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;
    use uop_labeler::params::OrientationSampling;

    fn quick() -> Params {
        let mut p = Params {
            orientation_sampling: OrientationSampling::Sphere,
            drops: 8,
            surface_points: 300,
            ..Params::default()
        };
        p.views.views = 1;
        p.views.points = 64;
        p
    }

    const CUBE: &str = "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 0 0 1\nv 1 0 1\nv 1 1 1\nv 0 1 1\n\
        f 1 3 2\nf 1 4 3\nf 5 6 7\nf 5 7 8\nf 1 2 6\nf 1 6 5\nf 2 3 7\nf 2 7 6\nf 3 4 8\n\
        f 3 8 7\nf 4 1 5\nf 4 5 8\n";

    fn input(id: &str, mesh: MeshSource) -> Input {
        Input {
            object_id: id.into(),
            rel_path: format!("set/{id}.obj"),
            source: "set".into(),
            mesh,
            alone: false,
        }
    }

    #[test]
    fn files_and_bytes_give_the_same_shard_and_failures_stay_out() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("local-name.obj");
        std::fs::write(&file, CUBE).unwrap();
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(2)
            .build()
            .unwrap();
        let params = quick();
        let json = serde_json::to_string(&params).unwrap();
        let write = |name: &str, cube: MeshSource| {
            let inputs = [
                input("a", cube),
                input(
                    "b",
                    MeshSource::Unavailable {
                        kind: FailureKind::Missing,
                        reason: "gone".into(),
                    },
                ),
                input("c", MeshSource::Bytes(b"not a mesh".to_vec())),
            ];
            let seen = std::sync::atomic::AtomicUsize::new(0);
            let meta = shard_provenance(3, &json, &params.hash_hex(), params.seed);
            let writer = ShardWriter::create(dir.path(), name, meta).unwrap();
            let out = label_shard(
                inputs,
                &params,
                writer,
                &pool,
                &AtomicBool::new(false),
                None,
                |_| {},
                |_, _| {
                    seen.fetch_add(1, Ordering::Relaxed);
                },
            )
            .unwrap()
            .unwrap();
            assert_eq!(seen.into_inner(), 3);
            out
        };
        let from_file = write("f.mcap", MeshSource::File(file.clone()));
        let from_bytes = write("b.mcap", MeshSource::Bytes(CUBE.as_bytes().to_vec()));
        assert_eq!(from_file.summary.objects, 1);
        assert_eq!(from_file.summary.sha256, from_bytes.summary.sha256);
        assert_eq!(from_file.failures, from_bytes.failures);
        let ids: Vec<_> = from_file.failures.iter().map(|f| &f.object_id).collect();
        assert_eq!(ids, ["b", "c"]);
        assert_eq!(from_file.failures[0].reason, "gone");
        assert_eq!(from_file.failures[0].kind(), FailureKind::Missing);
        assert_eq!(from_file.failures[1].kind(), FailureKind::Mesh);
        assert!(
            from_file.failures[1].reason.contains("set/c.obj"),
            "{:?}",
            from_file.failures[1]
        );
        let rec = uop_dataset::ShardReader::open(&from_file.path)
            .unwrap()
            .get("a")
            .unwrap();
        assert_eq!(rec.annotation.source_path, "set/a.obj");
        assert_eq!(
            uop_dataset::ShardReader::open(&from_file.path)
                .unwrap()
                .metadata()
                .unwrap()
                .shard_index,
            3
        );
    }

    /// One cube labelled alone into a shard in `dir`, cancelled or not, within `budget`.
    fn one_cube(
        dir: &std::path::Path,
        cancelled: bool,
        budget: Option<Duration>,
    ) -> Option<Labelled> {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        let writer = ShardWriter::create(dir, "x.mcap", shard_provenance(0, "{}", "h", 0)).unwrap();
        label_shard(
            [input("a", MeshSource::Bytes(CUBE.as_bytes().to_vec()))],
            &quick(),
            writer,
            &pool,
            &AtomicBool::new(cancelled),
            budget,
            |_| {},
            |_, _| {},
        )
        .unwrap()
    }

    #[test]
    fn cancelled_shard_leaves_nothing() {
        let dir = tempfile::tempdir().unwrap();
        assert!(one_cube(dir.path(), true, None).is_none());
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
    }

    #[test]
    fn an_object_over_its_time_budget_fails_as_timeout() {
        let dir = tempfile::tempdir().unwrap();
        let out = one_cube(dir.path(), false, Some(Duration::ZERO)).unwrap();
        assert_eq!(out.summary.objects, 0);
        assert_eq!(out.failures.len(), 1);
        assert_eq!(
            out.failures[0].kind(),
            FailureKind::Timeout,
            "{:?}",
            out.failures
        );
        assert!(
            out.failures[0].reason.contains("timeout"),
            "{:?}",
            out.failures
        );
        // The same cube with a budget it can meet is labelled.
        let dir = tempfile::tempdir().unwrap();
        let out = one_cube(dir.path(), false, Some(Duration::from_secs(600))).unwrap();
        assert_eq!((out.summary.objects, out.failures.len()), (1, 0));
    }

    #[test]
    fn an_object_to_label_alone_is_a_batch_of_its_own_and_changes_no_byte() {
        let ids = ["a", "b", "c", "d", "e"];
        let inputs = |alone: &[&str]| {
            ids.iter()
                .map(|id| Input {
                    alone: alone.contains(id),
                    ..input(id, MeshSource::Bytes(CUBE.as_bytes().to_vec()))
                })
                .collect::<Vec<_>>()
        };
        let batches = |alone: &[&str]| {
            let mut it = inputs(alone).into_iter().peekable();
            std::iter::from_fn(|| Some(next_batch(&mut it, 16)).filter(|b| !b.is_empty()))
                .map(|b| b.iter().map(|i| i.object_id.clone()).collect::<String>())
                .collect::<Vec<_>>()
        };
        assert_eq!(batches(&[]), ["abcde"]);
        assert_eq!(batches(&["c"]), ["ab", "c", "de"]);
        assert_eq!(batches(&["a", "e"]), ["a", "bcd", "e"]);

        // Nothing else is in flight while an alone object is labelled, and the shard is the
        // same bytes as one labelled in full batches.
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(2)
            .build()
            .unwrap();
        let dir = tempfile::tempdir().unwrap();
        let params = quick();
        let in_flight = std::sync::Mutex::new(Vec::<String>::new());
        let alone_with = std::sync::Mutex::new(Vec::new());
        let label = |name: &str, alone: &[&str]| {
            let writer =
                ShardWriter::create(dir.path(), name, shard_provenance(0, "{}", "h", 0)).unwrap();
            label_shard(
                inputs(alone),
                &params,
                writer,
                &pool,
                &AtomicBool::new(false),
                None,
                |id| {
                    let mut f = in_flight.lock().unwrap();
                    f.push(id.to_string());
                    if alone.contains(&id) || f.iter().any(|o| alone.contains(&o.as_str())) {
                        alone_with.lock().unwrap().push(f.clone());
                    }
                },
                |id, _| in_flight.lock().unwrap().retain(|o| o != id),
            )
            .unwrap()
            .unwrap()
        };
        let whole = label("whole.mcap", &[]);
        let split = label("split.mcap", &["c"]);
        assert_eq!(whole.summary.sha256, split.summary.sha256);
        assert_eq!(split.summary.objects, 5);
        assert_eq!(alone_with.into_inner().unwrap(), [vec!["c".to_string()]]);
    }
}
