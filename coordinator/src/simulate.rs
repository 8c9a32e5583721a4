//! A coordinator under the load of a large farm, on one machine: the real coordinator (its
//! gRPC server over loopback, its redb state on disk, group commit, every check a completion
//! goes through) driven by simulated workers that register, lease, renew and complete without
//! labelling anything (`uop bench coordinator`).
//!
//! What is simulated is only what the coordinator does not see: the catalog's meshes are made
//! up (no file is read; a simulated worker fetches none), and the output is [`SimOutput`], a
//! store that holds whatever the workers say they wrote: `stat` answers at once with the size
//! and checksum a simulated shard has, so that what is measured is the coordinator, not a
//! disk full of shard files. Everything else a completion must pass (the lease's secret, its
//! attempt, the summary against the shard's plan, size and checksum against the stored
//! object) is checked as in a real run.

use crate::commit::{CommitStore, ManifestError, RunRecord, StatError, StoredObject};
use crate::group_commit::GroupTally;
use crate::jobs::{Coordinator, JobSpec};
use crate::server::{Bound, ServeConfig};
use prost::Message;
use sha2::{Digest, Sha256};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use tonic::transport::{Channel, Endpoint};
use uop_proto::farm::v1 as pb;
use uop_proto::farm::v1::farm_client::FarmClient;

/// What to simulate.
#[derive(Debug, Clone)]
pub struct SimConfig {
    /// Shards in the job.
    pub shards: u32,
    /// Simulated workers, each with its own connection.
    pub workers: u32,
    /// Objects per shard.
    pub shard_size: usize,
    /// Where the job state goes (a fresh directory: an existing state is refused).
    pub state_dir: PathBuf,
    /// Renewals per shard (a real worker renews every third of a lease).
    pub renewals: u32,
    /// Stop after this long, even if shards are left (0: run every shard).
    pub max_secs: u64,
    /// The labelling time a simulated worker spends on each shard (0: none, every worker calls
    /// back to back, and latency is mostly queueing behind the others).
    pub work_ms: u64,
}

/// What was measured.
#[derive(Debug, Clone, serde::Serialize)]
pub struct SimReport {
    /// Shards in the job.
    pub shards: u32,
    /// Simulated workers.
    pub workers: u32,
    /// Objects per shard.
    pub shard_size: usize,
    /// Lease → complete cycles finished.
    pub cycles: u64,
    /// Seconds they took.
    pub secs: f64,
    /// Cycles per second.
    pub cycles_per_s: f64,
    /// Lease latency, median, ms.
    pub p50_lease_ms: f64,
    /// Lease latency, 99th percentile, ms.
    pub p99_lease_ms: f64,
    /// Renew latency, median, ms.
    pub p50_renew_ms: f64,
    /// Renew latency, 99th percentile, ms.
    pub p99_renew_ms: f64,
    /// Complete latency, median, ms.
    pub p50_complete_ms: f64,
    /// Complete latency, 99th percentile, ms.
    pub p99_complete_ms: f64,
    /// The longest Complete, ms: the last one waits for the run's record to be made.
    pub max_complete_ms: f64,
    /// Register latency, median, ms.
    pub p50_register_ms: f64,
    /// Register latency, 99th percentile, ms.
    pub p99_register_ms: f64,
    /// The redb file's size at the end.
    pub state_bytes: u64,
    /// The same per shard.
    pub state_bytes_per_shard: f64,
    /// The file's size per shard once compacted (pages packed, free space given back).
    pub compacted_bytes_per_shard: f64,
    /// Transactions the restarted coordinator's group commit made (the second half).
    pub commit_groups: u64,
    /// Calls' batches per transaction, the same half.
    pub batches_per_group: f64,
    /// The same half's commits: mean and longest time one took, ms, and how many took longer
    /// than `group_commit::SLOW_COMMIT` (20 ms).
    pub mean_commit_ms: f64,
    /// See [`SimReport::mean_commit_ms`].
    pub max_commit_ms: f64,
    /// See [`SimReport::mean_commit_ms`].
    pub slow_commits: u64,
    /// Peak resident memory of the coordinator process (the simulated workers run in another).
    pub peak_rss_bytes: u64,
    /// Of the restart: making the catalog again (a real one reads its list or directory).
    pub restart_catalog_s: f64,
    /// Of the restart: opening the stored job.
    pub restart_open_s: f64,
    /// The restarted coordinator's resident memory once its catalog was made, and once its
    /// job was open (before serving): where a coordinator's memory goes.
    pub restart_rss_catalog_bytes: u64,
    /// See [`SimReport::restart_rss_catalog_bytes`].
    pub restart_rss_open_bytes: u64,
    /// Peak resident memory of the first coordinator (the one killed half-way) and of its
    /// successor: `peak_rss_bytes` is the larger.
    pub first_peak_rss_bytes: u64,
    /// See [`SimReport::first_peak_rss_bytes`].
    pub second_peak_rss_bytes: u64,
    /// The coordinator's resident memory as each tenth of the shards was done (the first
    /// when 0 were, the 6th read from the restarted one): whether memory grows with the
    /// shards committed or jumps.
    pub rss_by_tenth_bytes: Vec<u64>,
    /// Completions refused because another copy of the shard (a speculative duplicate, or the
    /// original a duplicate beat) was committed first.
    pub lost_races: u64,
    /// From starting the killed coordinator's successor to its first answered call.
    pub restart_s: f64,
    /// A default Status answer, encoded, at the end of the run.
    pub status_bytes: u64,
    /// The run's `manifest.json`, as the coordinator wrote it beside its state at the end.
    pub manifest_bytes: u64,
    /// Bytes through the coordinator per object: mesh bytes it served (none here: the
    /// simulated workers fetch nothing) plus every RPC's encoded request and answer, divided
    /// by the objects committed.
    pub rpc_bytes_per_object: f64,
}

/// Why the simulation could not run.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// The coordinator could not open or serve the job.
    #[error("coordinator: {0}")]
    Coordinator(String),
    /// A simulated worker's call failed.
    #[error("simulated worker: {0}")]
    Worker(String),
    /// The state directory.
    #[error("{path}: {source}")]
    Io {
        /// The path.
        path: String,
        /// Why.
        source: std::io::Error,
    },
}

/// Bytes of every simulated shard file.
const SIM_SHARD_BYTES: u64 = 1 << 20;

/// The output of a simulated run: it holds, under each shard's name, the shard a simulated
/// worker would have written (its size and checksum follow from the name), and keeps no
/// record (the record is made as a run's is, and its manifest's size noted in
/// [`MANIFEST_BYTES`]).
#[derive(Debug, Default)]
pub struct SimOutput;

/// The size of the last manifest a simulated run made, in this process (the coordinator's).
static MANIFEST_BYTES: AtomicU64 = AtomicU64::new(0);

/// The checksum a simulated shard file `name` has.
fn sim_sha256(name: &str) -> String {
    hex::encode(Sha256::digest(name.as_bytes()))
}

#[tonic::async_trait]
impl CommitStore for SimOutput {
    fn shard_name(&self, shard: u32) -> String {
        format!("shard-{shard:07}.mcap")
    }
    fn location(&self, name: &str) -> String {
        format!("sim://{name}")
    }
    async fn stat(&self, name: &str) -> Result<StoredObject, StatError> {
        Ok(StoredObject {
            bytes: SIM_SHARD_BYTES,
            sha256: Some(sim_sha256(name)),
            etag: None,
        })
    }
    async fn write_record(&self, record: RunRecord) -> Result<String, ManifestError> {
        // The manifest was made as a run's is (what the benchmark measures); it goes nowhere.
        MANIFEST_BYTES.store(record.manifest.bytes, Ordering::Relaxed);
        Ok(format!(
            "sim:// ({} shards, a {}-byte manifest not kept)",
            record.manifest.totals.total_shards, record.manifest.bytes
        ))
    }
}

/// The list file of `n` made-up meshes under `dir` (written once): the meshes do not exist,
/// and their 97 folders neither, so it costs the coordinator what a list costs, less a stat a
/// line (`uop bench catalog` measures that apart, on real files).
pub fn sim_list(n: usize, dir: &Path) -> Result<PathBuf, SimError> {
    let list = dir.join("sim-meshes.txt");
    if list.exists() {
        return Ok(list);
    }
    let fail =
        |e: std::io::Error| SimError::Coordinator(format!("writing {}: {e}", list.display()));
    let tmp = dir.join("sim-meshes.txt.tmp");
    let mut out = std::io::BufWriter::new(std::fs::File::create(&tmp).map_err(fail)?);
    for i in 0..n {
        use std::io::Write;
        writeln!(out, "sim/{:02}/{i:09}.obj", i % 97).map_err(fail)?;
    }
    use std::io::Write;
    out.flush().map_err(fail)?;
    drop(out);
    std::fs::rename(&tmp, &list).map_err(fail)?;
    Ok(list)
}

/// The job a simulation runs.
pub fn sim_spec(shard_size: usize) -> JobSpec {
    JobSpec {
        params_json: "{}".into(),
        params_sha256: hex::encode(Sha256::digest(b"{}")),
        seed: 0,
        shard_size,
        lease_ms: 120_000,
        max_attempts: 3,
        speculate: true,
        output: "sim://".into(),
        max_mesh_bytes: 0,
        object_timeout_ms: 0,
        max_lease_ms: 0,
    }
}

/// Latencies of one kind of call, microseconds.
#[derive(Debug, Default)]
struct Latencies(Vec<u32>);

impl Latencies {
    fn add(&mut self, d: Duration) {
        self.0.push(d.as_micros().min(u32::MAX as u128) as u32);
    }
    fn percentile_ms(v: &mut [u32], p: f64) -> f64 {
        if v.is_empty() {
            return 0.0;
        }
        v.sort_unstable();
        let i = ((v.len() - 1) as f64 * p).round() as usize;
        v[i] as f64 / 1000.0
    }
}

/// One simulated worker's record of its calls.
#[derive(Debug, Default)]
struct WorkerLog {
    register: Latencies,
    lease: Latencies,
    renew: Latencies,
    complete: Latencies,
    cycles: u64,
    objects: u64,
    rpc_bytes: u64,
    lost_races: u64,
}

/// The coordinator of a simulation, in a process of its own (so that its memory is its own):
/// what [`serve`] prints when it serves, and the process.
struct Child {
    process: std::process::Child,
    /// Its output, past the first line: the group commit's figures come last.
    output: std::io::BufReader<std::process::ChildStdout>,
    addr: std::net::SocketAddr,
    /// Seconds the child took to make the catalog, and to open the job.
    catalog_s: f64,
    open_s: f64,
    /// Its resident memory after the catalog and after the job's opening, bytes.
    rss_catalog: u64,
    rss_open: u64,
}

impl Child {
    /// Starts `command` (a coordinator that [`serve`]s the simulated job) and waits for its
    /// first line.
    fn start(mut command: std::process::Command) -> Result<Child, SimError> {
        use std::io::BufRead;
        let mut process = command
            .stdin(std::process::Stdio::piped())
            .stdout(std::process::Stdio::piped())
            .spawn()
            .map_err(|e| SimError::Coordinator(format!("starting the coordinator: {e}")))?;
        let stdout = process.stdout.take().ok_or_else(|| {
            SimError::Coordinator("the coordinator's output is not readable".into())
        })?;
        let mut line = String::new();
        let mut output = std::io::BufReader::new(stdout);
        output
            .read_line(&mut line)
            .map_err(|e| SimError::Coordinator(format!("reading the coordinator: {e}")))?;
        let field = |name: &str| {
            line.split_whitespace()
                .find_map(|w| w.strip_prefix(name)?.strip_prefix('='))
                .map(str::to_string)
        };
        let addr = field("grpc").and_then(|a| a.parse().ok()).ok_or_else(|| {
            SimError::Coordinator(format!("the coordinator did not serve: {line:?}"))
        })?;
        let secs = |name: &str| field(name).and_then(|v| v.parse().ok()).unwrap_or(0.0);
        Ok(Child {
            addr,
            catalog_s: secs("catalog_s"),
            open_s: secs("open_s"),
            rss_catalog: secs("rss_catalog") as u64,
            rss_open: secs("rss_open") as u64,
            process,
            output,
        })
    }

    /// Its peak resident memory so far, bytes.
    fn peak_rss(&self) -> u64 {
        rss_of(&format!("/proc/{}/status", self.process.id()), "VmHWM:")
    }

    /// Kills it at once (SIGKILL), as a crash would.
    fn kill(mut self) -> Result<(), SimError> {
        let _ = self.process.kill();
        self.wait()
    }

    /// Stops it by closing its input, on which it stops serving and exits; returns the
    /// transactions its group commit made and the calls' batches they held.
    /// Stops it; returns its group commit's figures and the size of the manifest it made.
    fn stop(mut self) -> Result<(GroupTally, u64), SimError> {
        use std::io::BufRead;
        drop(self.process.stdin.take());
        let mut line = String::new();
        let _ = self.output.read_line(&mut line);
        self.wait()?;
        let field = |name: &str| {
            line.split_whitespace()
                .find_map(|w| w.strip_prefix(name)?.strip_prefix('='))
                .and_then(|v| v.parse().ok())
                .unwrap_or(0)
        };
        let tally = GroupTally {
            groups: field("groups"),
            batches: field("batches"),
            commit_us: field("commit_us"),
            commit_us_max: field("commit_us_max"),
            slow_commits: field("slow_commits"),
        };
        Ok((tally, field("manifest_bytes")))
    }

    fn wait(&mut self) -> Result<(), SimError> {
        self.process
            .wait()
            .map_err(|e| SimError::Coordinator(format!("waiting for the coordinator: {e}")))?;
        Ok(())
    }
}

/// Serves the simulated job of `cfg` (creating it when its state is new) on a free loopback
/// port: prints `grpc=ADDR catalog_s=S open_s=S` once serving, and serves until its input
/// closes. The coordinator process of `uop bench coordinator`.
pub async fn serve(cfg: &SimConfig) -> Result<(), SimError> {
    let state = cfg.state_dir.join(STATE_FILE);
    let list = sim_list(cfg.shards as usize * cfg.shard_size, &cfg.state_dir)?;
    let t = Instant::now();
    // As `uop coordinator --list` opens it: read on the first start, from the cache after.
    let (catalog, _) = crate::catalog_cache::open_list(
        &list,
        &crate::catalog_cache::cache_path(&state),
        state.exists(),
    )
    .map_err(|e| SimError::Coordinator(e.to_string()))?;
    let catalog_s = t.elapsed().as_secs_f64();
    let rss_catalog = own_rss().1;
    let t = Instant::now();
    let coordinator = Coordinator::open(
        &state,
        sim_spec(cfg.shard_size),
        catalog,
        crate::clock::now_ms(),
    )
    .map_err(|e| SimError::Coordinator(e.to_string()))?;
    let open_s = t.elapsed().as_secs_f64();
    let rss_open = own_rss().1;
    let (addr, stop, served) = start(coordinator).await?;
    println!(
        "grpc={addr} catalog_s={catalog_s:.3} open_s={open_s:.3} rss_catalog={rss_catalog} rss_open={rss_open}"
    );
    use std::io::Write;
    let _ = std::io::stdout().flush();
    // Until the parent closes its end (or is gone).
    let _ = tokio::task::spawn_blocking(|| {
        use std::io::Read;
        let mut sink = Vec::new();
        let _ = std::io::stdin().read_to_end(&mut sink);
    })
    .await;
    let t = stop_server(stop, served).await?;
    // The parent may have stopped reading: nothing to tell then.
    let _ = writeln!(
        std::io::stdout(),
        "groups={} batches={} commit_us={} commit_us_max={} slow_commits={} manifest_bytes={}",
        t.groups,
        t.batches,
        t.commit_us,
        t.commit_us_max,
        t.slow_commits,
        MANIFEST_BYTES.load(Ordering::Relaxed)
    );
    Ok(())
}

/// The job state's file name in a simulation's state directory.
const STATE_FILE: &str = "coordinator.redb";

/// Runs the simulation; `progress` is told the cycles done so far, about ten times a second.
/// `coordinator` is the command that starts the coordinator process ([`serve`] with `cfg`).
pub async fn run(
    cfg: SimConfig,
    coordinator: impl Fn() -> std::process::Command,
    progress: impl Fn(u64, u32) + Send + Sync,
) -> Result<SimReport, SimError> {
    let io = |path: &Path| {
        let path = path.display().to_string();
        move |source| SimError::Io { path, source }
    };
    std::fs::create_dir_all(&cfg.state_dir).map_err(io(&cfg.state_dir))?;
    let state = cfg.state_dir.join(STATE_FILE);
    if state.exists() {
        return Err(SimError::Io {
            path: state.display().to_string(),
            source: std::io::Error::new(
                std::io::ErrorKind::AlreadyExists,
                "a simulation starts from an empty state directory",
            ),
        });
    }
    // Half the shards, a crash of the coordinator (SIGKILL) and its restart on the same state,
    // timed until a call is answered, then the rest: a restart in the middle of a large job is
    // what an operator meets, and the second half shows the restarted coordinator keeps pace.
    let first = Child::start(coordinator())?;
    let done = Arc::new(AtomicU64::new(0));
    let started = Instant::now();
    let deadline = (cfg.max_secs > 0).then(|| started + Duration::from_secs(cfg.max_secs));
    let half = (cfg.shards as u64).div_ceil(2);
    let tenths = std::sync::Mutex::new(vec![0u64; 11]);
    let sample = |pid: u32, n: u64| {
        let t = (n * 10 / u64::from(cfg.shards.max(1))).min(10) as usize;
        if let Ok(mut v) = tenths.lock() {
            if v[t] == 0 {
                v[t] = rss_of(&format!("/proc/{pid}/status"), "VmRSS:");
            }
        }
    };
    let pid = first.process.id();
    let watched = |n, of| {
        sample(pid, n);
        progress(n, of)
    };
    let mut logs = drive(&cfg, first.addr, &done, deadline, Some(half), &watched).await?;
    let mut secs = started.elapsed().as_secs_f64();
    // The status in the middle of the run, when every list has something in it.
    let mut client = FarmClient::new(connect(first.addr).await?);
    let status = client
        .status(pb::StatusRequest::default())
        .await
        .map_err(|e| SimError::Worker(format!("status: {}", e.message())))?
        .into_inner();
    let status_bytes = status.encoded_len() as u64;
    drop(client);
    let first_peak_rss_bytes = first.peak_rss();
    first.kill()?;

    let t = Instant::now();
    let second = Child::start(coordinator())?;
    let mut client = FarmClient::new(connect(second.addr).await?);
    client
        .status(pb::StatusRequest::default())
        .await
        .map_err(|e| SimError::Worker(format!("status after the restart: {}", e.message())))?;
    let restart_s = t.elapsed().as_secs_f64();
    let (restart_catalog_s, restart_open_s) = (second.catalog_s, second.open_s);
    let (restart_rss_catalog_bytes, restart_rss_open_bytes) = (second.rss_catalog, second.rss_open);
    drop(client);

    let resumed = Instant::now();
    let pid = second.process.id();
    let watched = |n, of| {
        sample(pid, n);
        progress(n, of)
    };
    logs.extend(drive(&cfg, second.addr, &done, deadline, None, &watched).await?);
    secs += resumed.elapsed().as_secs_f64();
    let second_peak_rss_bytes = second.peak_rss();
    let (tally, manifest_bytes) = second.stop()?;
    let state_bytes = std::fs::metadata(&state).map_err(io(&state))?.len();
    let compacted_bytes = {
        let mut s =
            crate::store::Store::open(&state).map_err(|e| SimError::Coordinator(e.to_string()))?;
        s.compact()
            .map_err(|e| SimError::Coordinator(e.to_string()))?;
        drop(s);
        std::fs::metadata(&state).map_err(io(&state))?.len()
    };

    let mut all = WorkerLog::default();
    for l in logs {
        all.register.0.extend(l.register.0);
        all.lease.0.extend(l.lease.0);
        all.renew.0.extend(l.renew.0);
        all.complete.0.extend(l.complete.0);
        all.cycles += l.cycles;
        all.objects += l.objects;
        all.rpc_bytes += l.rpc_bytes;
        all.lost_races += l.lost_races;
    }
    let p = |v: &mut Latencies, q| Latencies::percentile_ms(&mut v.0, q);
    Ok(SimReport {
        shards: cfg.shards,
        workers: cfg.workers,
        shard_size: cfg.shard_size,
        cycles: all.cycles,
        secs,
        cycles_per_s: all.cycles as f64 / secs.max(1e-9),
        p50_lease_ms: p(&mut all.lease, 0.5),
        p99_lease_ms: p(&mut all.lease, 0.99),
        p50_renew_ms: p(&mut all.renew, 0.5),
        p99_renew_ms: p(&mut all.renew, 0.99),
        p50_complete_ms: p(&mut all.complete, 0.5),
        p99_complete_ms: p(&mut all.complete, 0.99),
        max_complete_ms: p(&mut all.complete, 1.0),
        p50_register_ms: p(&mut all.register, 0.5),
        p99_register_ms: p(&mut all.register, 0.99),
        state_bytes,
        state_bytes_per_shard: state_bytes as f64 / cfg.shards.max(1) as f64,
        compacted_bytes_per_shard: compacted_bytes as f64 / cfg.shards.max(1) as f64,
        peak_rss_bytes: first_peak_rss_bytes.max(second_peak_rss_bytes),
        first_peak_rss_bytes,
        second_peak_rss_bytes,
        restart_rss_catalog_bytes,
        restart_rss_open_bytes,
        rss_by_tenth_bytes: tenths.into_inner().unwrap_or_default(),
        lost_races: all.lost_races,
        restart_s,
        restart_catalog_s,
        restart_open_s,
        commit_groups: tally.groups,
        batches_per_group: tally.batches as f64 / tally.groups.max(1) as f64,
        mean_commit_ms: tally.commit_us as f64 / 1e3 / tally.groups.max(1) as f64,
        max_commit_ms: tally.commit_us_max as f64 / 1e3,
        slow_commits: tally.slow_commits,
        status_bytes,
        manifest_bytes,
        rpc_bytes_per_object: all.rpc_bytes as f64 / all.objects.max(1) as f64,
    })
}

/// Runs `cfg.workers` simulated workers against `addr` until the job is finished, the deadline
/// passes, or (with `until`) that many shards are done in all; each finishes the shard it holds
/// before it stops.
async fn drive(
    cfg: &SimConfig,
    addr: std::net::SocketAddr,
    done: &Arc<AtomicU64>,
    deadline: Option<Instant>,
    until: Option<u64>,
    progress: &(impl Fn(u64, u32) + Send),
) -> Result<Vec<WorkerLog>, SimError> {
    let stop = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let mut tasks = Vec::new();
    for w in 0..cfg.workers {
        let (done, stop) = (done.clone(), stop.clone());
        let (renewals, work) = (cfg.renewals, Duration::from_millis(cfg.work_ms));
        let channel = connect(addr).await?;
        tasks.push(tokio::spawn(async move {
            simulated_worker(channel, w, renewals, work, &done, &stop, deadline).await
        }));
    }
    let all = join_all(tasks);
    tokio::pin!(all);
    let mut tick = tokio::time::interval(Duration::from_millis(100));
    loop {
        tokio::select! {
            r = &mut all => {
                progress(done.load(Ordering::Relaxed), cfg.shards);
                return r;
            }
            _ = tick.tick() => {
                let n = done.load(Ordering::Relaxed);
                if until.is_some_and(|u| n >= u) {
                    stop.store(true, Ordering::Relaxed);
                }
                progress(n, cfg.shards);
            }
        }
    }
}

type Served = tokio::task::JoinHandle<Result<GroupTally, crate::server::ServeError>>;

/// Serves `coordinator` on a free loopback port.
async fn start(
    coordinator: Coordinator,
) -> Result<
    (
        std::net::SocketAddr,
        tokio::sync::oneshot::Sender<()>,
        Served,
    ),
    SimError,
> {
    let (bound_tx, bound_rx) = tokio::sync::oneshot::channel::<Bound>();
    let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
    let loopback = std::net::SocketAddr::from(([127, 0, 0, 1], 0));
    let cfg = ServeConfig::plain(loopback, None, Arc::new(SimOutput));
    let groups = Arc::new(std::sync::Mutex::new(GroupTally::default()));
    let counted = groups.clone();
    let served = tokio::spawn(async move {
        crate::server::serve_with(
            coordinator,
            cfg,
            |b| {
                let _ = bound_tx.send(b);
            },
            async move {
                let _ = stopped.await;
            },
            move |stats| {
                if let Ok(mut g) = counted.lock() {
                    *g = stats;
                }
            },
        )
        .await?;
        Ok(groups.lock().map(|g| *g).unwrap_or_default())
    });
    let bound = bound_rx
        .await
        .map_err(|_| SimError::Coordinator("the server did not start".into()))?;
    Ok((bound.grpc, stop, served))
}

async fn stop_server(
    stop: tokio::sync::oneshot::Sender<()>,
    served: Served,
) -> Result<GroupTally, SimError> {
    let _ = stop.send(());
    served
        .await
        .map_err(|e| SimError::Coordinator(e.to_string()))?
        .map_err(|e| SimError::Coordinator(e.to_string()))
}

async fn connect(addr: std::net::SocketAddr) -> Result<Channel, SimError> {
    Endpoint::from_shared(format!("http://{addr}"))
        .map_err(|e| SimError::Worker(e.to_string()))?
        .tcp_nodelay(true)
        .connect()
        .await
        .map_err(|e| SimError::Worker(format!("connecting to {addr}: {e}")))
}

async fn join_all(
    tasks: Vec<tokio::task::JoinHandle<Result<WorkerLog, SimError>>>,
) -> Result<Vec<WorkerLog>, SimError> {
    let mut out = Vec::with_capacity(tasks.len());
    for t in tasks {
        out.push(t.await.map_err(|e| SimError::Worker(e.to_string()))??);
    }
    Ok(out)
}

/// A worker that labels nothing: it leases, renews, and completes each shard with the summary
/// of the shard file a real worker would have written, until the job is finished.
async fn simulated_worker(
    channel: Channel,
    n: u32,
    renewals: u32,
    work: Duration,
    done: &AtomicU64,
    stop: &std::sync::atomic::AtomicBool,
    deadline: Option<Instant>,
) -> Result<WorkerLog, SimError> {
    let mut client = FarmClient::new(channel);
    let mut log = WorkerLog::default();
    let fail = |what: &str, s: tonic::Status| SimError::Worker(format!("{what}: {}", s.message()));
    let t = Instant::now();
    let req = pb::RegisterRequest {
        name: format!("sim-{n}"),
        threads: 1,
        ..Default::default()
    };
    log.rpc_bytes += req.encoded_len() as u64;
    let reg = client
        .register(req)
        .await
        .map_err(|s| fail("register", s))?
        .into_inner();
    log.register.add(t.elapsed());
    log.rpc_bytes += reg.encoded_len() as u64;
    let job = reg.job.unwrap_or_default();
    let worker_id = reg.worker_id;
    loop {
        if deadline.is_some_and(|d| Instant::now() >= d) || stop.load(Ordering::Relaxed) {
            return Ok(log);
        }
        let t = Instant::now();
        let req = pb::LeaseRequest {
            worker_id: worker_id.clone(),
        };
        log.rpc_bytes += req.encoded_len() as u64;
        let l = client
            .lease(req)
            .await
            .map_err(|s| fail("lease", s))?
            .into_inner();
        log.lease.add(t.elapsed());
        log.rpc_bytes += l.encoded_len() as u64;
        match l.outcome() {
            pb::lease_response::Outcome::Finished => return Ok(log),
            pb::lease_response::Outcome::Leased => {}
            _ => {
                tokio::time::sleep(Duration::from_millis(l.retry_after_ms.clamp(10, 1000))).await;
                continue;
            }
        }
        if !work.is_zero() {
            // The labelling this worker does not do: spread over the renewals.
            tokio::time::sleep(work / (renewals + 1)).await;
        }
        for _ in 0..renewals {
            let t = Instant::now();
            let req = pb::RenewRequest {
                worker_id: worker_id.clone(),
                shard: l.shard,
                attempt: l.attempt,
                lease_secret: l.lease_secret.clone(),
                refresh_urls: false,
            };
            log.rpc_bytes += req.encoded_len() as u64;
            let r = client.renew(req).await;
            log.renew.add(t.elapsed());
            if !work.is_zero() {
                tokio::time::sleep(work / (renewals + 1)).await;
            }
            if let Err(s) = r {
                // A duplicate of a straggler may lose its lease to the first completion.
                if s.code() == tonic::Code::FailedPrecondition {
                    break;
                }
                return Err(fail("renew", s));
            }
        }
        let file = SimOutput.shard_name(l.shard);
        let summary = pb::ShardSummary {
            sha256: sim_sha256(&file),
            bytes: SIM_SHARD_BYTES,
            objects: l.objects.len() as u64,
            views: l.objects.len() as u64 * 4,
            object_ids: l.objects.iter().map(|o| o.object_id.clone()).collect(),
            shard_index: l.shard as u64,
            params_sha256: job.params_sha256.clone(),
            generator_version: format!("uop-sim {}", env!("CARGO_PKG_VERSION")),
            audit: Some(pb::LabelAudit {
                planes: 3 * l.objects.len() as u64,
                ..Default::default()
            }),
            file: file.clone(),
        };
        let req = pb::CompleteRequest {
            worker_id: worker_id.clone(),
            shard: l.shard,
            attempt: l.attempt,
            location: SimOutput.location(&file),
            summary: Some(summary),
            lease_secret: l.lease_secret.clone(),
            ..Default::default()
        };
        log.rpc_bytes += req.encoded_len() as u64;
        let t = Instant::now();
        match client.complete(req).await {
            Ok(_) => {
                log.complete.add(t.elapsed());
                log.cycles += 1;
                log.objects += l.objects.len() as u64;
                done.fetch_add(1, Ordering::Relaxed);
            }
            // A speculative duplicate, or the original it beat, lost to the first completion.
            Err(s) if s.code() == tonic::Code::FailedPrecondition => {
                log.complete.add(t.elapsed());
                log.lost_races += 1;
            }
            Err(s) => return Err(fail("complete", s)),
        }
    }
}

/// This process's peak and current resident memory, in bytes (0 where /proc has none).
pub fn own_rss() -> (u64, u64) {
    (
        rss_of("/proc/self/status", "VmHWM:"),
        rss_of("/proc/self/status", "VmRSS:"),
    )
}

/// A field of a `/proc/PID/status` file, in bytes (0 where there is none).
fn rss_of(status: &str, field: &str) -> u64 {
    std::fs::read_to_string(status)
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with(field))
                .and_then(|l| l.split_whitespace().nth(1)?.parse::<u64>().ok())
        })
        .map_or(0, |kib| kib * 1024)
}
