//! The gRPC face of the coordinator: the `uop.farm.v1.Farm` service, auth, health, metrics.

use crate::catalog::CatalogEntry;
use crate::commit::{self, CommitStore};
use crate::error::CoordinatorError;
use crate::jobs::{Completion, Coordinator, LeaseOutcome};
use crate::metrics::Metrics;
use std::collections::HashMap;
use std::pin::Pin;
use std::sync::{Arc, Mutex};
use std::time::{SystemTime, UNIX_EPOCH};
use tokio_stream::Stream;
use tonic::{Request, Response, Status};
use uop_proto::farm::v1 as pb;
use uop_proto::farm::v1::farm_server::Farm;

pub fn now_ms() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_millis() as u64)
        .unwrap_or(0)
}

/// Bytes per streamed mesh chunk: well under gRPC's default 4 MiB message limit.
const CHUNK: usize = 1 << 20;

pub struct FarmService {
    pub(crate) inner: Arc<Mutex<Coordinator>>,
    pub(crate) metrics: Arc<Metrics>,
    by_id: HashMap<String, CatalogEntry>,
    /// The output, to check completions against and to write the manifest to.
    commits: Arc<dyn CommitStore>,
}

impl FarmService {
    /// The service over a job; `commits` reaches the output the job writes to.
    pub fn new(
        inner: Arc<Mutex<Coordinator>>,
        metrics: Arc<Metrics>,
        commits: Arc<dyn CommitStore>,
    ) -> Self {
        let by_id = match inner.lock() {
            Ok(c) => c
                .catalog()
                .entries
                .iter()
                .map(|e| (e.object_id.clone(), e.clone()))
                .collect(),
            Err(_) => HashMap::new(),
        };
        Self {
            inner,
            metrics,
            by_id,
            commits,
        }
    }

    /// Writes the manifest from the committed records (once the run is finished); a failure is
    /// logged, and the next start of a finished job tries again.
    pub async fn write_manifest(&self) {
        let commits = self.commits.clone();
        let shards = match self.with(|c| Ok(c.committed(|k| commits.shard_name(k)))) {
            Ok(s) => s,
            Err(e) => {
                tracing::error!("manifest not written: {}", e.message());
                return;
            }
        };
        let n = shards.len();
        match self.commits.write_manifest(shards).await {
            Ok(at) => tracing::info!(
                shards = n,
                "manifest of the committed shards written to {at}"
            ),
            Err(e) => tracing::error!("manifest not written: {e}"),
        }
    }

    /// Whether every shard is done or quarantined.
    pub fn finished(&self) -> bool {
        self.inner.lock().map(|c| c.finished()).unwrap_or(false)
    }

    /// Checks a completion against the stored object, then records it. Returns whether the
    /// run is now finished.
    async fn commit(
        &self,
        worker: &str,
        shard: u32,
        attempt: u32,
        completion: Completion,
    ) -> Result<bool, Status> {
        // A stale attempt is refused before its object is read (a hash of a large shard).
        self.with(|c| c.check_current(worker, shard, attempt, now_ms()))?;
        let name = self.commits.shard_name(shard);
        let not_committed =
            |reason: String| to_status(CoordinatorError::NotCommitted { shard, reason });
        let stored = self
            .commits
            .stat(&name)
            .await
            .map_err(|e| not_committed(format!("the stored shard cannot be read: {e}")))?;
        commit::check(&completion, &self.commits.location(&name), &stored)
            .map_err(not_committed)?;
        self.with(|c| {
            c.complete(worker, shard, attempt, completion, now_ms())?;
            Ok(c.finished())
        })
    }

    fn with<T>(
        &self,
        f: impl FnOnce(&mut Coordinator) -> Result<T, CoordinatorError>,
    ) -> Result<T, Status> {
        let mut c = self
            .inner
            .lock()
            .map_err(|_| Status::internal("coordinator state poisoned"))?;
        let r = f(&mut c).map_err(to_status);
        self.metrics.update(&c.status(now_ms()));
        r
    }
}

fn to_status(e: CoordinatorError) -> Status {
    match &e {
        CoordinatorError::StaleLease { .. } | CoordinatorError::NotCommitted { .. } => {
            Status::failed_precondition(e.to_string())
        }
        CoordinatorError::UnknownWorker(_) => Status::not_found(e.to_string()),
        CoordinatorError::UnknownShard(_) => Status::invalid_argument(e.to_string()),
        _ => Status::internal(e.to_string()),
    }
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
        let r = req.into_inner();
        let (id, job) = self.with(|c| {
            let id = c.register(&r.name, r.threads, now_ms())?;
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
                },
            ))
        })?;
        tracing::info!(worker = %id, threads = r.threads, "worker registered");
        Ok(Response::new(pb::RegisterResponse {
            worker_id: id,
            job: Some(job),
        }))
    }

    async fn lease(
        &self,
        req: Request<pb::LeaseRequest>,
    ) -> Result<Response<pb::LeaseResponse>, Status> {
        let r = req.into_inner();
        let outcome = self.with(|c| c.lease(&r.worker_id, now_ms()))?;
        let resp = match outcome {
            LeaseOutcome::Lease(l) => {
                tracing::info!(worker = %r.worker_id, shard = l.shard, attempt = l.attempt, duplicate = l.duplicate, "leased");
                pb::LeaseResponse {
                    outcome: pb::lease_response::Outcome::Leased as i32,
                    shard: l.shard,
                    attempt: l.attempt,
                    deadline_unix_ms: l.deadline_ms,
                    objects: l
                        .objects
                        .into_iter()
                        .map(|e| pb::CatalogObject {
                            object_id: e.object_id,
                            rel_path: e.rel_path,
                            source: e.source,
                            bytes: e.bytes,
                        })
                        .collect(),
                    duplicate: l.duplicate,
                    retry_after_ms: 0,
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
        Ok(Response::new(resp))
    }

    async fn renew(
        &self,
        req: Request<pb::RenewRequest>,
    ) -> Result<Response<pb::RenewResponse>, Status> {
        let r = req.into_inner();
        let deadline = self.with(|c| c.renew(&r.worker_id, r.shard, r.attempt, now_ms()))?;
        Ok(Response::new(pb::RenewResponse {
            deadline_unix_ms: deadline,
        }))
    }

    async fn complete(
        &self,
        req: Request<pb::CompleteRequest>,
    ) -> Result<Response<pb::CompleteResponse>, Status> {
        let r = req.into_inner();
        let completion = Completion {
            location: r.location,
            sha256: r.sha256,
            bytes: r.bytes,
            objects: r.objects,
            views: r.views,
            failures: r.failures,
            etag: r.etag,
            generator_version: r.generator_version,
            audit: r.audit.map(Into::into),
        };
        let failed = completion.failures.len();
        let finished = self
            .commit(&r.worker_id, r.shard, r.attempt, completion)
            .await
            .inspect_err(|s| {
                tracing::warn!(worker = %r.worker_id, shard = r.shard, attempt = r.attempt, "completion refused: {}", s.message())
            })?;
        tracing::info!(worker = %r.worker_id, shard = r.shard, attempt = r.attempt, failed, "shard committed");
        if finished {
            self.write_manifest().await;
        }
        Ok(Response::new(pb::CompleteResponse {}))
    }

    async fn release(
        &self,
        req: Request<pb::ReleaseRequest>,
    ) -> Result<Response<pb::ReleaseResponse>, Status> {
        let r = req.into_inner();
        self.with(|c| c.release(&r.worker_id, r.shard, r.attempt, now_ms()))?;
        tracing::info!(worker = %r.worker_id, shard = r.shard, "lease released");
        Ok(Response::new(pb::ReleaseResponse {}))
    }

    async fn fail(
        &self,
        req: Request<pb::FailRequest>,
    ) -> Result<Response<pb::FailResponse>, Status> {
        let r = req.into_inner();
        self.with(|c| c.fail(&r.worker_id, r.shard, r.attempt, &r.error, now_ms()))?;
        tracing::warn!(worker = %r.worker_id, shard = r.shard, error = %r.error, "shard failed");
        Ok(Response::new(pb::FailResponse {}))
    }

    type FetchMeshStream = MeshStream;

    async fn fetch_mesh(
        &self,
        req: Request<pb::FetchMeshRequest>,
    ) -> Result<Response<MeshStream>, Status> {
        let r = req.into_inner();
        let entry = self.by_id.get(&r.object_id).ok_or_else(|| {
            Status::not_found(format!("no object {} in the catalog", r.object_id))
        })?;
        let path = self
            .inner
            .lock()
            .map_err(|_| Status::internal("coordinator state poisoned"))?
            .catalog()
            .path_of(entry);
        let bytes = tokio::fs::read(&path)
            .await
            .map_err(|e| Status::not_found(format!("{}: {e}", entry.rel_path)))?;
        let total = bytes.len() as u64;
        let chunks: Vec<Result<pb::MeshChunk, Status>> = if bytes.is_empty() {
            vec![Ok(pb::MeshChunk {
                data: Vec::new(),
                total_bytes: 0,
            })]
        } else {
            bytes
                .chunks(CHUNK)
                .enumerate()
                .map(|(i, c)| {
                    Ok(pb::MeshChunk {
                        data: c.to_vec(),
                        total_bytes: if i == 0 { total } else { 0 },
                    })
                })
                .collect()
        };
        Ok(Response::new(Box::pin(tokio_stream::iter(chunks))))
    }

    async fn status(
        &self,
        _req: Request<pb::StatusRequest>,
    ) -> Result<Response<pb::StatusResponse>, Status> {
        let (s, output, completions) =
            self.with(|c| Ok((c.status(now_ms()), c.spec().output.clone(), c.completions())))?;
        Ok(Response::new(pb::StatusResponse {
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
            finished: s.finished,
            workers: s
                .workers
                .iter()
                .map(|w| pb::WorkerStatus {
                    id: w.id.clone(),
                    name: w.name.clone(),
                    threads: w.threads,
                    last_seen_unix_ms: w.last_seen_ms,
                    shards_done: w.shards_done,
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
            failures: completions
                .iter()
                .flat_map(|(_, c)| c.failures.iter().cloned())
                .collect(),
            audit: uop_proto::audit::AuditCounts::sum(
                completions.iter().filter_map(|(_, c)| c.audit.as_ref()),
            )
            .map(Into::into),
            shard_audits: completions
                .iter()
                .filter_map(|(k, c)| {
                    c.audit.map(|a| pb::ShardAudit {
                        shard: *k,
                        audit: Some(a.into()),
                    })
                })
                .collect(),
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::same_token;

    #[test]
    fn tokens_match_only_when_equal() {
        assert!(same_token("s3cret", "s3cret"));
        assert!(!same_token("s3cret", "s3creT"));
        assert!(!same_token("s3cre", "s3cret"));
        assert!(!same_token("", "s3cret"));
    }
}
