//! The worker's life: connect (with backoff), register, lease, label, commit, repeat.

use crate::error::WorkerError;
use crate::journal::Slot;
use crate::lease::LeaseClock;
use crate::output::{Claim, Output, OutputError};
use crate::shard::{label_shard, shard_provenance, Input, MeshSource};
use crate::store_read::{self, Read};
use crate::transport::{client, with_retry, Client, Link, STREAM_STALL};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::sync::watch;
use tonic::transport::ClientTlsConfig;
use tonic::Code;
use uop_proto::farm::v1 as pb;
use uop_proto::farm::v1::FailureKind;
use uop_proto::rpc::{cap, error_chain, status_chain, Refusal, MAX_REASON_BYTES};

/// Shards in a row this worker may give back by faults of its own before it stops: a worker
/// that cannot write, publish or label anything is better gone, with its reason, than cycling.
pub const MAX_FAULTS_IN_A_ROW: u32 = 5;

/// How a worker reaches its coordinator and works.
#[derive(Debug, Clone)]
pub struct WorkerConfig {
    /// The coordinator URL (`http://` or `https://`).
    pub coordinator: String,
    /// The shared token, if the coordinator requires one.
    pub token: Option<String>,
    /// Name shown in the coordinator's status.
    pub name: String,
    /// Labelling threads.
    pub threads: usize,
    /// Where shards are assembled before they are published.
    pub scratch: PathBuf,
    /// Give up when the coordinator has been unreachable this long.
    pub retry_for: Duration,
    /// Read meshes from here instead of fetching them from the coordinator.
    pub mesh_root: Option<PathBuf>,
    /// Where this machine mounts the job's directory output, when not at the path the
    /// coordinator names: shards are published here and reported at the coordinator's path.
    pub out_root: Option<PathBuf>,
    /// TLS settings for an `https://` coordinator (trusted CA, client certificate, name).
    pub tls: Option<ClientTlsConfig>,
}

/// What ended a worker's run.
#[derive(Debug, PartialEq, Eq)]
pub enum Exit {
    /// The coordinator says every shard is done.
    Finished,
    /// A shutdown was requested; the current lease was released.
    Stopped,
}

impl WorkerConfig {
    fn link(&self) -> Link {
        Link {
            url: self.coordinator.clone(),
            token: self.token.clone(),
            tls: self.tls.clone(),
            retry_for: self.retry_for,
        }
    }
}

/// Registers with the coordinator and works on leased shards until the run is finished or
/// `shutdown` turns true (the current lease is then released).
pub async fn run(
    cfg: WorkerConfig,
    mut shutdown: watch::Receiver<bool>,
) -> Result<Exit, WorkerError> {
    let link = cfg.link();
    let mut c = client(&link)?;
    if let Some(root) = &cfg.mesh_root {
        check_mesh_root(root)?;
    }
    // With a file size limit (`ulimit -f`) a write past it raises SIGXFSZ, whose default action
    // kills the process (and its lease would expire as a failed attempt). Handled, the write
    // fails with EFBIG instead: a fault of this worker, reported as one.
    #[cfg(unix)]
    let _xfsz =
        tokio::signal::unix::signal(tokio::signal::unix::SignalKind::from_raw(libc::SIGXFSZ));
    #[cfg(feature = "failpoints")]
    std::mem::forget(fail::FailScenario::setup());
    // The slot is this process's part of the scratch directory (a scratch this worker cannot
    // write to is a misconfiguration, said now rather than as a fault on every shard). A
    // process that died in it left what it was labelling: reported at registration.
    let (slot, crashed) = Slot::claim(&cfg.scratch)?;
    let slot = Arc::new(slot);
    if let Some(r) = &crashed {
        tracing::warn!(
            dead_worker = %r.worker_id,
            shard = r.shard,
            attempt = r.attempt,
            objects = ?r.object_ids,
            "the previous worker in {} died while labelling: reporting it",
            slot.dir().display()
        );
    }
    let reg = with_retry(&link, "register", || {
        let mut c = c.clone();
        let req = pb::RegisterRequest {
            name: cfg.name.clone(),
            threads: cfg.threads as u32,
            version: env!("CARGO_PKG_VERSION").to_string(),
            crashes: crashed.iter().cloned().collect(),
        };
        async move { c.register(req).await.map(|r| r.into_inner()) }
    })
    .await?;
    slot.clear();
    let job = reg
        .job
        .ok_or_else(|| WorkerError::Refused("register returned no job".into()))?;
    let worker_id = reg.worker_id;
    let params: uop_labeler::Params =
        serde_json::from_str(&job.params_json).map_err(WorkerError::ParamsJson)?;
    params.validate()?;
    // `output` names shards as the coordinator sees them; `publish_to` is where this machine
    // writes them (the same, unless --out-root maps a directory output elsewhere).
    let output = Output::parse(&job.output)?;
    let publish_to = match (&cfg.out_root, &output) {
        (None, _) => output.clone(),
        (Some(root), Output::Dir(_)) => Output::Dir(root.clone()),
        (Some(root), Output::Store { .. }) => {
            return Err(WorkerError::OutRootNotADirectory {
                root: root.display().to_string(),
                output: output.describe(),
            })
        }
    };
    let threads = cfg.threads.max(1);
    let pool = Arc::new(
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .map_err(|source| WorkerError::Pool { threads, source })?,
    );
    // One client for every mesh read from an object store: its connections are kept.
    let http = reqwest::Client::builder()
        .connect_timeout(Duration::from_secs(10))
        .build()
        .map_err(|e| WorkerError::Http(e.to_string()))?;
    tracing::info!(worker = %worker_id, output = %output.describe(), publish_to = %publish_to.describe(), "registered");

    let mut faults = 0u32;
    loop {
        if *shutdown.borrow() {
            return Ok(Exit::Stopped);
        }
        let mut sent = Instant::now();
        let lease = with_retry(&link, "lease", || {
            sent = Instant::now();
            let mut c = c.clone();
            let req = pb::LeaseRequest {
                worker_id: worker_id.clone(),
            };
            async move { c.lease(req).await.map(|r| r.into_inner()) }
        })
        .await?;
        match pb::lease_response::Outcome::try_from(lease.outcome) {
            Ok(pb::lease_response::Outcome::Finished) => return Ok(Exit::Finished),
            Ok(pb::lease_response::Outcome::Leased) => {}
            _ => {
                let wait = Duration::from_millis(lease.retry_after_ms.clamp(100, 10_000));
                tokio::select! {
                    _ = tokio::time::sleep(wait) => {}
                    _ = shutdown.changed() => {}
                }
                continue;
            }
        }
        let (shard, attempt) = (lease.shard, lease.attempt);
        let secret = lease.lease_secret.clone();
        tracing::info!(
            shard,
            attempt,
            objects = lease.objects.len(),
            duplicate = lease.duplicate,
            "working on shard"
        );

        // Heartbeats: renew at a third of the lease; a refusal means the shard was lost, and so
        // does a deadline passed without a renewal (a partition, a frozen process).
        let cancel = Arc::new(AtomicBool::new(false));
        let clock = Arc::new(LeaseClock::new(sent, Duration::from_millis(job.lease_ms)));
        let renew_every = Duration::from_millis((job.lease_ms / 3).max(50));
        let hb = {
            let mut c = c.clone();
            let cancel = cancel.clone();
            let clock = clock.clone();
            let worker_id = worker_id.clone();
            let secret = secret.clone();
            tokio::spawn(async move {
                loop {
                    tokio::time::sleep(renew_every.min(clock.remaining())).await;
                    if clock.lapsed() {
                        tracing::warn!(shard, "lease deadline passed without a renewal");
                        cancel.store(true, Ordering::Relaxed);
                        return;
                    }
                    let req = pb::RenewRequest {
                        worker_id: worker_id.clone(),
                        shard,
                        attempt,
                        lease_secret: secret.clone(),
                        // Fresh URLs are asked for when one is refused, not every renewal.
                        refresh_urls: false,
                    };
                    let sent = Instant::now();
                    // A renewal that hangs (a partition) must not hold up the next one.
                    let answer = tokio::time::timeout(renew_every, c.renew(req))
                        .await
                        .unwrap_or_else(|_| {
                            Err(tonic::Status::deadline_exceeded("no answer to the renewal"))
                        });
                    match answer {
                        Ok(_) => clock.renewed(sent),
                        Err(s)
                            if s.code() == Code::FailedPrecondition
                                || s.code() == Code::NotFound =>
                        {
                            tracing::warn!(shard, "lease lost: {}", s.message());
                            cancel.store(true, Ordering::Relaxed);
                            return;
                        }
                        Err(s) => {
                            tracing::warn!(shard, "renew failed, will retry: {}", s.message())
                        }
                    }
                }
            })
        };
        let stop_watch = {
            let cancel = cancel.clone();
            let mut sd = shutdown.clone();
            tokio::spawn(async move {
                while sd.changed().await.is_ok() {
                    if *sd.borrow() {
                        cancel.store(true, Ordering::Relaxed);
                        return;
                    }
                }
            })
        };

        slot.begin_lease(&worker_id, shard, attempt, &secret);
        let session = Session {
            cfg: &cfg,
            slot: &slot,
            link: &link,
            worker_id: &worker_id,
            job: &job,
            params: &params,
            pool: &pool,
            http: &http,
            outputs: Outputs {
                named: &output,
                publish_to: &publish_to,
            },
        };
        let held = Held {
            lease: &lease,
            cancel: &cancel,
            clock: &clock,
        };
        let result = work_on(session, &mut c, held).await;
        // Labelling is over, however it ended: a death from here on is not an object's doing.
        slot.clear();
        // A published shard keeps its lease renewed until Complete answers: a completion that
        // waits out a coordinator restart must not find the lease expired and counted.
        if !matches!(result, Ok(ShardEnd::Commit(..))) {
            hb.abort();
        }
        stop_watch.abort();
        let stopping = *shutdown.borrow();
        // `crashed_object`: the object a caught panic was on (empty for any other release).
        let release = |fault: String, crashed_object: String| {
            let mut c = c.clone();
            let req = pb::ReleaseRequest {
                worker_id: worker_id.clone(),
                shard,
                attempt,
                fault: cap(&fault, MAX_REASON_BYTES),
                crashed_object,
                lease_secret: secret.clone(),
            };
            async move {
                if let Err(s) = c.release(req).await {
                    tracing::warn!(shard, "release refused: {}", status_chain(&s));
                }
            }
        };
        match result {
            Ok(ShardEnd::Commit(req, published)) => {
                let r = with_retry(&link, "complete", || {
                    let mut c = c.clone();
                    let req = (*req).clone();
                    async move {
                        match c.complete(req).await {
                            Ok(_) => Ok(None),
                            // Not the shard's fault but this worker's: its output is not the
                            // coordinator's. The coordinator has already given the lease back.
                            Err(s) if Refusal::of(&s) == Some(Refusal::NotInOutput) => {
                                Ok(Some(s.message().to_string()))
                            }
                            Err(s) => Err(s),
                        }
                    }
                })
                .await;
                hb.abort();
                match r {
                    Ok(None) => {
                        faults = 0;
                        tracing::info!(shard, "committed")
                    }
                    Ok(Some(reason)) => {
                        let e = WorkerError::NotInOutput {
                            output: output.describe(),
                            shard,
                            published,
                            reason,
                        };
                        tracing::error!("{e}");
                        return Err(e);
                    }
                    // A duplicate or a lease lost while paused: the shard is someone else's.
                    Err(WorkerError::Refused(e)) => {
                        tracing::info!(shard, "completion refused: {e}")
                    }
                    Err(e) => return Err(e),
                }
            }
            Ok(ShardEnd::Dropped) if stopping => {
                release(String::new(), String::new()).await;
                tracing::info!(shard, "released on shutdown");
                return Ok(Exit::Stopped);
            }
            Ok(ShardEnd::Dropped) if clock.lapsed() => {
                tracing::warn!(shard, "dropped, not published: the lease lapsed");
                // Given back rather than left to expire: a coordinator that was down meanwhile
                // has renewed it, and an expiry would count an attempt against the shard.
                let r = with_retry(&link, "release", || {
                    let mut c = c.clone();
                    let req = pb::ReleaseRequest {
                        worker_id: worker_id.clone(),
                        shard,
                        attempt,
                        fault: String::new(),
                        crashed_object: String::new(),
                        lease_secret: secret.clone(),
                    };
                    async move { c.release(req).await }
                })
                .await;
                match r {
                    Ok(_) => tracing::info!(shard, "lapsed lease released"),
                    Err(WorkerError::Refused(e)) => tracing::info!(shard, "release refused: {e}"),
                    Err(e) => return Err(e),
                }
            }
            Ok(ShardEnd::Dropped) => tracing::warn!(shard, "dropped: lease lost"),
            Ok(ShardEnd::Crashed { object_id, reason }) => {
                // The object's doing, not this worker's: no fault counted. The coordinator
                // isolates the object once it has crashed a second worker.
                tracing::error!(shard, object = %object_id, "{reason}; lease given back");
                release(reason, object_id).await;
            }
            Ok(ShardEnd::Fault(fault)) => {
                faults += 1;
                tracing::error!(
                    shard,
                    faults,
                    "fault of this worker, lease given back: {fault}"
                );
                release(fault.clone(), String::new()).await;
                if faults >= MAX_FAULTS_IN_A_ROW {
                    return Err(WorkerError::Faulty {
                        faults,
                        last: fault,
                    });
                }
            }
            Ok(ShardEnd::NameTaken(reason)) => {
                tracing::error!(shard, "{reason}");
                let r = with_retry(&link, "fail", || {
                    let mut c = c.clone();
                    let req = pb::FailRequest {
                        worker_id: worker_id.clone(),
                        shard,
                        attempt,
                        error: cap(&reason, MAX_REASON_BYTES),
                        name_taken: true,
                        lease_secret: secret.clone(),
                    };
                    async move { c.fail(req).await }
                })
                .await;
                match r {
                    Ok(_) => tracing::warn!(shard, "reported: the shard's name is taken"),
                    Err(WorkerError::Refused(e)) => tracing::warn!(shard, "report refused: {e}"),
                    Err(e) => return Err(e),
                }
            }
            // Misconfigured: say so to the coordinator (no attempt counted) and stop.
            Err(e @ (WorkerError::MeshRoot { .. } | WorkerError::MeshRootUnusable { .. })) => {
                release(e.to_string(), String::new()).await;
                return Err(e);
            }
            Err(e) => return Err(e),
        }
        if stopping {
            return Ok(Exit::Stopped);
        }
    }
}

/// How working on a lease ended, short of an error that ends the run.
enum ShardEnd {
    /// Written and published: the completion to report (boxed: it carries the audit and the
    /// failures, much larger than the other variants), and where this worker published it.
    Commit(Box<pb::CompleteRequest>, String),
    /// Cancelled (lease lost, or shutting down): nothing published.
    Dropped,
    /// A fault of this worker (I/O, full disk, output): the lease goes back, with this reason,
    /// and counts against the worker rather than the shard.
    Fault(String),
    /// The labeller panicked on this object: the lease goes back naming it, a crash suspect.
    Crashed {
        /// The object.
        object_id: String,
        /// The panic, said.
        reason: String,
    },
    /// The shard's name in the output holds a file that is not this shard
    /// ([`OutputError::Taken`], whose message this is): no worker could publish it, so it is
    /// no fault of this one; reported with `Fail` and `name_taken`, for the coordinator to
    /// quarantine the shard once.
    NameTaken(String),
}

/// `--mesh-root` must be a directory this worker can list; checked before any lease.
fn check_mesh_root(root: &Path) -> Result<(), WorkerError> {
    let unusable = |reason: String| WorkerError::MeshRootUnusable {
        root: root.display().to_string(),
        reason,
    };
    match std::fs::metadata(root) {
        Ok(m) if m.is_dir() => std::fs::read_dir(root)
            .map(|_| ())
            .map_err(|e| unusable(format!("cannot be listed: {e}"))),
        Ok(_) => Err(unusable("not a directory".into())),
        Err(e) => Err(unusable(e.to_string())),
    }
}

/// A mesh, or why there is none: the object's failure ([`MeshSource::Unavailable`]) when its
/// bytes are missing or too large, a fault of this worker, a lost lease, or an error that ends
/// the run.
enum Acquired {
    Mesh(MeshSource),
    Fault(String),
    Lost,
}

/// The mesh of `o`, from `--mesh-root` or from the coordinator, within the job's size cap;
/// [`Acquired::Lost`] as soon as `cancel` is set while it is fetched.
async fn acquire(
    cfg: &WorkerConfig,
    link: &Link,
    c: &mut Client,
    holder: Holder<'_>,
    job: &pb::Job,
    o: &pb::CatalogObject,
    cancel: &AtomicBool,
) -> Result<Acquired, WorkerError> {
    let max = job.max_mesh_bytes;
    let too_large = |bytes: u64| {
        Acquired::Mesh(MeshSource::Unavailable {
            kind: FailureKind::TooLarge,
            reason: format!(
                "{}: {bytes} bytes, over the mesh size cap of {max} bytes",
                o.rel_path
            ),
        })
    };
    // The catalog's size decides before anything is read.
    if max > 0 && o.bytes > max {
        return Ok(too_large(o.bytes));
    }
    let Some(root) = &cfg.mesh_root else {
        return remote(link, c, holder, o, max, cancel).await;
    };
    let rel = Path::new(&o.rel_path);
    if rel.is_absolute()
        || rel
            .components()
            .any(|c| matches!(c, std::path::Component::ParentDir))
    {
        return Ok(Acquired::Mesh(MeshSource::Unavailable {
            kind: FailureKind::Refused,
            reason: format!("{}: leaves the mesh root", o.rel_path),
        }));
    }
    let path = root.join(rel);
    match tokio::fs::metadata(&path).await {
        Ok(m) if max > 0 && m.len() > max => return Ok(too_large(m.len())),
        Ok(_) => {}
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            // Missing here: the object's fault only if the coordinator has no such file either;
            // otherwise this worker's mesh root is wrong.
            return match remote(link, c, holder, o, max, cancel).await? {
                Acquired::Mesh(MeshSource::Bytes(_)) => Err(WorkerError::MeshRoot {
                    root: root.display().to_string(),
                    rel_path: o.rel_path.clone(),
                }),
                other => Ok(other),
            };
        }
        Err(e) => return Ok(Acquired::Fault(format!("{}: {e}", path.display()))),
    }
    // Read here rather than as `MeshSource::File`, so failures name the catalog path, not where this
    // machine keeps the file.
    Ok(match tokio::fs::read(&path).await {
        Ok(bytes) => Acquired::Mesh(MeshSource::Bytes(bytes)),
        Err(e) => Acquired::Fault(format!("reading {}: {e}", path.display())),
    })
}

/// The worker and the lease it asks for a mesh under.
#[derive(Clone, Copy)]
struct Holder<'a> {
    worker_id: &'a str,
    lease: &'a pb::LeaseResponse,
    store: &'a StoreUrls<'a>,
}

/// How a lease's meshes are read from an object-store catalog: the client, and the URLs
/// signed afresh since the lease was granted (by object id; the lease's own until then).
struct StoreUrls<'a> {
    http: &'a reqwest::Client,
    urls: std::sync::Mutex<HashMap<String, String>>,
}

impl StoreUrls<'_> {
    /// The latest URL of `o`.
    fn url_of(&self, o: &pb::CatalogObject) -> String {
        self.urls
            .lock()
            .ok()
            .and_then(|u| u.get(&o.object_id).cloned())
            .unwrap_or_else(|| o.url.clone())
    }
}

/// Tries of a mesh read from the store that meets no answer, or a 5xx, before it is given up
/// as a fault of this worker (its route to the store).
const STORE_TRIES: u32 = 4;

/// The job's output as the coordinator names it, and where this worker publishes into it.
#[derive(Clone, Copy)]
struct Outputs<'a> {
    named: &'a Output,
    publish_to: &'a Output,
}

/// What a worker works with on every shard of a job: its settings, its link to the
/// coordinator, the job and its parameters, the labelling threads and the outputs.
#[derive(Clone, Copy)]
struct Session<'a> {
    cfg: &'a WorkerConfig,
    slot: &'a Arc<Slot>,
    link: &'a Link,
    worker_id: &'a str,
    job: &'a pb::Job,
    params: &'a uop_labeler::Params,
    pool: &'a Arc<rayon::ThreadPool>,
    http: &'a reqwest::Client,
    outputs: Outputs<'a>,
}

/// The shard a worker holds now: the lease, the flag that stops its labelling, and the lease's
/// deadline on this worker's clock.
#[derive(Clone, Copy)]
struct Held<'a> {
    lease: &'a pb::LeaseResponse,
    cancel: &'a Arc<AtomicBool>,
    clock: &'a LeaseClock,
}

/// Labels the held shard, writes it and publishes it, and says how that ended.
async fn work_on(
    session: Session<'_>,
    c: &mut Client,
    held: Held<'_>,
) -> Result<ShardEnd, WorkerError> {
    let Session {
        cfg,
        slot,
        link,
        worker_id,
        job,
        params,
        pool,
        http,
        outputs,
    } = session;
    let Held {
        lease,
        cancel,
        clock,
    } = held;
    let shard = lease.shard;
    let name = uop_dataset::shard_file_name(shard as u64);
    let meta = shard_provenance(shard as u64, &job.params_json, &job.params_sha256, job.seed);
    let budget = (job.object_timeout_ms > 0).then(|| Duration::from_millis(job.object_timeout_ms));
    // Meshes are fetched as the labeller takes them: at most a channel's and a batch's worth
    // are in memory, never the whole shard.
    let (tx, mut rx) = tokio::sync::mpsc::channel::<Input>(pool.current_num_threads().max(2));
    let labelling = {
        let (slot, file_name) = (slot.clone(), name.clone());
        let (params, pool, cancel) = (params.clone(), pool.clone(), cancel.clone());
        tokio::task::spawn_blocking(move || {
            let writer = uop_dataset::ShardWriter::create(slot.dir(), &file_name, meta)?;
            let inputs = std::iter::from_fn(move || rx.blocking_recv());
            label_shard(
                inputs,
                &params,
                writer,
                &pool,
                &cancel,
                budget,
                |id| slot.begin(id),
                |id, _| slot.end(id),
            )
        })
    };
    let mut stop: Option<Result<ShardEnd, WorkerError>> = None;
    let store = StoreUrls {
        http,
        urls: std::sync::Mutex::new(HashMap::new()),
    };
    for o in &lease.objects {
        if cancel.load(Ordering::Relaxed) {
            break;
        }
        // Isolated by the coordinator: it crashed the labeller on two workers.
        let isolated = (!o.crashed.is_empty()).then(|| MeshSource::Unavailable {
            kind: FailureKind::Crashed,
            reason: cap(&o.crashed, MAX_REASON_BYTES),
        });
        let acquired = match isolated {
            Some(m) => Ok(Acquired::Mesh(m)),
            None => {
                let holder = Holder {
                    worker_id,
                    lease,
                    store: &store,
                };
                acquire(cfg, link, c, holder, job, o, cancel).await
            }
        };
        let mesh = match acquired {
            Ok(Acquired::Mesh(m)) => m,
            Ok(Acquired::Fault(f)) => {
                stop = Some(Ok(ShardEnd::Fault(f)));
                break;
            }
            Ok(Acquired::Lost) => {
                stop = Some(Ok(ShardEnd::Dropped));
                break;
            }
            Err(e) => {
                stop = Some(Err(e));
                break;
            }
        };
        let input = Input {
            object_id: o.object_id.clone(),
            rel_path: o.rel_path.clone(),
            source: o.source.clone(),
            mesh,
            alone: o.alone,
        };
        // The labeller stopped early (its error comes below).
        if tx.send(input).await.is_err() {
            break;
        }
    }
    if stop.is_some() {
        // The labeller must not finish a shard that lacks objects.
        cancel.store(true, Ordering::Relaxed);
    }
    drop(tx);
    let written = labelling.await;
    if let Some(end) = stop {
        if let Ok(Ok(Some(w))) = &written {
            let _ = std::fs::remove_file(&w.path);
        }
        return end;
    }
    let written = match written {
        Ok(Ok(w)) => w,
        Ok(Err(crate::shard::ShardError::Panic {
            object_id,
            rel_path,
            message,
        })) => {
            return Ok(ShardEnd::Crashed {
                object_id,
                reason: format!("the labeller panicked on {rel_path}: {message}"),
            })
        }
        Ok(Err(source)) => {
            // With the causes: "writing MCAP: I/O error" alone does not say "File too large".
            return Ok(ShardEnd::Fault(error_chain(&WorkerError::Shard {
                shard,
                source,
            })));
        }
        Err(e) => return Ok(ShardEnd::Fault(error_chain(&WorkerError::Task(e)))),
    };
    let Some(written) = written else {
        return Ok(ShardEnd::Dropped);
    };
    let (path, summary) = (written.path, written.summary);
    // Past the deadline the shard may be someone else's: publishing now could only race them.
    if cancel.load(Ordering::Relaxed) || clock.lapsed() {
        let _ = std::fs::remove_file(&path);
        return Ok(ShardEnd::Dropped);
    }
    let attempt_tag = format!("{worker_id}-s{shard}-a{}", lease.attempt);
    let claim = Claim {
        summary: &summary,
        seed: job.seed,
    };
    let published = match outputs
        .publish_to
        .publish(&path, &name, &attempt_tag, claim)
        .await
    {
        Ok(p) => p,
        Err(e) => {
            let _ = std::fs::remove_file(&path);
            return Ok(match e {
                OutputError::Taken { .. } => ShardEnd::NameTaken(e.to_string()),
                e => ShardEnd::Fault(error_chain(&e)),
            });
        }
    };
    Ok(ShardEnd::Commit(
        Box::new(pb::CompleteRequest {
            worker_id: worker_id.to_string(),
            shard,
            attempt: lease.attempt,
            // Where the coordinator finds it (the same place, unless --out-root maps it).
            location: outputs.named.location(&name),
            etag: published.etag.unwrap_or_default(),
            failures: written.failures,
            // The writer's summary, whole: the coordinator keeps it and the manifest lists it.
            // An adopted file's own, when the name already held this shard.
            summary: Some(published.summary),
            lease_secret: lease.lease_secret.clone(),
        }),
        published.location,
    ))
}

/// A mesh from where the catalog keeps it: its object store, with the lease's URL, or else the
/// coordinator.
async fn remote(
    link: &Link,
    c: &mut Client,
    holder: Holder<'_>,
    o: &pb::CatalogObject,
    max_bytes: u64,
    cancel: &AtomicBool,
) -> Result<Acquired, WorkerError> {
    if o.url.is_empty() {
        return fetch(link, c, holder, o, max_bytes, cancel, STREAM_STALL).await;
    }
    tokio::select! {
        biased;
        () = cancelled(cancel) => Ok(Acquired::Lost),
        r = from_store(link, c, holder, o) => r,
    }
}

/// A mesh read from the catalog's object store ([`store_read`]). A URL the store refuses
/// (expired: the shard took longer than the lease's first URLs last) is signed again by the
/// coordinator (a renewal with `refresh_urls`) and tried once more. An object gone or changed
/// since the listing is the object's failure; a store this worker cannot reach, or that refuses
/// a fresh URL too, is this worker's fault (another may do better, and a worker failing every
/// shard so stops).
async fn from_store(
    link: &Link,
    c: &mut Client,
    holder: Holder<'_>,
    o: &pb::CatalogObject,
) -> Result<Acquired, WorkerError> {
    let failed = |kind: FailureKind, reason: String| {
        Acquired::Mesh(MeshSource::Unavailable {
            kind,
            reason: cap(&reason, MAX_REASON_BYTES),
        })
    };
    let (mut refreshed, mut tries) = (false, 0);
    let mut delay = Duration::from_millis(200);
    loop {
        let url = holder.store.url_of(o);
        let read = store_read::read(
            holder.store.http,
            &url,
            &o.rel_path,
            o.bytes,
            &o.etag,
            STREAM_STALL,
        )
        .await;
        match read {
            Read::Bytes(b) => return Ok(Acquired::Mesh(MeshSource::Bytes(b))),
            Read::Changed(why) => {
                tracing::warn!(object = %o.object_id, "{why}");
                return Ok(failed(FailureKind::Changed, why));
            }
            Read::Missing(why) => return Ok(failed(FailureKind::Missing, why)),
            Read::Refused(why) if !refreshed => {
                tracing::info!(object = %o.object_id, "{why}: asking for fresh URLs");
                refreshed = true;
                if !refresh_urls(link, c, holder).await? {
                    return Ok(Acquired::Lost);
                }
            }
            Read::Refused(why) => {
                return Ok(Acquired::Fault(format!(
                    "{why}, with a URL the coordinator had just signed too (can the \
                     coordinator's credentials read the catalog's bucket?)"
                )))
            }
            Read::Transient(why) if tries + 1 < STORE_TRIES => {
                tries += 1;
                tracing::warn!(object = %o.object_id, "{why}: retrying in {delay:?}");
                tokio::time::sleep(delay).await;
                delay *= 4;
            }
            Read::Transient(why) | Read::Failed(why) => {
                return Ok(Acquired::Fault(format!(
                    "reading the catalog's object store: {why}"
                )))
            }
        }
    }
}

/// Asks the coordinator to sign the lease's URLs again (renewing it); `false` when the lease
/// is gone.
async fn refresh_urls(
    link: &Link,
    c: &mut Client,
    holder: Holder<'_>,
) -> Result<bool, WorkerError> {
    let r = with_retry(link, "renew (fresh URLs)", || {
        let mut c = c.clone();
        let req = pb::RenewRequest {
            worker_id: holder.worker_id.to_string(),
            shard: holder.lease.shard,
            attempt: holder.lease.attempt,
            lease_secret: holder.lease.lease_secret.clone(),
            refresh_urls: true,
        };
        async move { c.renew(req).await.map(|r| r.into_inner()) }
    })
    .await;
    match r {
        Ok(resp) => {
            if let Ok(mut urls) = holder.store.urls.lock() {
                urls.extend(resp.urls.into_iter().map(|u| (u.object_id, u.url)));
            }
            Ok(true)
        }
        Err(WorkerError::Refused(e)) => {
            tracing::warn!(shard = holder.lease.shard, "lease lost: {e}");
            Ok(false)
        }
        Err(e) => Err(e),
    }
}

/// A mesh's bytes from the coordinator. The status says what became of the object, as the
/// coordinator decided it about a file in its own catalog: missing (NOT_FOUND), unreadable
/// (DATA_LOSS: not a regular file, or an I/O error), over the size cap (RESOURCE_EXHAUSTED) or
/// out of its root (PERMISSION_DENIED) are the object's failures, so the rest of the shard is
/// labelled; none of them is this worker's fault, since no other worker could do better.
/// FAILED_PRECONDITION means the lease is gone.
///
/// A stream that goes `stall` without its next message is fetched again (as an unreachable
/// coordinator is), and the fetch, its retries included, ends as [`Acquired::Lost`] as soon as
/// `cancel` is set (the lease lapsed or was refused, or a shutdown): a coordinator that stops
/// answering mid-stream must not hold the worker past its lease.
async fn fetch(
    link: &Link,
    c: &mut Client,
    holder: Holder<'_>,
    o: &pb::CatalogObject,
    max_bytes: u64,
    cancel: &AtomicBool,
    stall: Duration,
) -> Result<Acquired, WorkerError> {
    tokio::select! {
        biased;
        () = cancelled(cancel) => Ok(Acquired::Lost),
        r = fetch_stream(link, c, holder, o, max_bytes, stall) => r,
    }
}

/// How often a wait checks the cancel flag (shared with the labelling threads, so a plain flag
/// rather than something to await).
const CANCEL_POLL: Duration = Duration::from_millis(100);

/// Resolves once `cancel` is set.
async fn cancelled(cancel: &AtomicBool) {
    while !cancel.load(Ordering::Relaxed) {
        tokio::time::sleep(CANCEL_POLL).await;
    }
}

/// [`fetch`] without the cancellation.
async fn fetch_stream(
    link: &Link,
    c: &mut Client,
    holder: Holder<'_>,
    o: &pb::CatalogObject,
    max_bytes: u64,
    stall: Duration,
) -> Result<Acquired, WorkerError> {
    let unavailable = |kind: FailureKind, reason: String| {
        Acquired::Mesh(MeshSource::Unavailable {
            kind,
            reason: cap(&reason, MAX_REASON_BYTES),
        })
    };
    with_retry(link, "fetch mesh", || {
        let mut c = c.clone();
        let req = pb::FetchMeshRequest {
            worker_id: holder.worker_id.to_string(),
            object_id: o.object_id.clone(),
            shard: holder.lease.shard,
            attempt: holder.lease.attempt,
            lease_secret: holder.lease.lease_secret.clone(),
        };
        let classify = move |s: tonic::Status| -> Result<Acquired, tonic::Status> {
            let m = status_chain(&s);
            match s.code() {
                Code::NotFound => Ok(unavailable(FailureKind::Missing, m)),
                Code::ResourceExhausted => Ok(unavailable(FailureKind::TooLarge, m)),
                Code::PermissionDenied => Ok(unavailable(FailureKind::Refused, m)),
                Code::DataLoss => Ok(unavailable(FailureKind::Unreadable, m)),
                // A lease of a store catalog without its URL: a coordinator this worker does
                // not follow (older or newer). Not the shard's doing.
                Code::FailedPrecondition if Refusal::of(&s) == Some(Refusal::ReadFromStore) => {
                    Ok(Acquired::Fault(m))
                }
                Code::FailedPrecondition => Ok(Acquired::Lost),
                _ => Err(s),
            }
        };
        async move {
            let mut stream = match c.fetch_mesh(req).await {
                Ok(s) => s.into_inner(),
                Err(s) => return classify(s),
            };
            let mut out = Vec::new();
            loop {
                let Ok(next) = tokio::time::timeout(stall, stream.message()).await else {
                    return Err(tonic::Status::deadline_exceeded(format!(
                        "{}: the mesh stream stalled (no data for {} s after {} bytes)",
                        o.rel_path,
                        stall.as_secs_f64(),
                        out.len()
                    )));
                };
                match next {
                    Ok(Some(chunk)) => {
                        if out.is_empty() && chunk.total_bytes > 0 {
                            out.reserve(chunk.total_bytes.min(max_bytes.max(1 << 20)) as usize);
                        }
                        out.extend_from_slice(&chunk.data);
                        // The file grew past the cap after the catalog was made.
                        if max_bytes > 0 && out.len() as u64 > max_bytes {
                            return Ok(unavailable(
                                FailureKind::TooLarge,
                                format!(
                                    "{}: over the mesh size cap of {max_bytes} bytes",
                                    o.rel_path
                                ),
                            ));
                        }
                    }
                    Ok(None) => return Ok(Acquired::Mesh(MeshSource::Bytes(out))),
                    Err(s) => return classify(s),
                }
            }
        }
    })
    .await
}

#[cfg(test)]
mod tests {
    use super::*;
    use tonic::codegen::tokio_stream::{self, Stream, StreamExt};
    use uop_proto::farm::v1::farm_server::{Farm, FarmServer};

    /// A coordinator whose mesh stream sends its first chunk and then nothing, forever, with
    /// the connection open: a frozen or wedged coordinator as the worker meets it mid-fetch.
    struct Stalling;

    type Reply<T> = Result<tonic::Response<T>, tonic::Status>;
    type Req<T> = tonic::Request<T>;

    #[tonic::async_trait]
    impl Farm for Stalling {
        async fn register(&self, _: Req<pb::RegisterRequest>) -> Reply<pb::RegisterResponse> {
            Err(tonic::Status::unimplemented("fake"))
        }
        async fn lease(&self, _: Req<pb::LeaseRequest>) -> Reply<pb::LeaseResponse> {
            Err(tonic::Status::unimplemented("fake"))
        }
        async fn renew(&self, _: Req<pb::RenewRequest>) -> Reply<pb::RenewResponse> {
            Err(tonic::Status::unimplemented("fake"))
        }
        async fn complete(&self, _: Req<pb::CompleteRequest>) -> Reply<pb::CompleteResponse> {
            Err(tonic::Status::unimplemented("fake"))
        }
        async fn release(&self, _: Req<pb::ReleaseRequest>) -> Reply<pb::ReleaseResponse> {
            Err(tonic::Status::unimplemented("fake"))
        }
        async fn fail(&self, _: Req<pb::FailRequest>) -> Reply<pb::FailResponse> {
            Err(tonic::Status::unimplemented("fake"))
        }
        type FetchMeshStream =
            std::pin::Pin<Box<dyn Stream<Item = Result<pb::MeshChunk, tonic::Status>> + Send>>;
        async fn fetch_mesh(&self, _: Req<pb::FetchMeshRequest>) -> Reply<Self::FetchMeshStream> {
            let first = pb::MeshChunk {
                data: vec![b'v'; 16],
                total_bytes: 1 << 20,
            };
            let stream = tokio_stream::once(Ok(first)).chain(tokio_stream::pending());
            Ok(tonic::Response::new(Box::pin(stream)))
        }
        async fn status(&self, _: Req<pb::StatusRequest>) -> Reply<pb::StatusResponse> {
            Err(tonic::Status::unimplemented("fake"))
        }
    }

    /// A link to a [`Stalling`] coordinator on a free loopback port, and its client.
    async fn stalling(retry_for: Duration) -> (Link, Client) {
        let port = std::net::TcpListener::bind("127.0.0.1:0")
            .and_then(|l| l.local_addr())
            .expect("a free port")
            .port();
        let addr: std::net::SocketAddr = ([127, 0, 0, 1], port).into();
        tokio::spawn(
            tonic::transport::Server::builder()
                .add_service(FarmServer::new(Stalling))
                .serve(addr),
        );
        let link = Link {
            url: format!("http://{addr}"),
            token: None,
            tls: None,
            retry_for,
        };
        let c = client(&link).expect("a client");
        (link, c)
    }

    fn held() -> pb::LeaseResponse {
        pb::LeaseResponse::default()
    }

    fn holder(lease: &pb::LeaseResponse) -> Holder<'_> {
        // Leaked: a few bytes per test, for a holder that borrows like the worker's own.
        let store: &'static StoreUrls<'static> = Box::leak(Box::new(StoreUrls {
            http: Box::leak(Box::new(reqwest::Client::new())),
            urls: Default::default(),
        }));
        Holder {
            worker_id: "w",
            lease,
            store,
        }
    }

    fn object() -> pb::CatalogObject {
        pb::CatalogObject {
            object_id: "0123456789abcdef".into(),
            rel_path: "big.obj".into(),
            ..Default::default()
        }
    }

    /// Generous: the fetches below end in a second or a few; before, they never did.
    const LIMIT: Duration = Duration::from_secs(60);

    #[tokio::test]
    async fn a_stream_that_stalls_mid_mesh_is_given_up_not_waited_on_forever() {
        let (link, mut c) = stalling(Duration::from_secs(2)).await;
        let cancel = AtomicBool::new(false);
        let stall = Duration::from_millis(300);
        let r = tokio::time::timeout(
            LIMIT,
            fetch(&link, &mut c, holder(&held()), &object(), 0, &cancel, stall),
        )
        .await
        .expect("the stalled fetch returned");
        // Retried like an unreachable coordinator, then reported as one, with the stall.
        match r {
            Err(WorkerError::Unreachable { last, .. }) => {
                assert!(
                    last.contains("stalled") && last.contains("big.obj"),
                    "{last}"
                )
            }
            Err(e) => panic!("unexpected error: {e}"),
            Ok(_) => panic!("a stalled stream gave a mesh"),
        }
    }

    #[tokio::test]
    async fn a_cancelled_lease_ends_its_fetch_at_once() {
        // Neither the stall nor the retries would end this fetch within the test's limit.
        let (link, mut c) = stalling(Duration::from_secs(3600)).await;
        let cancel = Arc::new(AtomicBool::new(false));
        let flag = cancel.clone();
        tokio::spawn(async move {
            tokio::time::sleep(Duration::from_millis(500)).await;
            flag.store(true, Ordering::Relaxed);
        });
        let r = tokio::time::timeout(
            LIMIT,
            fetch(
                &link,
                &mut c,
                holder(&held()),
                &object(),
                0,
                &cancel,
                Duration::from_secs(3600),
            ),
        )
        .await
        .expect("the cancelled fetch returned");
        assert!(matches!(r, Ok(Acquired::Lost)));
    }
}
