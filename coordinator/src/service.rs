//! The gRPC face of the coordinator: the `uop.farm.v1.Farm` service, auth, health, metrics.

use crate::catalog::StoreCatalog;
use crate::commit::{self, CommitStore, StatError};
use crate::error::CoordinatorError;
use crate::group_commit::{Durable, GroupCommit};
use crate::jobs::{Coordinator, LeaseOutcome, Page, DEFAULT_FAILURES_LISTED, DEFAULT_LISTED};
use crate::metrics::Metrics;
use prost::Message;
use std::path::PathBuf;
use std::pin::Pin;
use std::sync::{Arc, Mutex};
use tokio_stream::Stream;
use tonic::{Request, Response, Status};
use uop_proto::farm::v1 as pb;
use uop_proto::farm::v1::farm_server::Farm;
use uop_proto::rpc::{cap, Refusal, MAX_NAME_BYTES, MAX_REASON_BYTES};

/// The clock every lease deadline is on: milliseconds on the Unix epoch's scale, monotonic
/// while this process runs ([`crate::clock`]), so a step of the wall clock expires no lease.
pub fn now_ms() -> u64 {
    crate::clock::now_ms()
}

/// Bytes per streamed mesh chunk: well under gRPC's default 4 MiB message limit.
const CHUNK: usize = 1 << 20;

/// Crash reports read from one registration: a worker's journal holds one.
const MAX_CRASH_REPORTS: usize = 4;

/// The `uop.farm.v1.Farm` service over one [`Coordinator`] (its state behind a lock).
pub struct FarmService {
    pub(crate) inner: Arc<Mutex<Coordinator>>,
    pub(crate) metrics: Arc<Metrics>,
    /// The output, to check completions against and to write the manifest to.
    commits: Arc<dyn CommitStore>,
    /// The catalog root, resolved: every mesh served must resolve to a path under it.
    root: Option<PathBuf>,
    /// The object store the catalog was listed from, if it was: leases carry presigned URLs
    /// of its meshes, and none is served here.
    store: Option<Arc<StoreCatalog>>,
    /// The job's lease time: how long past a lease's deadline its URLs stay valid.
    lease_ms: u64,
    /// Whether this run's record (failures, manifest) is written, and when it was last tried.
    record: tokio::sync::Mutex<RecordState>,
    /// The largest request each RPC takes.
    limits: RequestLimits,
    /// Where the job's changes are made durable, many calls at a time.
    log: GroupCommit,
}

/// The largest request (its encoded size) each RPC takes, from what it can carry in a job of a
/// given shard size: a caller cannot make the coordinator decode and keep more. The server's
/// message limit is the largest of them; each RPC holds its own.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RequestLimits {
    /// A Complete: a shard's object ids and a failure per object, each reason capped.
    pub complete: usize,
    /// A Register: a name and a few crash reports of a shard's objects.
    pub register: usize,
    /// Every other call: ids, numbers, a fault's reason.
    pub other: usize,
}

impl RequestLimits {
    /// Slack for the fixed fields and the protobuf framing of any request.
    const BASE: usize = 64 << 10;

    /// The limits of a job whose shards hold `shard_size` objects.
    pub fn for_shard_size(shard_size: usize) -> Self {
        // An object's id and path, and a failure's reason cut to MAX_REASON_BYTES, twice over
        // for the framing and a path that was not cut.
        let per_object = 4 * MAX_REASON_BYTES;
        RequestLimits {
            complete: Self::BASE + shard_size.saturating_mul(per_object),
            register: Self::BASE + MAX_CRASH_REPORTS * shard_size.saturating_mul(256),
            other: Self::BASE,
        }
    }

    /// The largest of them: the server's decoding limit.
    pub fn largest(&self) -> usize {
        self.complete.max(self.register).max(self.other)
    }

    /// Refuses `msg`, a request of `rpc`, when it is over `limit`.
    fn check(limit: usize, rpc: &str, msg: &impl prost::Message) -> Result<(), Status> {
        let n = msg.encoded_len();
        if n > limit {
            return Err(Status::resource_exhausted(format!(
                "a {rpc} request of {n} bytes is over its limit of {limit} bytes"
            )));
        }
        Ok(())
    }
}

#[derive(Debug, Default)]
struct RecordState {
    written: bool,
    last_try: Option<std::time::Instant>,
}

/// How long a failed write of the run's record waits before the ticker tries again (a
/// completion or a restart tries at once).
const RECORD_RETRY: std::time::Duration = std::time::Duration::from_secs(30);

impl std::fmt::Debug for FarmService {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FarmService")
            .field("root", &self.root)
            .finish_non_exhaustive()
    }
}

impl FarmService {
    /// The service over a job; `commits` reaches the output the job writes to.
    pub fn new(
        inner: Arc<Mutex<Coordinator>>,
        metrics: Arc<Metrics>,
        commits: Arc<dyn CommitStore>,
    ) -> Self {
        let (root, store, shard_size, lease_ms, log) = {
            // A poisoned lock is the caller's panic, before any call: its state is as opened.
            let mut c = inner.lock().unwrap_or_else(|p| p.into_inner());
            // Every call's changes go to the group committer from now on.
            c.defer_commits();
            let store = c.catalog().store().cloned();
            (
                // An object store's URL is no path of this machine.
                store
                    .is_none()
                    .then(|| c.catalog().root.canonicalize().ok())
                    .flatten(),
                store,
                c.spec().shard_size,
                c.spec().lease_ms,
                GroupCommit::start(c.store()),
            )
        };
        Self {
            inner,
            metrics,
            commits,
            root,
            store,
            lease_ms,
            record: tokio::sync::Mutex::new(RecordState::default()),
            limits: RequestLimits::for_shard_size(shard_size),
            log,
        }
    }

    /// How far the job's changes are durable; `Failed` once the store failed (the server
    /// then stops).
    pub fn durable(&self) -> tokio::sync::watch::Receiver<Durable> {
        self.log.watch()
    }

    /// Transactions committed so far, the calls' batches they held and their commit times.
    pub fn group_stats(&self) -> crate::group_commit::GroupTally {
        self.log.stats()
    }

    /// Once the run is finished, however it ended (the last commit, a quarantine by failures
    /// or by expiry), writes its record from the committed state: `failures.json`, then
    /// `manifest.json`, which marks the record whole. Written once; a failure is logged and
    /// tried again by the next completion or restart at once, by the ticker after
    /// [`RECORD_RETRY`].
    pub async fn record_if_finished(&self, urgent: bool) {
        if !self.finished() {
            return;
        }
        let mut state = self.record.lock().await;
        if state.written || (!urgent && state.last_try.is_some_and(|t| t.elapsed() < RECORD_RETRY))
        {
            return;
        }
        state.last_try = Some(std::time::Instant::now());
        match self.write_record().await {
            Ok(()) => state.written = true,
            Err(e) => tracing::error!("run record not written: {e}"),
        }
    }

    async fn write_record(&self) -> Result<(), String> {
        let commits = self.commits.clone();
        // The record reads the commits back from the store: every one of them durable first.
        self.with(|_| Ok(()))
            .await
            .map_err(|e| e.message().to_string())?;
        // At a million shards this reads the store twice and writes a gigabyte of manifest:
        // seconds in which calls wait, once, when the run has ended.
        let record = self
            .with(|c| c.run_record(|k| commits.shard_name(k), &c.manifest_path()))
            .await
            .map_err(|e| e.message().to_string())?;
        let (n, failed, out, local) = (
            record.manifest.totals.total_shards,
            record.failures.len(),
            record.quarantined.len(),
            record.manifest.path.clone(),
        );
        let bytes = record.manifest.bytes;
        let written = self.commits.write_record(record).await;
        // The local copy served its turn, written or not: a retry makes it again.
        if let Err(e) = std::fs::remove_file(&local) {
            tracing::warn!("{}: {e}", local.display());
        }
        let at = written.map_err(|e| e.to_string())?;
        tracing::info!(
            shards = n,
            failed,
            quarantined = out,
            manifest_bytes = bytes,
            "failures, dataset card and manifest of the committed shards written to {at}"
        );
        Ok(())
    }

    /// Lets time pass on the job (expired leases dropped and counted), then writes the run's
    /// record if that finished it.
    pub async fn tick(&self) {
        match self
            .with(|c| {
                let now = now_ms();
                c.tick(now)?;
                Ok(c.status_page(now, Page::NONE))
            })
            .await
        {
            // Set outside the lock; a scrape only renders these gauges.
            Ok(s) => self.metrics.update(&s),
            Err(e) => tracing::warn!("tick: {}", e.message()),
        }
        self.record_if_finished(false).await;
    }

    /// Whether every shard is done or quarantined.
    pub fn finished(&self) -> bool {
        self.inner.lock().map(|c| c.finished()).unwrap_or(false)
    }

    /// Checks a completion against the stored object, then records it. Returns whether the
    /// run is now finished.
    async fn commit(&self, req: pb::CompleteRequest) -> Result<bool, Status> {
        let (worker, shard, attempt) = (req.worker_id.as_str(), req.shard, req.attempt);
        let Some(summary) = &req.summary else {
            return Err(to_status(CoordinatorError::NoSummary { shard }));
        };
        // A stale attempt, or a caller without the lease's secret, is refused before the
        // object is read (a hash of a large shard).
        self.check(|c| {
            c.check_secret(worker, shard, attempt, &req.lease_secret)?;
            c.check_current(worker, shard, attempt, now_ms())
        })
        .await?;
        let name = self.commits.shard_name(shard);
        let location = self.commits.location(&name);
        let not_committed =
            |reason: String| to_status(CoordinatorError::NotCommitted { shard, reason });
        if req.location != location {
            let reason = format!(
                "the completion names {:?}, the shard's location is {location}",
                req.location
            );
            return Err(self.not_in_output(worker, shard, attempt, reason).await);
        }
        let stored = match self.commits.stat(&name).await {
            Ok(s) => s,
            Err(StatError::Missing(e)) => {
                let reason = format!("nothing at {location} ({e})");
                return Err(self.not_in_output(worker, shard, attempt, reason).await);
            }
            // The coordinator's own read failed: that says nothing about the shard, which may
            // well be the one described, so the worker is told to retry rather than to drop it.
            Err(StatError::Unreadable(e)) => return Err(cannot_read(&location, &e)),
        };
        let expected = commit::Expected {
            shard,
            file: &name,
            location: &location,
        };
        commit::check(summary, &req.etag, &expected, &stored)
            .map_err(|e| not_committed(e.to_string()))?;
        self.with(move |c| {
            c.complete(req, now_ms())?;
            Ok(c.finished())
        })
        .await
    }

    /// A worker labelled the shard but found its name in the output holding a file that is
    /// not the shard (`FailRequest.name_taken`). The coordinator looks for itself before it
    /// quarantines the shard: nothing stored there means the worker's output is not this
    /// coordinator's (refused as [`Refusal::NotInOutput`], the worker's fault, the shard
    /// untouched); a store it cannot read now is UNAVAILABLE, to be retried. Otherwise the
    /// shard is quarantined once with the worker's message, which names the file and the way
    /// out (`Coordinator::name_taken`).
    async fn name_taken(&self, r: &pb::FailRequest) -> Result<(), Status> {
        let (worker, shard, attempt) = (r.worker_id.as_str(), r.shard, r.attempt);
        self.check(|c| c.check_current(worker, shard, attempt, now_ms()))
            .await?;
        let name = self.commits.shard_name(shard);
        let location = self.commits.location(&name);
        match self.commits.stat(&name).await {
            Ok(_) => {}
            Err(StatError::Missing(e)) => {
                let reason =
                    format!("the worker reports {location} taken, but nothing is there ({e})");
                return Err(self.not_in_output(worker, shard, attempt, reason).await);
            }
            Err(StatError::Unreadable(e)) => return Err(cannot_read(&location, &e)),
        }
        let error = cap(&r.error, MAX_REASON_BYTES);
        self.with(|c| c.name_taken(worker, shard, attempt, &error, now_ms()))
            .await?;
        tracing::warn!(worker, shard, attempt, "shard quarantined: {error}");
        Ok(())
    }

    /// A completion of a shard that is not where the job's output keeps it: the worker
    /// published into an output that is not this coordinator's (a volume it does not share,
    /// another bucket or endpoint). That is the worker's fault, not the shard's: the lease goes
    /// back now, with no attempt counted and the worker's fault recorded (so the status names
    /// it), and the worker is told so in a typed way ([`Refusal::NotInOutput`]) to stop.
    async fn not_in_output(&self, worker: &str, shard: u32, attempt: u32, found: String) -> Status {
        let e = CoordinatorError::NotInOutput {
            shard,
            reason: format!(
                "{found}; the worker's output is not the coordinator's (a volume or bucket \
                 it does not share?)"
            ),
        };
        let fault = e.to_string();
        if let Err(s) = self
            .with(|c| c.output_fault(worker, shard, attempt, &fault, now_ms()))
            .await
        {
            // The lease was lost meanwhile: the shard is someone else's now.
            return s;
        }
        tracing::warn!(
            worker,
            shard,
            attempt,
            "lease released by a worker fault: {fault}"
        );
        to_status(e)
    }

    /// Runs `f` on the job and answers once every change it saw (its own and any other call's)
    /// is durable (see [`crate::group_commit`]).
    async fn with<T>(
        &self,
        f: impl FnOnce(&mut Coordinator) -> Result<T, CoordinatorError>,
    ) -> Result<T, Status> {
        let (out, seq) = self.locked(f)?;
        self.wait_durable(seq).await?;
        out.map_err(to_status)
    }

    /// Runs a check `f` on the job: passed, the call goes on at once (what it then changes is
    /// waited for); refused, the refusal waits until what it saw is durable, like any answer.
    async fn check<T>(
        &self,
        f: impl FnOnce(&Coordinator) -> Result<T, CoordinatorError>,
    ) -> Result<T, Status> {
        let (out, seq) = self.locked(|c| f(c))?;
        match out {
            Ok(v) => Ok(v),
            Err(e) => {
                self.wait_durable(seq).await?;
                Err(to_status(e))
            }
        }
    }

    fn locked<T>(
        &self,
        f: impl FnOnce(&mut Coordinator) -> Result<T, CoordinatorError>,
    ) -> Result<(Result<T, CoordinatorError>, u64), Status> {
        if let Some(e) = self.log.failed() {
            return Err(store_failed(&e));
        }
        let mut c = self
            .inner
            .lock()
            .map_err(|_| Status::internal("coordinator state poisoned"))?;
        // No status is built here: a full status on every call would cost O(workers + shards)
        // under the lock per RPC. The ticker refreshes the metrics once a second instead.
        let out = f(&mut c);
        // Queued under the lock, so that batches are numbered in the order they were made.
        let seq = self.log.enqueue(c.take_batch());
        Ok((out, seq))
    }

    async fn wait_durable(&self, seq: u64) -> Result<(), Status> {
        self.log.wait(seq).await.map_err(|e| store_failed(&e))
    }
}

impl FarmService {
    /// How long a URL signed now stays valid for a lease ending at `deadline_ms`: a lease time
    /// past it (at least a minute), so that a worker whose renewal is on its way is not cut
    /// off, and no longer than SigV4 allows (7 days).
    fn url_lifetime(&self, deadline_ms: u64) -> std::time::Duration {
        let grace = self.lease_ms.max(60_000);
        let ms = deadline_ms
            .saturating_sub(now_ms())
            .saturating_add(grace)
            .min(MAX_URL_MS);
        std::time::Duration::from_millis(ms)
    }

    /// A presigned GET URL of each of `objects` (relative paths), valid for a lease ending at
    /// `deadline_ms`. A URL that cannot be signed (credentials the store could not get) is
    /// UNAVAILABLE, which the worker retries; a lease granted meanwhile runs out unused.
    async fn sign_all<'a>(
        &self,
        store: &StoreCatalog,
        objects: impl Iterator<Item = &'a str>,
        deadline_ms: u64,
    ) -> Result<Vec<String>, Status> {
        let lifetime = self.url_lifetime(deadline_ms);
        let mut urls = Vec::new();
        for rel in objects {
            let url = store.sign_get(rel, lifetime).await.map_err(|e| {
                tracing::error!("{e}");
                Status::unavailable(cap(&e.to_string(), MAX_REASON_BYTES))
            })?;
            urls.push(url);
        }
        Ok(urls)
    }
}

/// The longest a SigV4 presigned URL may be valid.
const MAX_URL_MS: u64 = 7 * 24 * 3600 * 1000;

/// The most a status answer takes, whatever the job's size or the page asked for (unless
/// every failure is asked for): the counts always, the lists as far as they fit.
pub const STATUS_BYTES: usize = 64 << 10;

/// Cuts the lists of `s` from their ends, the largest list in bytes first, until the answer
/// is at most `budget` bytes; says so in `lists_trimmed`.
fn fit_status(s: &mut pb::StatusResponse, budget: usize) {
    use prost::Message;
    // Room for the flag itself.
    let budget = budget.saturating_sub(8);
    let mut over = s.encoded_len().saturating_sub(budget);
    if over == 0 {
        return;
    }
    s.lists_trimmed = true;
    // An item's share of the answer: its encoded size and the field's tag and length.
    let size = |tag: u32, n: usize| {
        prost::encoding::key_len(tag) + prost::encoding::encoded_len_varint(n as u64) + n
    };
    // The lists' field numbers in `StatusResponse`.
    let (workers, quarantine, failures, audits) = (12, 13, 15, 18);
    let mut sizes = [
        s.workers
            .iter()
            .map(|m| size(workers, m.encoded_len()))
            .sum::<usize>(),
        s.quarantine
            .iter()
            .map(|m| size(quarantine, m.encoded_len()))
            .sum(),
        s.failures
            .iter()
            .map(|m| size(failures, m.encoded_len()))
            .sum(),
        s.shard_audits
            .iter()
            .map(|m| size(audits, m.encoded_len()))
            .sum(),
    ];
    while over > 0 {
        let (largest, _) = sizes
            .iter()
            .enumerate()
            .max_by_key(|(_, n)| **n)
            .expect("four lists");
        let cut = match largest {
            0 => s.workers.pop().map(|m| size(workers, m.encoded_len())),
            1 => s
                .quarantine
                .pop()
                .map(|m| size(quarantine, m.encoded_len())),
            2 => s.failures.pop().map(|m| size(failures, m.encoded_len())),
            _ => s.shard_audits.pop().map(|m| size(audits, m.encoded_len())),
        };
        let Some(cut) = cut else {
            // Nothing left to cut: the counts alone are what they are.
            break;
        };
        sizes[largest] -= cut;
        over = over.saturating_sub(cut);
    }
}

/// The job state could not be stored: this coordinator stops; a restart resumes from what is
/// stored, which every answer given agrees with.
fn store_failed(e: &str) -> Status {
    Status::unavailable(cap(
        &format!("the coordinator could not store the job state ({e}) and is stopping; retry"),
        MAX_REASON_BYTES,
    ))
}

/// The coordinator could not read what its output holds under a shard's name (an I/O error,
/// a store that did not answer): UNAVAILABLE, which a worker retries (renewing its lease
/// meanwhile), unlike FAILED_PRECONDITION ("the shard is not what you say"), on which it
/// drops the shard.
fn cannot_read(location: &str, e: &str) -> Status {
    Status::unavailable(cap(
        &format!("the coordinator cannot read {location} now: {e}; retry the call"),
        MAX_REASON_BYTES,
    ))
}

fn to_status(e: CoordinatorError) -> Status {
    match &e {
        CoordinatorError::StaleLease { .. } | CoordinatorError::NotCommitted { .. } => {
            Status::failed_precondition(e.to_string())
        }
        CoordinatorError::NotInOutput { .. } => Refusal::NotInOutput.status(e.to_string()),
        CoordinatorError::UnknownWorker(_) => Status::not_found(e.to_string()),
        CoordinatorError::UnknownShard(_)
        | CoordinatorError::NoSummary { .. }
        | CoordinatorError::InvalidRequest(_) => Status::invalid_argument(e.to_string()),
        CoordinatorError::NotLeased { .. } => Status::failed_precondition(e.to_string()),
        CoordinatorError::WrongSecret { .. } | CoordinatorError::NotTheWorker { .. } => {
            Status::unauthenticated(e.to_string())
        }
        _ => Status::internal(e.to_string()),
    }
}

/// The SHA-256 (hex) of the caller's client certificate, when it presented one (mutual TLS):
/// a worker registered with one is that certificate's, and no other caller may speak for it.
fn client_cert<T>(req: &Request<T>) -> Option<String> {
    use sha2::{Digest, Sha256};
    let certs = req.peer_certs()?;
    let leaf = certs.first()?;
    Some(hex::encode(Sha256::digest(leaf.as_ref())))
}

/// Rejects calls without the shared token, when one is configured.
pub fn check_token(token: Option<Arc<str>>) -> impl tonic::service::Interceptor + Clone {
    move |req: Request<()>| -> Result<Request<()>, Status> {
        let Some(expected) = &token else {
            return Ok(req);
        };
        let given = req
            .metadata()
            .get("authorization")
            .and_then(|v| v.to_str().ok())
            .and_then(|v| v.strip_prefix("Bearer "));
        match given {
            Some(t) if same_token(t, expected) => Ok(req),
            Some(_) => Err(Status::unauthenticated("wrong token")),
            None => Err(Status::unauthenticated(
                "this coordinator requires a token (authorization: Bearer …)",
            )),
        }
    }
}

/// Compares tokens in constant time: both are hashed first, so neither the position of the
/// first wrong byte nor the token's length shows in the time taken.
fn same_token(given: &str, expected: &str) -> bool {
    use sha2::{Digest, Sha256};
    use subtle::ConstantTimeEq;
    let (a, b) = (Sha256::digest(given), Sha256::digest(expected));
    a.as_slice().ct_eq(b.as_slice()).into()
}

type MeshStream = Pin<Box<dyn Stream<Item = Result<pb::MeshChunk, Status>> + Send>>;

#[tonic::async_trait]
impl Farm for FarmService {
    async fn register(
        &self,
        req: Request<pb::RegisterRequest>,
    ) -> Result<Response<pb::RegisterResponse>, Status> {
        let cert = client_cert(&req);
        let r = req.into_inner();
        RequestLimits::check(self.limits.register, "register", &r)?;
        self.metrics.rpc(r.encoded_len());
        let (id, job) = self.with(|c| {
            let now = now_ms();
            let id = c.register_with_cert(&r.name, r.threads, cert.clone(), now)?;
            // What the process before this one in the worker's scratch slot was labelling
            // when it died. A report is bounded by the shard size; more than a few per
            // registration is not a journal's.
            for crash in r.crashes.iter().take(MAX_CRASH_REPORTS) {
                let in_flight: Vec<String> = crash
                    .object_ids
                    .iter()
                    .take(c.spec().shard_size)
                    .cloned()
                    .collect();
                tracing::warn!(worker = %id, dead = %cap(&crash.worker_id, MAX_NAME_BYTES), shard = crash.shard, attempt = crash.attempt, objects = ?in_flight, "a worker died while labelling");
                // Only the dead lease's holder had its secret: a report without it is ignored.
                if c
                    .check_secret(&crash.worker_id, crash.shard, crash.attempt, &crash.lease_secret)
                    .is_err()
                {
                    tracing::warn!(worker = %id, shard = crash.shard, "a crash report without its lease's secret: ignored");
                    continue;
                }
                c.died(&id, &crash.worker_id, crash.shard, crash.attempt, &in_flight, now)?;
            }
            let s = c.spec();
            Ok((
                id,
                pb::Job {
                    params_json: s.params_json.clone(),
                    params_sha256: s.params_sha256.clone(),
                    seed: s.seed,
                    shard_size: s.shard_size as u32,
                    lease_ms: s.lease_ms,
                    output: s.output.clone(),
                    shards: c.plan().shards as u32,
                    max_mesh_bytes: s.max_mesh_bytes,
                    object_timeout_ms: s.object_timeout_ms,
                },
            ))
        }).await?;
        tracing::info!(worker = %id, threads = r.threads, "worker registered");
        let resp = pb::RegisterResponse {
            worker_id: id,
            job: Some(job),
        };
        self.metrics.rpc(resp.encoded_len());
        Ok(Response::new(resp))
    }

    async fn lease(
        &self,
        req: Request<pb::LeaseRequest>,
    ) -> Result<Response<pb::LeaseResponse>, Status> {
        let cert = client_cert(&req);
        let r = req.into_inner();
        RequestLimits::check(self.limits.other, "lease", &r)?;
        self.metrics.rpc(r.encoded_len());
        self.check(|c| c.check_identity(&r.worker_id, cert.as_deref()))
            .await?;
        let (outcome, etags) = self
            .with(|c| {
                let outcome = c.lease(&r.worker_id, now_ms())?;
                // A lease's objects are its shard's run of the catalog: their ETags are there.
                let etags = match (&outcome, c.catalog().store()) {
                    (LeaseOutcome::Lease(l), Some(store)) => c
                        .plan()
                        .range(c.catalog(), l.shard)
                        .map(|i| store.etag(i))
                        .collect(),
                    _ => Vec::new(),
                };
                Ok((outcome, etags))
            })
            .await?;
        let resp = match outcome {
            LeaseOutcome::Lease(l) => {
                // Signed outside the job's lock: no other call waits on it.
                let urls = match &self.store {
                    Some(store) => {
                        let paths = l.objects.iter().map(|e| e.rel_path.as_str());
                        self.sign_all(store, paths, l.deadline_ms).await?
                    }
                    None => Vec::new(),
                };
                let mut urls = urls.into_iter();
                let mut etags = etags.into_iter();
                tracing::info!(worker = %r.worker_id, shard = l.shard, attempt = l.attempt, duplicate = l.duplicate, "leased");
                pb::LeaseResponse {
                    outcome: pb::lease_response::Outcome::Leased as i32,
                    shard: l.shard,
                    attempt: l.attempt,
                    deadline_unix_ms: l.deadline_ms,
                    objects: l
                        .objects
                        .into_iter()
                        .map(|e| {
                            let suspect = l.suspects.iter().find(|(o, _)| *o == e.object_id);
                            pb::CatalogObject {
                                alone: suspect.is_some_and(|(_, isolated)| isolated.is_none()),
                                crashed: suspect
                                    .and_then(|(_, isolated)| isolated.clone())
                                    .unwrap_or_default(),
                                object_id: e.object_id,
                                rel_path: e.rel_path,
                                source: e.source,
                                bytes: e.bytes,
                                url: urls.next().unwrap_or_default(),
                                etag: etags
                                    .next()
                                    .flatten()
                                    .map(|t| t.quoted())
                                    .unwrap_or_default(),
                            }
                        })
                        .collect(),
                    duplicate: l.duplicate,
                    retry_after_ms: 0,
                    lease_secret: l.secret,
                }
            }
            LeaseOutcome::Wait => pb::LeaseResponse {
                outcome: pb::lease_response::Outcome::Wait as i32,
                retry_after_ms: 500,
                ..Default::default()
            },
            LeaseOutcome::Finished => pb::LeaseResponse {
                outcome: pb::lease_response::Outcome::Finished as i32,
                ..Default::default()
            },
        };
        self.metrics.rpc(resp.encoded_len());
        Ok(Response::new(resp))
    }

    async fn renew(
        &self,
        req: Request<pb::RenewRequest>,
    ) -> Result<Response<pb::RenewResponse>, Status> {
        let cert = client_cert(&req);
        let r = req.into_inner();
        RequestLimits::check(self.limits.other, "renew", &r)?;
        self.metrics.rpc(r.encoded_len());
        self.check(|c| c.check_identity(&r.worker_id, cert.as_deref()))
            .await?;
        let refresh = r.refresh_urls && self.store.is_some();
        let (deadline, objects) = self
            .with(|c| {
                c.check_secret(&r.worker_id, r.shard, r.attempt, &r.lease_secret)?;
                let deadline = c.renew(&r.worker_id, r.shard, r.attempt, now_ms())?;
                let objects = if refresh {
                    c.plan().objects(c.catalog(), r.shard)
                } else {
                    Vec::new()
                };
                Ok((deadline, objects))
            })
            .await?;
        let urls = match (&self.store, refresh) {
            (Some(store), true) => {
                let paths = objects.iter().map(|e| e.rel_path.as_str());
                let signed = self.sign_all(store, paths, deadline).await?;
                objects
                    .into_iter()
                    .zip(signed)
                    .map(|(e, url)| pb::MeshUrl {
                        object_id: e.object_id,
                        url,
                    })
                    .collect()
            }
            _ => Vec::new(),
        };
        let resp = pb::RenewResponse {
            deadline_unix_ms: deadline,
            urls,
        };
        self.metrics.rpc(resp.encoded_len());
        Ok(Response::new(resp))
    }

    async fn complete(
        &self,
        req: Request<pb::CompleteRequest>,
    ) -> Result<Response<pb::CompleteResponse>, Status> {
        let cert = client_cert(&req);
        let mut r = req.into_inner();
        RequestLimits::check(self.limits.complete, "complete", &r)?;
        self.metrics.rpc(r.encoded_len());
        self.check(|c| c.check_identity(&r.worker_id, cert.as_deref()))
            .await?;
        // Kept in the job state and listed in the status: bounded here, whatever was sent.
        for f in &mut r.failures {
            *f = pb::ObjectFailure {
                object_id: cap(&f.object_id, 64),
                rel_path: cap(&f.rel_path, MAX_REASON_BYTES),
                reason: cap(&f.reason, MAX_REASON_BYTES),
                // A number no kind has (a newer worker's) is kept as unspecified.
                kind: f.kind().into(),
            };
        }
        let failed = r.failures.len();
        let (worker, shard, attempt) = (r.worker_id.clone(), r.shard, r.attempt);
        let finished = self
            .commit(r)
            .await
            .inspect_err(|s| {
                tracing::warn!(worker = %worker, shard, attempt, "completion refused: {}", s.message())
            })?;
        tracing::info!(worker = %worker, shard, attempt, failed, "shard committed");
        if finished {
            self.record_if_finished(true).await;
        }
        Ok(Response::new(pb::CompleteResponse {}))
    }

    async fn release(
        &self,
        req: Request<pb::ReleaseRequest>,
    ) -> Result<Response<pb::ReleaseResponse>, Status> {
        let cert = client_cert(&req);
        let r = req.into_inner();
        RequestLimits::check(self.limits.other, "release", &r)?;
        self.metrics.rpc(r.encoded_len());
        self.check(|c| c.check_identity(&r.worker_id, cert.as_deref()))
            .await?;
        self.check(|c| c.check_secret(&r.worker_id, r.shard, r.attempt, &r.lease_secret))
            .await?;
        if !r.crashed_object.is_empty() {
            self.with(|c| {
                c.panicked(
                    &r.worker_id,
                    r.shard,
                    r.attempt,
                    &r.crashed_object,
                    &r.fault,
                    now_ms(),
                )
            })
            .await?;
            let fault = cap(&r.fault, MAX_REASON_BYTES);
            tracing::warn!(worker = %r.worker_id, shard = r.shard, object = %cap(&r.crashed_object, MAX_NAME_BYTES), %fault, "lease released: the labeller panicked");
        } else if r.fault.is_empty() {
            self.with(|c| c.release(&r.worker_id, r.shard, r.attempt, now_ms()))
                .await?;
            tracing::info!(worker = %r.worker_id, shard = r.shard, "lease released");
        } else {
            self.with(|c| c.worker_fault(&r.worker_id, r.shard, r.attempt, &r.fault, now_ms()))
                .await?;
            let fault = cap(&r.fault, MAX_REASON_BYTES);
            tracing::warn!(worker = %r.worker_id, shard = r.shard, %fault, "lease released by a worker fault");
        }
        self.record_if_finished(true).await;
        Ok(Response::new(pb::ReleaseResponse {}))
    }

    async fn fail(
        &self,
        req: Request<pb::FailRequest>,
    ) -> Result<Response<pb::FailResponse>, Status> {
        let cert = client_cert(&req);
        let r = req.into_inner();
        RequestLimits::check(self.limits.other, "fail", &r)?;
        self.metrics.rpc(r.encoded_len());
        self.check(|c| c.check_identity(&r.worker_id, cert.as_deref()))
            .await?;
        if r.name_taken {
            self.check(|c| c.check_secret(&r.worker_id, r.shard, r.attempt, &r.lease_secret))
                .await?;
            self.name_taken(&r).await?;
            self.record_if_finished(true).await;
            return Ok(Response::new(pb::FailResponse {}));
        }
        let error = cap(&r.error, MAX_REASON_BYTES);
        self.with(|c| {
            c.check_secret(&r.worker_id, r.shard, r.attempt, &r.lease_secret)?;
            c.fail(&r.worker_id, r.shard, r.attempt, &error, now_ms())
        })
        .await?;
        tracing::warn!(worker = %r.worker_id, shard = r.shard, error = %r.error, "shard failed");
        // A quarantine can finish the run.
        self.record_if_finished(true).await;
        Ok(Response::new(pb::FailResponse {}))
    }

    type FetchMeshStream = MeshStream;

    async fn fetch_mesh(
        &self,
        req: Request<pb::FetchMeshRequest>,
    ) -> Result<Response<MeshStream>, Status> {
        let cert = client_cert(&req);
        let r = req.into_inner();
        RequestLimits::check(self.limits.other, "fetch_mesh", &r)?;
        self.metrics.rpc(r.encoded_len());
        self.check(|c| c.check_identity(&r.worker_id, cert.as_deref()))
            .await?;
        if let Some(store) = &self.store {
            return Err(Refusal::ReadFromStore.status(format!(
                "the catalog is in an object store ({}): workers read its meshes from there, \
                 with the presigned URLs their leases carry; this coordinator serves none",
                store.url()
            )));
        }
        let (entry, path, max_bytes) = {
            let c = self
                .inner
                .lock()
                .map_err(|_| Status::internal("coordinator state poisoned"))?;
            c.check_secret(&r.worker_id, r.shard, r.attempt, &r.lease_secret)
                .map_err(to_status)?;
            let entry = c
                .leased_object(&r.worker_id, r.shard, r.attempt, &r.object_id, now_ms())
                .map_err(to_status)?;
            let path = c.catalog().path_of(&entry);
            (entry, path, c.spec().max_mesh_bytes)
        };
        let rel = entry.rel_path;
        // Resolved now, not only at the scan: a link swapped since must not lead out of the root.
        let resolved = tokio::fs::canonicalize(&path)
            .await
            .map_err(|e| match e.kind() {
                std::io::ErrorKind::NotFound => Status::not_found(format!("{rel}: missing: {e}")),
                _ => Status::data_loss(format!("{rel}: unreadable: {e}")),
            })?;
        if let Some(root) = &self.root {
            if !resolved.starts_with(root) {
                return Err(Status::permission_denied(format!(
                    "{rel}: resolves outside the catalog root"
                )));
            }
        }
        let mut file = tokio::fs::File::open(&resolved)
            .await
            .map_err(|e| match e.kind() {
                std::io::ErrorKind::NotFound => Status::not_found(format!("{rel}: missing: {e}")),
                _ => Status::data_loss(format!("{rel}: unreadable: {e}")),
            })?;
        let meta = file
            .metadata()
            .await
            .map_err(|e| Status::data_loss(format!("{rel}: unreadable: {e}")))?;
        if !meta.is_file() {
            return Err(Status::data_loss(format!(
                "{rel}: unreadable: not a regular file"
            )));
        }
        let total = meta.len();
        if max_bytes > 0 && total > max_bytes {
            return Err(Status::resource_exhausted(format!(
                "{rel}: {total} bytes, over the job's mesh size cap of {max_bytes}"
            )));
        }
        // Streamed from the file a chunk at a time: a large mesh is never held here whole.
        let (tx, rx) = tokio::sync::mpsc::channel(2);
        let metrics = self.metrics.clone();
        tokio::spawn(async move {
            use tokio::io::AsyncReadExt;
            let mut first = true;
            loop {
                let mut buf = vec![0u8; CHUNK];
                let n = match file.read(&mut buf).await {
                    Ok(n) => n,
                    Err(e) => {
                        let _ = tx
                            .send(Err(Status::data_loss(format!("{rel}: unreadable: {e}"))))
                            .await;
                        return;
                    }
                };
                if n == 0 && !first {
                    return;
                }
                buf.truncate(n);
                let chunk = pb::MeshChunk {
                    data: buf,
                    total_bytes: if first { total } else { 0 },
                };
                first = false;
                metrics.rpc(chunk.encoded_len());
                metrics.mesh_served(n);
                if tx.send(Ok(chunk)).await.is_err() || n == 0 {
                    return;
                }
            }
        });
        Ok(Response::new(Box::pin(
            tokio_stream::wrappers::ReceiverStream::new(rx),
        )))
    }

    async fn status(
        &self,
        req: Request<pb::StatusRequest>,
    ) -> Result<Response<pb::StatusResponse>, Status> {
        let r = req.into_inner();
        RequestLimits::check(self.limits.other, "status", &r)?;
        let limit = match (r.all_failures, r.failures_limit) {
            (true, _) => None,
            (false, 0) => Some(DEFAULT_FAILURES_LISTED),
            (false, n) => Some(n as usize),
        };
        let page = Page {
            offset: r.list_offset as usize,
            limit: match r.list_limit {
                0 => DEFAULT_LISTED,
                n => n as usize,
            },
        };
        // Only the audits of the completions: cloning their failure lists on every poll would
        // cost as much as the failures the status is bounded to avoid.
        let (s, output, (failures, counts), (audit, audits, audits_total)) = self
            .with(|c| {
                Ok((
                    c.status_page(now_ms(), page),
                    c.spec().output.clone(),
                    c.failures(limit),
                    c.audits(page),
                ))
            })
            .await?;
        let (rpc_bytes, mesh_bytes_served) = self.metrics.carried();
        let mut resp = pb::StatusResponse {
            shards_total: s.shards_total,
            pending: s.pending,
            leased: s.leased,
            done: s.done,
            quarantined: s.quarantined,
            objects_total: s.objects_total,
            objects_done: s.objects_done,
            objects_failed: s.objects_failed,
            objects_per_sec: s.objects_per_sec,
            eta_secs: s.eta_secs.unwrap_or(-1.0),
            // Finished once the run's record is written too: whoever sees `finished` finds
            // the manifest (a record being written holds the lock, so it is not yet).
            finished: s.finished && self.record.try_lock().is_ok_and(|r| r.written),
            workers: s
                .workers
                .iter()
                .map(|w| pb::WorkerStatus {
                    id: w.id.clone(),
                    name: w.name.clone(),
                    threads: w.threads,
                    last_seen_unix_ms: w.last_seen_ms,
                    shards_done: w.shards_done,
                    faults: w.faults,
                    last_fault: w.last_fault.clone(),
                    fenced_until_unix_ms: w.fenced_until_ms,
                })
                .collect(),
            quarantine: s
                .quarantine
                .iter()
                .map(|(k, e)| pb::QuarantinedShard {
                    shard: *k,
                    errors: e.clone(),
                })
                .collect(),
            output,
            failures,
            failure_counts: counts
                .into_iter()
                .map(|(kind, count)| pb::FailureCount { kind, count })
                .collect(),
            audit,
            workers_total: s.workers_total,
            shard_audits_total: audits_total,
            shard_audits: audits
                .iter()
                .map(|(k, a)| pb::ShardAudit {
                    shard: *k,
                    audit: Some(*a),
                })
                .collect(),
            lists_trimmed: false,
            mesh_bytes_served,
            rpc_bytes,
        };
        // Every failure was asked for by name (`--all-failures`, a failures file): that list
        // is sent whole, however large.
        if !r.all_failures {
            fit_status(&mut resp, STATUS_BYTES);
        }
        Ok(Response::new(resp))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::catalog::Catalog;
    use crate::jobs::JobSpec;

    fn spec() -> JobSpec {
        JobSpec {
            params_json: "{}".into(),
            params_sha256: "p".into(),
            seed: 0,
            shard_size: 8,
            lease_ms: 60_000,
            max_attempts: 3,
            speculate: false,
            output: "/out".into(),
            max_mesh_bytes: 1000,
            object_timeout_ms: 0,
            max_lease_ms: 0,
        }
    }

    async fn fetch(
        svc: &FarmService,
        worker: &str,
        lease: &crate::jobs::Lease,
        object: &str,
    ) -> Result<Vec<u8>, Status> {
        let mut stream = svc
            .fetch_mesh(Request::new(pb::FetchMeshRequest {
                worker_id: worker.into(),
                object_id: object.into(),
                shard: lease.shard,
                attempt: lease.attempt,
                lease_secret: lease.secret.clone(),
            }))
            .await?
            .into_inner();
        let mut out = Vec::new();
        use tokio_stream::StreamExt;
        while let Some(chunk) = stream.next().await {
            out.extend(chunk?.data);
        }
        Ok(out)
    }

    #[tokio::test]
    async fn fetch_mesh_tells_missing_unreadable_too_large_and_unleased_apart() {
        let dir = tempfile::tempdir().unwrap();
        let root = dir.path().join("meshes");
        std::fs::create_dir_all(&root).unwrap();
        for name in ["ok", "gone", "dir", "big"] {
            std::fs::write(root.join(format!("{name}.obj")), "v 0 0 0").unwrap();
        }
        let catalog = Catalog::scan(&root).unwrap();
        let id = |name: &str| crate::catalog::object_id(&format!("{name}.obj"));
        let mut c =
            Coordinator::open(&dir.path().join("s.redb"), spec(), catalog, now_ms()).unwrap();
        let w = c.register("w", 1, now_ms()).unwrap();
        let other = c.register("other", 1, now_ms()).unwrap();
        let LeaseOutcome::Lease(l) = c.lease(&w, now_ms()).unwrap() else {
            panic!("no lease")
        };
        let svc = FarmService::new(
            Arc::new(Mutex::new(c)),
            Arc::new(Metrics::new()),
            Arc::new(crate::commit::Nowhere),
        );
        // Changed after the scan: removed, made a directory, grown past the cap.
        std::fs::remove_file(root.join("gone.obj")).unwrap();
        std::fs::remove_file(root.join("dir.obj")).unwrap();
        std::fs::create_dir(root.join("dir.obj")).unwrap();
        std::fs::write(root.join("big.obj"), vec![b' '; 2000]).unwrap();

        assert_eq!(fetch(&svc, &w, &l, &id("ok")).await.unwrap(), b"v 0 0 0");
        let code = |r: Result<Vec<u8>, Status>| r.unwrap_err().code();
        assert_eq!(
            code(fetch(&svc, &w, &l, &id("gone")).await),
            tonic::Code::NotFound
        );
        assert_eq!(
            code(fetch(&svc, &w, &l, &id("dir")).await),
            tonic::Code::DataLoss
        );
        assert_eq!(
            code(fetch(&svc, &w, &l, &id("big")).await),
            tonic::Code::ResourceExhausted
        );
        // Another worker, with the lease's secret it could not have had from the status.
        assert_eq!(
            code(fetch(&svc, &other, &l, &id("ok")).await),
            tonic::Code::Unauthenticated
        );
        // A link swapped in after the scan, leading out of the root.
        let outside = dir.path().join("secret.obj");
        std::fs::write(&outside, "v 1 1 1").unwrap();
        std::fs::remove_file(root.join("ok.obj")).unwrap();
        std::os::unix::fs::symlink(&outside, root.join("ok.obj")).unwrap();
        assert_eq!(
            code(fetch(&svc, &w, &l, &id("ok")).await),
            tonic::Code::PermissionDenied
        );
    }

    #[test]
    fn a_status_with_long_lists_is_cut_to_its_budget_and_says_so() {
        use prost::Message;
        let long = "x".repeat(MAX_REASON_BYTES);
        let mut s = pb::StatusResponse {
            shards_total: 1_000_000,
            workers: (0..100)
                .map(|i| pb::WorkerStatus {
                    id: format!("w-{i}"),
                    name: "n".repeat(MAX_NAME_BYTES),
                    last_fault: long.clone(),
                    ..Default::default()
                })
                .collect(),
            quarantine: (0..100)
                .map(|k| pb::QuarantinedShard {
                    shard: k,
                    errors: vec![long.clone(); 16],
                })
                .collect(),
            failures: (0..20)
                .map(|_| pb::ObjectFailure {
                    reason: long.clone(),
                    ..Default::default()
                })
                .collect(),
            shard_audits: (0..100)
                .map(|k| pb::ShardAudit {
                    shard: k,
                    audit: Some(pb::LabelAudit::default()),
                })
                .collect(),
            ..Default::default()
        };
        assert!(
            s.encoded_len() > 10 * STATUS_BYTES,
            "the lists start far over"
        );
        fit_status(&mut s, STATUS_BYTES);
        let n = s.encoded_len();
        assert!(n <= STATUS_BYTES, "{n} bytes");
        // Cut to the budget, not far below it: the largest lists lost the most.
        assert!(n > STATUS_BYTES - 20_000, "{n} bytes");
        assert!(s.lists_trimmed);
        assert_eq!(s.shards_total, 1_000_000, "the counts stay");
        assert!(!s.quarantine.is_empty() && s.quarantine.len() < 100);
        // Items go from the ends: what stays is the start of each list.
        assert_eq!(s.quarantine[0].shard, 0);
        let mut small = pb::StatusResponse {
            workers: vec![pb::WorkerStatus::default(); 3],
            ..Default::default()
        };
        fit_status(&mut small, STATUS_BYTES);
        assert!(!small.lists_trimmed);
        assert_eq!(small.workers.len(), 3);
    }

    #[test]
    fn tokens_match_only_when_equal() {
        assert!(same_token("s3cret", "s3cret"));
        assert!(!same_token("s3cret", "s3creT"));
        assert!(!same_token("s3cre", "s3cret"));
        assert!(!same_token("", "s3cret"));
    }
}
