//! Prometheus metrics of the run, served as text on `/metrics`.

use crate::jobs::Status;
use prometheus_client::encoding::text::encode;
use prometheus_client::metrics::counter::Counter;
use prometheus_client::metrics::family::Family;
use prometheus_client::metrics::gauge::Gauge;
use prometheus_client::registry::Registry;
use std::sync::atomic::AtomicU64;

/// The `state` label of the `uop_shards` gauge.
#[derive(Clone, Debug, Hash, PartialEq, Eq, prometheus_client::encoding::EncodeLabelSet)]
pub struct StateLabel {
    /// `pending`, `leased`, `done` or `quarantined`.
    pub state: String,
}

/// The run's Prometheus gauges: shards by state, objects, workers, rate and ETA.
pub struct Metrics {
    registry: Registry,
    shards: Family<StateLabel, Gauge>,
    objects_total: Gauge,
    objects_done: Gauge,
    objects_failed: Gauge,
    workers: Gauge,
    rate: Gauge<f64, AtomicU64>,
    eta: Gauge<f64, AtomicU64>,
    rpc_bytes: Counter,
    mesh_bytes: Counter,
}

impl std::fmt::Debug for Metrics {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Metrics").finish_non_exhaustive()
    }
}

impl Default for Metrics {
    fn default() -> Self {
        Self::new()
    }
}

impl Metrics {
    /// The gauges, registered under the `uop` prefix.
    pub fn new() -> Self {
        let mut registry = Registry::with_prefix("uop");
        let shards = Family::<StateLabel, Gauge>::default();
        registry.register(
            "shards",
            "Shards by state (pending, leased, done, quarantined)",
            shards.clone(),
        );
        let objects_total = Gauge::default();
        registry.register(
            "objects_total",
            "Objects in the catalog",
            objects_total.clone(),
        );
        let objects_done = Gauge::default();
        registry.register(
            "objects_done",
            "Objects in committed shards",
            objects_done.clone(),
        );
        let objects_failed = Gauge::default();
        registry.register(
            "objects_failed",
            "Objects that could not be labelled (bad meshes)",
            objects_failed.clone(),
        );
        let workers = Gauge::default();
        registry.register("workers", "Workers that have registered", workers.clone());
        let rate = Gauge::<f64, AtomicU64>::default();
        registry.register(
            "objects_per_second",
            "Objects committed per second since this coordinator started",
            rate.clone(),
        );
        let eta = Gauge::<f64, AtomicU64>::default();
        registry.register(
            "eta_seconds",
            "Estimated seconds to finish (-1 unknown)",
            eta.clone(),
        );
        // What the coordinator carries, to tell a catalog it serves from one the workers read
        // from an object store themselves (issue 27: bytes through the coordinator per object).
        let rpc_bytes = Counter::default();
        registry.register(
            "rpc_bytes",
            "Encoded bytes of the workers' calls and answers (mesh chunks included, Status not)",
            rpc_bytes.clone(),
        );
        let mesh_bytes = Counter::default();
        registry.register(
            "mesh_bytes_served",
            "Mesh bytes served to workers by FetchMesh (none for an object-store catalog)",
            mesh_bytes.clone(),
        );
        Self {
            registry,
            rpc_bytes,
            mesh_bytes,
            shards,
            objects_total,
            objects_done,
            objects_failed,
            workers,
            rate,
            eta,
        }
    }

    /// Sets every gauge from a status snapshot.
    pub fn update(&self, s: &Status) {
        for (state, n) in [
            ("pending", s.pending),
            ("leased", s.leased),
            ("done", s.done),
            ("quarantined", s.quarantined),
        ] {
            self.shards
                .get_or_create(&StateLabel {
                    state: state.into(),
                })
                .set(n as i64);
        }
        self.objects_total.set(s.objects_total as i64);
        self.objects_done.set(s.objects_done as i64);
        self.objects_failed.set(s.objects_failed as i64);
        self.workers.set(s.workers_total as i64);
        self.rate.set(s.objects_per_sec);
        self.eta.set(s.eta_secs.unwrap_or(-1.0));
    }

    /// Counts `n` encoded bytes of a worker's call or of its answer.
    pub fn rpc(&self, n: usize) {
        self.rpc_bytes.inc_by(n as u64);
    }

    /// Counts `n` mesh bytes served (they are in [`Metrics::rpc`]'s count too).
    pub fn mesh_served(&self, n: usize) {
        self.mesh_bytes.inc_by(n as u64);
    }

    /// Worker RPC bytes and mesh bytes served since this process started.
    pub fn carried(&self) -> (u64, u64) {
        (self.rpc_bytes.get(), self.mesh_bytes.get())
    }

    /// The metrics in the Prometheus text format.
    pub fn render(&self) -> String {
        let mut out = String::new();
        let _ = encode(&mut out, &self.registry);
        out
    }
}
