//! The job's state machine as a whole: leases, expiry, restarts, faults, quarantine, commits
//! and status, through the same calls the service makes.

use super::*;
use crate::catalog::{Catalog, CatalogEntry};
use crate::error::{CoordinatorError, StaleReason};
use uop_proto::farm::v1::{CompleteRequest, FailureKind, LabelAudit, ShardSummary};
use uop_proto::rpc::{MAX_NAME_BYTES, MAX_REASON_BYTES};

fn catalog(n: usize) -> Catalog {
    let dir = tempfile::tempdir().unwrap();
    for i in 0..n {
        std::fs::write(dir.path().join(format!("m{i:03}.obj")), "v").unwrap();
    }
    let mut c = Catalog::scan(dir.path()).unwrap();
    c.root = "/meshes".into();
    c
}

pub(crate) fn spec() -> JobSpec {
    JobSpec {
        params_json: "{}".into(),
        params_sha256: "p".into(),
        seed: 0,
        shard_size: 4,
        lease_ms: 1000,
        max_attempts: 3,
        speculate: false,
        output: "/out".into(),
        max_mesh_bytes: 0,
        object_timeout_ms: 0,
        max_lease_ms: 0,
    }
}

/// A worker's report of a four-object shard; [`report`] names the worker, shard and attempt.
fn done() -> CompleteRequest {
    CompleteRequest {
        location: "x".into(),
        summary: Some(ShardSummary {
            file: "shard-x".into(),
            sha256: "s".into(),
            bytes: 1,
            params_sha256: "p".into(),
            ..Default::default()
        }),
        ..Default::default()
    }
}

/// `d` as `worker` reports it for `attempt` of `shard`: a summary that lists no objects gets
/// the shard's planned objects less the failed ones, as a writer would.
fn report(
    c: &Coordinator,
    worker: &str,
    shard: u32,
    attempt: u32,
    mut d: CompleteRequest,
) -> CompleteRequest {
    d.worker_id = worker.to_string();
    d.shard = shard;
    d.attempt = attempt;
    let failed: Vec<String> = d.failures.iter().map(|f| f.object_id.clone()).collect();
    if let Some(s) = &mut d.summary {
        s.shard_index = shard as u64;
        if s.object_ids.is_empty() {
            s.object_ids = c
                .plan()
                .objects(c.catalog(), shard)
                .iter()
                .map(|e| e.object_id.clone())
                .filter(|id| !failed.contains(id))
                .collect();
            s.objects = s.object_ids.len() as u64;
        }
    }
    d
}

fn lease(c: &mut Coordinator, w: &str, t: u64) -> Lease {
    match c.lease(w, t).unwrap() {
        LeaseOutcome::Lease(l) => l,
        other => panic!("expected a lease, got {other:?}"),
    }
}

#[test]
fn shards_are_handed_out_once_and_expire() {
    let dir = tempfile::tempdir().unwrap();
    let mut c = Coordinator::open(&dir.path().join("s.redb"), spec(), catalog(10), 0).unwrap();
    assert_eq!(c.plan().shards, 3);
    let a = c.register("a", 2, 0).unwrap();
    let b = c.register("b", 2, 0).unwrap();
    let l0 = lease(&mut c, &a, 0);
    let l1 = lease(&mut c, &b, 0);
    assert_ne!(l0.shard, l1.shard);
    assert_eq!(l0.objects.len(), 4);
    // a renews, b goes silent: b's shard comes back with a new attempt after the deadline.
    c.renew(&a, l0.shard, l0.attempt, 900).unwrap();
    let l3 = lease(&mut c, &a, 1500);
    assert_eq!((l3.shard, l3.attempt), (l1.shard, 2));
    let l2 = lease(&mut c, &a, 1600);
    assert_eq!(l2.shard, 2);
    // b wakes up: its stale attempt is refused, a's is accepted; then b's again refused.
    assert!(matches!(
        c.complete(report(&c, &b, l1.shard, l1.attempt, done()), 1700),
        Err(CoordinatorError::StaleLease {
            reason: StaleReason::Superseded,
            ..
        })
    ));
    c.complete(report(&c, &a, l3.shard, l3.attempt, done()), 1700)
        .unwrap();
    let e = c
        .complete(report(&c, &b, l1.shard, l1.attempt, done()), 1800)
        .unwrap_err();
    assert!(
        matches!(
            e,
            CoordinatorError::StaleLease {
                reason: StaleReason::Done,
                ..
            }
        ),
        "{e}"
    );
    assert!(e.to_string().contains("already done"), "{e}");
    c.complete(report(&c, &a, l0.shard, l0.attempt, done()), 1800)
        .unwrap();
    c.complete(report(&c, &a, l2.shard, l2.attempt, done()), 1800)
        .unwrap();
    assert_eq!(c.lease(&a, 1900).unwrap(), LeaseOutcome::Finished);
    assert_eq!(c.status(2000).done, 3);
}

#[test]
fn restart_keeps_commits_and_live_leases() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("s.redb");
    let (a, l0, l1) = {
        let mut c = Coordinator::open(&path, spec(), catalog(10), 0).unwrap();
        let a = c.register("a", 1, 0).unwrap();
        let l0 = lease(&mut c, &a, 0);
        c.complete(report(&c, &a, l0.shard, l0.attempt, done()), 10)
            .unwrap();
        let l1 = lease(&mut c, &a, 20);
        (a, l0, l1)
    };
    let mut c = Coordinator::open(&path, spec(), catalog(10), 30).unwrap();
    let s = c.status(30);
    assert_eq!((s.done, s.objects_done), (1, 4));
    // The shard committed before the restart is not this coordinator's throughput.
    assert_eq!((s.objects_per_sec, s.eta_secs), (0.0, None));
    // The live lease survives: the next lease is a new shard, and the old one renews.
    let l2 = lease(&mut c, &a, 40);
    assert!(l2.shard != l0.shard && l2.shard != l1.shard);
    c.renew(&a, l1.shard, l1.attempt, 50).unwrap();
    // The last shard (2 objects) committed 1 s after the restart: 2 objects/s, and the
    // 4 objects of the still leased shard take 2 s more.
    assert_eq!(c.plan().objects(c.catalog(), l2.shard).len(), 2);
    c.complete(report(&c, &a, l2.shard, l2.attempt, done()), 1030)
        .unwrap();
    let s = c.status(1030);
    assert_eq!(s.objects_done, 6);
    assert!((s.objects_per_sec - 2.0).abs() < 1e-9, "{s:?}");
    assert!((s.eta_secs.unwrap() - 2.0).abs() < 1e-9, "{s:?}");
    // Another job's store is refused.
    drop(c);
    let other = JobSpec { seed: 7, ..spec() };
    assert!(matches!(
        Coordinator::open(&path, other, catalog(10), 60),
        Err(CoordinatorError::JobMismatch { .. })
    ));
    // Nor is the same job into another output, or with other rules for failing objects.
    for other in [
        JobSpec {
            output: "/elsewhere".into(),
            ..spec()
        },
        JobSpec {
            max_mesh_bytes: 1,
            ..spec()
        },
        JobSpec {
            object_timeout_ms: 1,
            ..spec()
        },
    ] {
        let e = Coordinator::open(&path, other.clone(), catalog(10), 60).unwrap_err();
        assert!(matches!(e, CoordinatorError::JobMismatch { .. }), "{e}");
        if other.output != spec().output {
            let text = e.to_string();
            assert!(
                text.contains(&spec().output) && text.contains("/elsewhere"),
                "{text}"
            );
        }
    }
    // Operational settings may change.
    let relaxed = JobSpec {
        lease_ms: 99_000,
        max_attempts: 9,
        speculate: !spec().speculate,
        ..spec()
    };
    assert!(Coordinator::open(&path, relaxed, catalog(10), 60).is_ok());
}

#[test]
fn failing_shard_is_quarantined_and_the_run_finishes() {
    let dir = tempfile::tempdir().unwrap();
    let mut c = Coordinator::open(&dir.path().join("s.redb"), spec(), catalog(4), 0).unwrap();
    let a = c.register("a", 1, 0).unwrap();
    for t in 0..3 {
        let l = lease(&mut c, &a, t);
        c.fail(&a, l.shard, l.attempt, "disk full", t).unwrap();
    }
    assert_eq!(c.lease(&a, 10).unwrap(), LeaseOutcome::Finished);
    let s = c.status(10);
    assert_eq!(s.quarantined, 1);
    assert_eq!(s.quarantine[0].1.len(), 3);
}

#[test]
fn release_does_not_count_as_an_attempt_and_speculation_duplicates_stragglers() {
    let dir = tempfile::tempdir().unwrap();
    let spec = JobSpec {
        speculate: true,
        ..spec()
    };
    let mut c = Coordinator::open(&dir.path().join("s.redb"), spec, catalog(8), 0).unwrap();
    let a = c.register("a", 1, 0).unwrap();
    let b = c.register("b", 1, 0).unwrap();
    for _ in 0..5 {
        let l = lease(&mut c, &a, 0);
        c.release(&a, l.shard, l.attempt, 0).unwrap();
    }
    // Shard 0 takes 100 ms: the median. No shard is duplicated before one is known.
    let l0 = lease(&mut c, &a, 0);
    let l1 = lease(&mut c, &b, 0);
    assert_eq!(c.lease(&a, 50).unwrap(), LeaseOutcome::Wait);
    c.complete(report(&c, &a, l0.shard, l0.attempt, done()), 100)
        .unwrap();
    // b's shard, 150 ms old, is not yet 1.5 × the median; at 160 ms it is.
    assert_eq!(c.lease(&a, 150).unwrap(), LeaseOutcome::Wait);
    let dup = lease(&mut c, &a, 161);
    assert!(dup.duplicate && dup.shard == l1.shard && dup.attempt != l1.attempt);
    assert_eq!(c.lease(&a, 170).unwrap(), LeaseOutcome::Wait);
    c.complete(report(&c, &a, dup.shard, dup.attempt, done()), 180)
        .unwrap();
    assert!(matches!(
        c.complete(report(&c, &b, l1.shard, l1.attempt, done()), 190),
        Err(CoordinatorError::StaleLease {
            reason: StaleReason::Done,
            ..
        })
    ));
    assert!(c.finished());
    assert_eq!(c.status(200).quarantined, 0);
}

#[test]
fn a_coordinator_down_for_several_leases_counts_no_attempt() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("s.redb");
    let one_try = JobSpec {
        max_attempts: 1,
        ..spec()
    };
    let (a, l) = {
        let mut c = Coordinator::open(&path, one_try.clone(), catalog(4), 0).unwrap();
        let a = c.register("a", 1, 0).unwrap();
        (a.clone(), lease(&mut c, &a, 0))
    };
    // Down from 0 to 3.5 leases: the lease's grace is capped at one lease, so it ends (its
    // holder saw its own deadline pass long ago), without an attempt counted.
    let mut c = Coordinator::open(&path, one_try, catalog(4), 3500).unwrap();
    let b = c.register("b", 1, 3500).unwrap();
    let again = lease(&mut c, &b, 3600);
    assert_eq!((again.shard, again.attempt), (l.shard, 2));
    assert_eq!(c.shards[l.shard as usize].failed, 0);
    // The lapsed holder's release is refused as stale; the new holder commits.
    assert!(c.release(&a, l.shard, l.attempt, 3700).is_err());
    c.complete(report(&c, &b, again.shard, again.attempt, done()), 4100)
        .unwrap();
    let s = c.status(4100);
    assert_eq!((s.done, s.quarantined), (1, 0));
    // A committed shard's attempt is no longer current.
    assert!(c
        .check_current(&b, again.shard, again.attempt, 4200)
        .is_err());
}

/// The deadline of `worker`'s lease on `shard` as stored (what a restart reads back).
fn deadline(c: &Coordinator, shard: u32, worker: &str) -> Option<u64> {
    c.shards[shard as usize]
        .leases()
        .iter()
        .find(|l| l.worker == worker)
        .map(|l| l.deadline_ms)
}

#[test]
fn a_restart_extends_live_leases_by_the_measured_downtime_capped_at_a_lease() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("s.redb");
    let (a, l) = {
        let mut c = Coordinator::open(&path, spec(), catalog(8), 0).unwrap();
        let a = c.register("a", 1, 0).unwrap();
        let l = lease(&mut c, &a, 0);
        // The ticker's heartbeat: alive at 500, then killed.
        c.tick(500).unwrap();
        (a, l)
    };
    // Back at 800: down 300 ms, so the lease (deadline 1000) runs to 1300, not a fresh lease
    // and a fixed grace from the restart.
    let mut c = Coordinator::open(&path, spec(), catalog(8), 800).unwrap();
    assert_eq!(deadline(&c, l.shard, &a), Some(1300));
    c.check_current(&a, l.shard, l.attempt, 1299).unwrap();
    assert!(c.check_current(&a, l.shard, l.attempt, 1300).is_err());
    c.tick(1000).unwrap();
    drop(c);
    // Down 5 s, five leases: the grace is one lease at most (1300 + 1000), and the lease
    // ends at the first call, uncounted (nobody got through before its deadline).
    let mut c = Coordinator::open(&path, spec(), catalog(8), 6000).unwrap();
    assert_eq!(deadline(&c, l.shard, &a), Some(2300));
    let b = c.register("b", 1, 6000).unwrap();
    let again = lease(&mut c, &b, 6000);
    assert_eq!((again.shard, again.attempt), (l.shard, 2));
    assert_eq!(c.shards[l.shard as usize].failed, 0);
    drop(c);
    // A wall clock set back between two coordinators leaves no lease more than a lease away.
    let c = Coordinator::open(&path, spec(), catalog(8), 100).unwrap();
    assert_eq!(deadline(&c, again.shard, &b), Some(1100));
}

#[test]
fn a_crash_looping_coordinator_still_reclaims_a_dead_workers_lease() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("s.redb");
    let (dead, alive, ld, la) = {
        let mut c = Coordinator::open(&path, spec(), catalog(8), 0).unwrap();
        let (d, a) = (
            c.register("dead", 1, 0).unwrap(),
            c.register("alive", 1, 0).unwrap(),
        );
        let (ld, la) = (lease(&mut c, &d, 0), lease(&mut c, &a, 0));
        (d, a, ld, la)
    };
    // Up 300 ms, down 100 ms, over and over (each restart well within a lease, and within
    // the fixed 15 s grace a restart once added). `dead` never calls again; `alive` renews.
    let mut t = 0;
    let reclaimed = (1..=20).find(|_| {
        t += 400;
        let mut c = Coordinator::open(&path, spec(), catalog(8), t).unwrap();
        for dt in [50, 150, 250] {
            c.renew(&alive, la.shard, la.attempt, t + dt).unwrap();
        }
        c.tick(t + 300).unwrap();
        deadline(&c, ld.shard, &dead).is_none()
    });
    assert!(
        reclaimed.is_some(),
        "the dead worker's lease outlived 20 restarts"
    );
    let c = Coordinator::open(&path, spec(), catalog(8), t + 400).unwrap();
    // Counted against the shard: the coordinator was reachable (alive got through) while the
    // dead worker's lease ran out.
    assert_eq!(c.shards[ld.shard as usize].failed, 1);
    assert!(deadline(&c, la.shard, &alive).is_some());
}

#[test]
fn a_lease_held_past_its_maximum_lifetime_is_refused_and_counted() {
    let dir = tempfile::tempdir().unwrap();
    let capped = JobSpec {
        max_lease_ms: 2500,
        ..spec()
    };
    let mut c = Coordinator::open(&dir.path().join("s.redb"), capped, catalog(8), 0).unwrap();
    let (a, b) = (
        c.register("a", 1, 0).unwrap(),
        c.register("b", 1, 0).unwrap(),
    );
    let (la, lb) = (lease(&mut c, &a, 0), lease(&mut c, &b, 500));
    for t in [900, 1800] {
        c.renew(&a, la.shard, la.attempt, t).unwrap();
        c.renew(&b, lb.shard, lb.attempt, t).unwrap();
    }
    // Renewed in time, but held too long: the renewal is refused and says why.
    let e = c.renew(&a, la.shard, la.attempt, 2500).unwrap_err();
    assert!(
        matches!(
            e,
            CoordinatorError::StaleLease {
                reason: StaleReason::LifetimeReached { max_secs: 3 },
                ..
            }
        ),
        "{e}"
    );
    assert!(e.to_string().contains("maximum lifetime"), "{e}");
    c.renew(&b, lb.shard, lb.attempt, 2700).unwrap();
    // b's ends by time alone too (the ticker), though renewed until 3700.
    c.tick(3000).unwrap();
    for (l, w) in [(&la, &a), (&lb, &b)] {
        let s = &c.shards[l.shard as usize];
        assert_eq!(s.failed, 1, "{:?}", s.errors);
        assert!(s.leases().is_empty());
        let said = s.errors.iter().any(|e| {
            e.contains(&format!("attempt {} on {w}", l.attempt)) && e.contains("maximum lifetime")
        });
        assert!(said, "{:?}", s.errors);
    }
    // The shard goes out again, to a fresh lifetime.
    let again = lease(&mut c, &b, 3100);
    assert!(again.attempt > 1);
    c.renew(&b, again.shard, again.attempt, 4000).unwrap();
    // Without a maximum (0), a renewed lease lives on.
    let dir = tempfile::tempdir().unwrap();
    let mut c = Coordinator::open(&dir.path().join("s.redb"), spec(), catalog(8), 0).unwrap();
    let a = c.register("a", 1, 0).unwrap();
    let l = lease(&mut c, &a, 0);
    for t in (1..100).map(|i| i * 900) {
        c.renew(&a, l.shard, l.attempt, t).unwrap();
    }
}

#[test]
fn a_refused_completion_still_stores_the_expiries_it_made() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("s.redb");
    let (lb, shard_b) = {
        let mut c = Coordinator::open(&path, spec(), catalog(8), 0).unwrap();
        let (a, b) = (
            c.register("a", 1, 0).unwrap(),
            c.register("b", 1, 0).unwrap(),
        );
        let (la, lb) = (lease(&mut c, &a, 0), lease(&mut c, &b, 0));
        c.renew(&a, la.shard, la.attempt, 600).unwrap();
        // b went silent while a got through: at 1100 b's lease has expired, counted. a's
        // completion names an attempt it does not hold and is refused, after the expiry.
        let wrong = report(&c, &a, la.shard, la.attempt + 7, done());
        assert!(matches!(
            c.complete(wrong, 1100),
            Err(CoordinatorError::StaleLease { .. })
        ));
        assert_eq!(c.shards[lb.shard as usize].failed, 1);
        (lb.clone(), lb.shard)
    };
    // What a restart reads back is what the refused call decided.
    let c = Coordinator::open(&path, spec(), catalog(8), 1200).unwrap();
    let s = &c.shards[shard_b as usize];
    assert!(s.leases().is_empty(), "{:?}", s.leases());
    assert_eq!(s.failed, 1, "attempt {}", lb.attempt);
}

#[test]
fn an_expiry_while_no_worker_got_through_counts_no_attempt() {
    let dir = tempfile::tempdir().unwrap();
    let one_try = JobSpec {
        max_attempts: 1,
        ..spec()
    };
    let mut c = Coordinator::open(&dir.path().join("s.redb"), one_try, catalog(8), 0).unwrap();
    let a = c.register("a", 1, 0).unwrap();
    let b = c.register("b", 1, 0).unwrap();
    let la = lease(&mut c, &a, 0);
    let lb = lease(&mut c, &b, 0);
    c.renew(&a, la.shard, la.attempt, 300).unwrap();
    c.renew(&b, lb.shard, lb.attempt, 300).unwrap();
    // The coordinator hears from nobody from 300 to 2500 (two lease times): both leases
    // lapse; the first call after that drops them without counting an attempt.
    let l = lease(&mut c, &a, 2500);
    let s = c.status(2500);
    assert_eq!((s.quarantined, s.leased), (0, 1), "{s:?}");
    assert!(l.shard == la.shard || l.shard == lb.shard);
    for k in [la.shard, lb.shard] {
        assert_eq!(c.shards[k as usize].failed, 0);
    }
    // A worker that goes silent while another keeps renewing is charged: with one
    // attempt allowed, its shard is quarantined.
    let lb2 = lease(&mut c, &b, 2500);
    for t in [2800, 3100, 3400, 3700] {
        c.renew(&a, l.shard, l.attempt, t).unwrap();
    }
    c.renew(&a, l.shard, l.attempt, 4000).unwrap();
    assert_eq!(c.shards[lb2.shard as usize].failed, 1);
    assert_eq!(c.status(4000).quarantined, 1);
}

#[test]
fn committed_shards_are_listed_by_their_writers_summaries() {
    let dir = tempfile::tempdir().unwrap();
    let mut c = Coordinator::open(&dir.path().join("s.redb"), spec(), catalog(6), 0).unwrap();
    let a = c.register("a", 1, 0).unwrap();
    let l = lease(&mut c, &a, 0);
    let bad = l.objects[1].clone();
    // The writer's order, whatever the plan's: the coordinator lists what it was told.
    let written: Vec<String> = l
        .objects
        .iter()
        .rev()
        .filter(|e| e.object_id != bad.object_id)
        .map(|e| e.object_id.clone())
        .collect();
    let summary = ShardSummary {
        file: "shard-00000.mcap".into(),
        objects: 3,
        object_ids: written.clone(),
        params_sha256: "p".into(),
        audit: Some(LabelAudit {
            planes: 7,
            slid: 1,
            disagreements: 1,
            ..Default::default()
        }),
        ..done().summary.unwrap()
    };
    let with_failure = CompleteRequest {
        failures: vec![ObjectFailure {
            object_id: bad.object_id.clone(),
            rel_path: bad.rel_path.clone(),
            reason: "no faces".into(),
            kind: FailureKind::Mesh.into(),
        }],
        summary: Some(summary),
        ..done()
    };
    c.complete(report(&c, &a, l.shard, l.attempt, with_failure), 10)
        .unwrap();
    let expect = c
        .summaries(|_| unreachable!("the summary names its file"))
        .unwrap();
    assert_eq!(expect.len(), 1);
    assert_eq!(expect[0].object_ids, written);
    assert_eq!(expect[0].file, "shard-00000.mcap");
    let (sum, listed, n) = c.audits(Page::ALL);
    assert_eq!(listed, vec![(0, expect[0].audit.unwrap())]);
    assert_eq!((sum, n), (expect[0].audit, 1));
    assert_eq!(c.audits(Page::NONE).1, vec![]);
    // ... and the same after a restart, from the job state.
    drop(c);
    let c = Coordinator::open(&dir.path().join("s.redb"), spec(), catalog(6), 20).unwrap();
    assert_eq!(c.summaries(|_| unreachable!()).unwrap(), expect);
    assert_eq!(c.status(20).objects_failed, 1);
}

#[test]
fn the_run_record_writes_the_manifest_by_file_name_with_its_totals() {
    let dir = tempfile::tempdir().unwrap();
    let mut c = Coordinator::open(&dir.path().join("s.redb"), spec(), catalog(10), 0).unwrap();
    let a = c.register("a", 3, 0).unwrap();
    // Names out of the shards' order, as `shard-{:05}` names are past shard 99,999.
    let names = ["shard-c.mcap", "shard-a.mcap", "shard-b.mcap"];
    for t in 0..3u64 {
        let l = lease(&mut c, &a, t);
        let objects = l.objects.len() as u64;
        let d = CompleteRequest {
            summary: Some(ShardSummary {
                file: names[l.shard as usize].into(),
                objects,
                views: 2 * objects,
                bytes: 100 + l.shard as u64,
                generator_version: "g".into(),
                ..done().summary.unwrap()
            }),
            ..done()
        };
        c.complete(report(&c, &a, l.shard, l.attempt, d), 10 + t)
            .unwrap();
    }
    let path = dir.path().join("manifest.json");
    let record = c.run_record(|_| unreachable!(), &path).unwrap();
    let text = std::fs::read_to_string(&path).unwrap();
    assert_eq!(record.manifest.bytes, text.len() as u64);
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    let files: Vec<&str> = v["shards"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["file"].as_str().unwrap())
        .collect();
    assert_eq!(files, ["shard-a.mcap", "shard-b.mcap", "shard-c.mcap"]);
    // The entries are the commits as listed one by one, in the manifest's order.
    let mut listed = c.summaries(|_| unreachable!()).unwrap();
    listed.sort_by(|x, y| x.file.cmp(&y.file));
    for (entry, s) in v["shards"].as_array().unwrap().iter().zip(&listed) {
        assert_eq!(entry, &serde_json::to_value(s).unwrap());
    }
    let t = &record.manifest.totals;
    assert_eq!(
        (t.total_shards, t.total_objects, t.total_views),
        (3, 10, 20)
    );
    assert_eq!(t.total_bytes, 303);
    assert_eq!(t.generator_version.as_deref(), Some("g"));
    assert_eq!(v["total_objects"], 10);
    assert_eq!(v["params_sha256"], "p");
    // Every object is counted under its source once.
    assert_eq!(record.sources.values().sum::<u64>(), 10);
    // A record made again replaces the file, byte for byte.
    let again = c.run_record(|_| unreachable!(), &path).unwrap();
    assert_eq!(again, record);
    assert_eq!(std::fs::read_to_string(&path).unwrap(), text);
}

#[test]
fn a_completion_must_account_for_exactly_the_shards_objects() {
    let dir = tempfile::tempdir().unwrap();
    let mut c = Coordinator::open(&dir.path().join("s.redb"), spec(), catalog(6), 0).unwrap();
    let a = c.register("a", 1, 0).unwrap();
    let l = lease(&mut c, &a, 0);
    let ids: Vec<String> = l.objects.iter().map(|e| e.object_id.clone()).collect();
    let summary = |ids: Vec<String>| ShardSummary {
        objects: ids.len() as u64,
        object_ids: ids,
        ..done().summary.unwrap()
    };
    let failure = |id: &str, path: &str| ObjectFailure {
        object_id: id.into(),
        rel_path: path.into(),
        reason: "no faces".into(),
        kind: FailureKind::Mesh.into(),
    };
    let with = |ids: Vec<String>, failures: Vec<ObjectFailure>| CompleteRequest {
        summary: Some(summary(ids)),
        failures,
        ..done()
    };
    let refused = [
        // One object neither written nor failed.
        with(ids[..3].to_vec(), vec![]),
        // An object of another shard.
        with(
            ids[..3].to_vec(),
            vec![failure(&c.catalog().entry(5).object_id, "m005.obj")],
        ),
        // Written twice.
        with([ids.clone(), vec![ids[0].clone()]].concat(), vec![]),
        // Written and failed.
        with(ids.clone(), vec![failure(&ids[3], "x")]),
        // Other parameters.
        CompleteRequest {
            summary: Some(ShardSummary {
                params_sha256: "q".into(),
                ..summary(ids.clone())
            }),
            ..done()
        },
    ];
    for r in refused {
        let e = c
            .complete(report(&c, &a, l.shard, l.attempt, r), 10)
            .unwrap_err();
        assert!(matches!(e, CoordinatorError::NotCommitted { .. }), "{e}");
    }
    assert_eq!(c.status(10).done, 0);
    // The failed object's path is the catalog's, not what the worker claimed.
    let ok = with(
        ids[..3].to_vec(),
        vec![failure(&ids[3], "../../etc/passwd")],
    );
    c.complete(report(&c, &a, l.shard, l.attempt, ok), 10)
        .unwrap();
    let (listed, _) = c.failures(None);
    assert_eq!(listed[0].rel_path, l.objects[3].rel_path);
}

#[test]
fn a_completion_without_a_summary_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let mut c = Coordinator::open(&dir.path().join("s.redb"), spec(), catalog(6), 0).unwrap();
    let a = c.register("a", 1, 0).unwrap();
    let l = lease(&mut c, &a, 0);
    let old = CompleteRequest {
        summary: None,
        ..done()
    };
    assert!(matches!(
        c.complete(report(&c, &a, l.shard, l.attempt, old), 10),
        Err(CoordinatorError::NoSummary { shard: 0 })
    ));
    assert_eq!(c.status(10).done, 0);
}

/// A shard's record as the coordinator stored it before completions carried the writer's
/// summary (main at 1c732c9): committed by `w-1`, with one failed object.
fn old_done_record(failed: &CatalogEntry) -> String {
    format!(
        r#"{{"state":"done","attempts":1,"failed":0,"active":[],"completion":[1,"w-1",{{"location":"/out/shard-00000.mcap","sha256":"s","bytes":1,"objects":3,"views":6,"failures":[{{"object_id":"{}","rel_path":"{}","reason":"no faces","kind":"mesh"}}],"etag":"","generator_version":"uop-farm 0.1.0","audit":{{"planes":7,"disagreements":1,"rocked_past_allowance":0,"slid":1,"never_settled":0,"held_but_tips":0,"no_candidate":0}}}},7],"errors":[],"fault_workers":[]}}"#,
        failed.object_id, failed.rel_path
    )
}

/// A record in the JSON layout earlier versions wrote, stored as they stored it.
struct OldJson(String);

impl crate::store::ShardBytes for OldJson {
    fn to_stored(&self) -> Vec<u8> {
        self.0.clone().into_bytes()
    }
    fn from_stored(bytes: &[u8]) -> Result<Self, String> {
        String::from_utf8(bytes.to_vec())
            .map(OldJson)
            .map_err(|e| e.to_string())
    }
}

#[test]
fn state_stored_before_summaries_resumes_with_the_manifest_it_had() {
    let dir = tempfile::tempdir().unwrap();
    let state = dir.path().join("s.redb");
    let cat = catalog(6);
    let plan = crate::plan::ShardPlan::new(&cat, spec().shard_size);
    let objects: Vec<CatalogEntry> = plan.objects(&cat, 0);
    drop(Coordinator::open(&state, spec(), cat.clone(), 0).unwrap());
    {
        // The shard record written as the earlier version wrote it.
        let store = crate::store::Store::open(&state).unwrap();
        let mut b = crate::store::Batch::default();
        b.shard(0, &OldJson(old_done_record(&objects[1])));
        store.commit(b).unwrap();
    }
    let c = Coordinator::open(&state, spec(), cat, 10).unwrap();
    assert_eq!(c.status(10).done, 1);
    assert_eq!(c.status(10).objects_failed, 1);
    let listed = c.summaries(|k| format!("shard-{k:05}.mcap")).unwrap();
    assert_eq!(listed.len(), 1);
    let s = &listed[0];
    assert_eq!(s.file, "shard-00000.mcap");
    assert_eq!((s.shard_index, s.objects, s.views, s.bytes), (0, 3, 6, 1));
    assert_eq!(s.params_sha256, "p");
    assert_eq!(s.generator_version, "uop-farm 0.1.0");
    assert_eq!(s.audit.map(|a| (a.planes, a.slid)), Some((7, 1)));
    // The ids that version listed: the plan's, less the failure.
    let want: Vec<String> = objects
        .iter()
        .filter(|e| e.object_id != objects[1].object_id)
        .map(|e| e.object_id.clone())
        .collect();
    assert_eq!(s.object_ids, want);
}

#[test]
fn worker_faults_fence_the_worker_and_spare_the_shard() {
    let dir = tempfile::tempdir().unwrap();
    let mut c = Coordinator::open(&dir.path().join("s.redb"), spec(), catalog(4), 0).unwrap();
    let bad = c.register(&"x".repeat(5 << 20), 1, 0).unwrap();
    let good = c.register("good", 1, 0).unwrap();
    assert!(c
        .status(0)
        .workers
        .iter()
        .all(|w| w.name.len() <= MAX_NAME_BYTES));
    // Far more faults than max_attempts (3): the shard is never quarantined by one worker.
    let mut t = 0;
    for round in 1..=FENCE_AFTER {
        let l = lease(&mut c, &bad, t);
        c.worker_fault(&bad, l.shard, l.attempt, &"disk full ".repeat(1000), t)
            .unwrap();
        let s = c.status(t);
        assert_eq!((s.pending, s.quarantined), (1, 0), "round {round}");
        t += 10;
    }
    let w = c
        .status(t)
        .workers
        .into_iter()
        .find(|w| w.id == bad)
        .unwrap();
    assert_eq!(w.faults, FENCE_AFTER);
    assert!(w.last_fault.contains("disk full") && w.last_fault.len() <= MAX_REASON_BYTES + 16);
    assert!(w.fenced_until_ms > t, "{w:?}");
    // Fenced: no lease for it; the healthy worker gets the shard and its attempt counts 0
    // failures.
    assert_eq!(c.lease(&bad, t).unwrap(), LeaseOutcome::Wait);
    let l = lease(&mut c, &good, t);
    c.complete(report(&c, &good, l.shard, l.attempt, done()), t + 1)
        .unwrap();
    assert_eq!(c.lease(&bad, t + 2).unwrap(), LeaseOutcome::Finished);
    assert_eq!(c.status(t + 2).quarantined, 0);
}

#[test]
fn a_shard_that_faults_on_max_attempts_different_workers_is_quarantined() {
    let dir = tempfile::tempdir().unwrap();
    let mut c = Coordinator::open(&dir.path().join("s.redb"), spec(), catalog(4), 0).unwrap();
    for (i, name) in ["a", "b", "c"].iter().enumerate() {
        let w = c.register(name, 1, 0).unwrap();
        let l = lease(&mut c, &w, i as u64);
        c.worker_fault(&w, l.shard, l.attempt, "labeller panicked", i as u64)
            .unwrap();
    }
    let s = c.status(10);
    assert_eq!(s.quarantined, 1);
    assert_eq!(s.quarantine[0].1.len(), 3);
    assert!(c.finished());
}

#[test]
fn output_faults_on_any_number_of_workers_never_quarantine_the_shard() {
    let dir = tempfile::tempdir().unwrap();
    let mut c = Coordinator::open(&dir.path().join("s.redb"), spec(), catalog(8), 0).unwrap();
    // Twice max_attempts (3) workers, each (as a restarted container would) under a new id.
    for i in 0..6u64 {
        let w = c.register("unshared", 1, i).unwrap();
        let l = lease(&mut c, &w, i);
        c.output_fault(&w, l.shard, l.attempt, "output: no shard at /out/x", i)
            .unwrap();
        let s = c.status(i);
        assert_eq!((s.pending, s.leased, s.quarantined), (2, 0, 0), "round {i}");
        let me = s.workers.iter().find(|x| x.id == w).unwrap();
        assert_eq!(me.faults, 1);
        assert!(me.last_fault.contains("no shard at /out/x"), "{me:?}");
    }
    let good = c.register("good", 1, 10).unwrap();
    for t in 10..12 {
        let l = lease(&mut c, &good, t);
        // No expiry or failure was counted against the shard, and no worker fault either.
        let rec = &c.shards[l.shard as usize];
        assert_eq!(rec.failed, 0);
        assert!(rec.fault_workers.is_empty() && rec.errors.is_empty());
        c.complete(report(&c, &good, l.shard, l.attempt, done()), t)
            .unwrap();
    }
    let s = c.status(20);
    assert_eq!((s.done, s.quarantined), (2, 0));
    assert!(s.quarantine.is_empty());
}

#[test]
fn meshes_are_served_only_within_a_live_lease() {
    let dir = tempfile::tempdir().unwrap();
    let mut c = Coordinator::open(&dir.path().join("s.redb"), spec(), catalog(10), 0).unwrap();
    let a = c.register("a", 1, 0).unwrap();
    let b = c.register("b", 1, 0).unwrap();
    let l = lease(&mut c, &a, 0);
    let mine = &l.objects[0].object_id;
    let other = &c.plan().objects(c.catalog(), l.shard + 1)[0]
        .object_id
        .clone();
    let (k, n) = (l.shard, l.attempt);
    assert_eq!(
        &c.leased_object(&a, k, n, mine, 10).unwrap().object_id,
        mine
    );
    for (w, shard, attempt, o, t) in [
        (&b, k, n, mine, 10),
        (&a, k, n, other, 10),
        (&a, k + 1, n, other, 10),
        (&a, k, n + 1, mine, 10),
        (&a, k, n, mine, 5000),
        (&a, k, n, &"0".repeat(16), 10),
    ] {
        assert!(
            matches!(
                c.leased_object(w, shard, attempt, o, t),
                Err(CoordinatorError::NotLeased { .. })
            ),
            "{w} {shard} {attempt} {o} at {t}"
        );
    }
    // The lease's secret is its holder's alone: b, knowing a's id, cannot use a's lease.
    c.check_secret(&a, k, n, &l.secret).unwrap();
    let b_secret = match c.lease(&b, 20).unwrap() {
        LeaseOutcome::Lease(lb) => lb.secret,
        other => panic!("{other:?}"),
    };
    for wrong in [b_secret.as_str(), "", "zz", &l.secret[..10]] {
        assert!(
            matches!(
                c.check_secret(&a, k, n, wrong),
                Err(CoordinatorError::WrongSecret { .. })
            ),
            "{wrong}"
        );
    }
    assert!(c.check_secret(&b, k, n, &l.secret).is_err());
    assert!(c.check_secret(&a, k, n + 1, &l.secret).is_err());
}

#[test]
fn status_lists_the_first_failures_and_counts_all_by_kind() {
    let dir = tempfile::tempdir().unwrap();
    let mut c = Coordinator::open(&dir.path().join("s.redb"), spec(), catalog(8), 0).unwrap();
    let a = c.register("a", 1, 0).unwrap();
    for t in 0..2 {
        let l = lease(&mut c, &a, t);
        let failures = l
            .objects
            .iter()
            .enumerate()
            .map(|(i, o)| ObjectFailure {
                object_id: o.object_id.clone(),
                rel_path: o.rel_path.clone(),
                reason: "bad".into(),
                kind: if i == 0 {
                    FailureKind::Timeout
                } else {
                    FailureKind::Unspecified
                }
                .into(),
            })
            .collect();
        let done = CompleteRequest { failures, ..done() };
        c.complete(report(&c, &a, l.shard, l.attempt, done), t)
            .unwrap();
    }
    let (first, counts) = c.failures(Some(3));
    assert_eq!(first.len(), 3);
    assert_eq!(counts.get("timeout"), Some(&2));
    assert_eq!(counts.get("mesh"), Some(&6));
    assert_eq!(c.failures(None).0.len(), 8);
}

#[test]
fn an_object_that_crashes_two_workers_is_isolated_and_its_shard_mates_are_labelled() {
    let dir = tempfile::tempdir().unwrap();
    let mut c = Coordinator::open(&dir.path().join("s.redb"), spec(), catalog(4), 0).unwrap();
    let a = c.register("a", 2, 0).unwrap();
    let b = c.register("b", 2, 0).unwrap();
    let l = lease(&mut c, &a, 0);
    let ids: Vec<String> = l.objects.iter().map(|e| e.object_id.clone()).collect();
    assert!(l.suspects.is_empty());
    // a's process dies with two objects in flight; its successor a2 reports it.
    let a2 = c.register("a", 2, 10).unwrap();
    let in_flight = [ids[1].clone(), ids[2].clone()];
    c.died(&a2, &a, 0, l.attempt, &in_flight, 10).unwrap();
    // The lease went at once (no expiry awaited) and no attempt was charged.
    assert_eq!(c.shards[0].state, super::shard::ShardState::Pending);
    assert_eq!(c.shards[0].failed, 0);
    // b takes it, and both suspects are to be labelled alone.
    let l = lease(&mut c, &b, 20);
    let mut alone: Vec<_> = l.suspects.iter().filter(|(_, i)| i.is_none()).collect();
    alone.sort();
    assert_eq!(alone.len(), 2);
    // b's labeller panics on ids[1], alone: two workers, one crash alone: isolated.
    c.panicked(
        &b,
        0,
        l.attempt,
        &ids[1],
        "the labeller panicked on m.obj: boom",
        30,
    )
    .unwrap();
    let wb = c
        .status(30)
        .workers
        .into_iter()
        .find(|w| w.id == b)
        .unwrap();
    assert_eq!(wb.faults, 0, "not the worker's fault");
    let l = lease(&mut c, &a2, 40);
    let isolated: Vec<_> = l.suspects.iter().filter(|(_, i)| i.is_some()).collect();
    assert_eq!(isolated.len(), 1);
    assert_eq!(isolated[0].0, ids[1]);
    // Only the coordinator decides what crashed: ids[2] reported crashed is refused.
    let claim = |id: &str| ObjectFailure {
        object_id: id.to_string(),
        kind: FailureKind::Crashed.into(),
        reason: "crashed".into(),
        ..Default::default()
    };
    let mut d = done();
    d.failures = vec![claim(&ids[2])];
    let e = c
        .complete(report(&c, &a2, 0, l.attempt, d), 50)
        .unwrap_err();
    assert!(e.to_string().contains("not isolated"), "{e}");
    let mut d = done();
    d.failures = vec![claim(&ids[1])];
    c.complete(report(&c, &a2, 0, l.attempt, d), 50).unwrap();
    let st = c.status(60);
    assert!(st.finished);
    assert_eq!((st.objects_done, st.objects_failed), (4, 1));
    assert_eq!(c.failures(None).1.get("crashed"), Some(&1));
}

#[test]
fn a_lone_worker_isolates_an_object_after_two_crashes_alone_and_crashes_are_bounded() {
    let dir = tempfile::tempdir().unwrap();
    let mut c = Coordinator::open(&dir.path().join("s.redb"), spec(), catalog(4), 0).unwrap();
    let a = c.register("a", 1, 0).unwrap();
    let l = lease(&mut c, &a, 0);
    let id = l.objects[0].object_id.clone();
    c.panicked(&a, 0, l.attempt, &id, "boom", 10).unwrap();
    // Alone, it gets the shard again (no one else would), and the second crash decides.
    let l = lease(&mut c, &a, 20);
    assert_eq!(l.suspects, [(id.clone(), None)]);
    c.panicked(&a, 0, l.attempt, &id, "boom", 30).unwrap();
    let l = lease(&mut c, &a, 40);
    assert!(l.suspects[0].1.is_some(), "{:?}", l.suspects);
    // An object of another shard cannot be blamed.
    let e = c
        .panicked(&a, 0, l.attempt, "not-in-this-shard", "boom", 50)
        .unwrap_err();
    assert!(matches!(e, CoordinatorError::InvalidRequest(_)), "{e}");
    c.release(&a, 0, l.attempt, 55).unwrap();
    // Crashes without end quarantine the shard: every run ends.
    let mut t = 60;
    while c.shards[0].state != super::shard::ShardState::Quarantined {
        let l = lease(&mut c, &a, t);
        let other = l.objects[1 + (t as usize / 10) % 3].object_id.clone();
        c.panicked(&a, 0, l.attempt, &other, "boom", t + 1).unwrap();
        t += 10;
        assert!(t < 10_000, "never quarantined");
    }
    assert!(c.status(t).finished);
}

#[test]
fn a_death_with_nothing_in_flight_is_a_failed_attempt_and_reports_about_no_lease_are_ignored() {
    let dir = tempfile::tempdir().unwrap();
    let mut c = Coordinator::open(&dir.path().join("s.redb"), spec(), catalog(4), 0).unwrap();
    let a = c.register("a", 1, 0).unwrap();
    let l = lease(&mut c, &a, 0);
    let a2 = c.register("a", 1, 10).unwrap();
    c.died(&a2, "never-registered", 0, 1, &[], 10).unwrap();
    c.died(&a2, &a, 0, 7, &[], 10).unwrap();
    assert_eq!(c.shards[0].leases().len(), 1, "nothing dropped");
    c.died(&a2, &a, 0, l.attempt, &[], 10).unwrap();
    assert_eq!(c.shards[0].state, super::shard::ShardState::Pending);
    assert_eq!(c.shards[0].failed, 1);
    // Reported again (a successor that restarted before clearing its journal): counted once.
    c.died(&a2, &a, 0, l.attempt, &[], 20).unwrap();
    assert_eq!(c.shards[0].failed, 1);
}

#[test]
fn the_registry_evicts_long_silent_workers_without_a_lease_and_ids_are_never_reused() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("s.redb");
    let mut c = Coordinator::open(&path, spec(), catalog(8), 0).unwrap();
    c.max_workers = 10;
    let holder = c.register("holder", 1, 0).unwrap();
    let l = lease(&mut c, &holder, 0);
    let mut ids = vec![holder.clone()];
    for i in 0..9 {
        ids.push(c.register("w", 1, i).unwrap());
    }
    // Ten registered: the next one, long after, evicts the silent ones, not the holder.
    for t in (900..=12_000).step_by(900) {
        c.renew(&holder, l.shard, l.attempt, t).unwrap();
    }
    let late = c.register("w", 1, 12_000).unwrap();
    let st = c.status(12_000);
    assert_eq!(st.workers_total, 10, "one evicted to make room");
    assert!(
        st.workers.iter().any(|w| w.id == holder),
        "a lease holder stays"
    );
    assert!(st.workers.iter().any(|w| w.id == late));
    assert!(!ids.contains(&late), "{late} was given out before");
    // As stored: a reopened coordinator has the same registry and goes on numbering.
    let kept: Vec<String> = st.workers.iter().map(|w| w.id.clone()).collect();
    drop(c);
    let mut c = Coordinator::open(&path, spec(), catalog(8), 12_001).unwrap();
    let ids_after: Vec<String> = c
        .status(12_001)
        .workers
        .iter()
        .map(|w| w.id.clone())
        .collect();
    assert_eq!(ids_after, kept);
    let next = c.register("w", 1, 12_002).unwrap();
    assert!(!ids.contains(&next) && next != late, "{next}");
    // A status page lists part of the workers and counts them all.
    let page = c.status_page(
        12_002,
        Page {
            offset: 1,
            limit: 2,
        },
    );
    assert_eq!(page.workers.len(), 2);
    assert_eq!(page.workers_total as usize, kept.len() + 1);
    assert_eq!(page.workers[0].id, c.status(12_002).workers[1].id);
}

#[test]
fn a_worker_that_crashed_on_a_suspect_leaves_it_to_another() {
    let dir = tempfile::tempdir().unwrap();
    let mut c = Coordinator::open(&dir.path().join("s.redb"), spec(), catalog(4), 0).unwrap();
    let a = c.register("a", 1, 0).unwrap();
    let b = c.register("b", 1, 0).unwrap();
    let l = lease(&mut c, &a, 0);
    let id = l.objects[0].object_id.clone();
    c.panicked(&a, 0, l.attempt, &id, "boom", 10).unwrap();
    // b is alive: a second crash should be b's, not a's again.
    assert_eq!(c.lease(&a, 20).unwrap(), LeaseOutcome::Wait);
    let l = lease(&mut c, &b, 20);
    assert_eq!(l.suspects, [(id, None)]);
}

#[test]
fn a_taken_name_quarantines_its_shard_once_faults_no_one_and_a_resume_queues_it_again() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("s.redb");
    let mut c = Coordinator::open(&path, spec(), catalog(8), 0).unwrap();
    let (a, b) = (
        c.register("a", 1, 0).unwrap(),
        c.register("b", 1, 0).unwrap(),
    );
    let la = lease(&mut c, &a, 1);
    let lb = lease(&mut c, &b, 1);
    let why =
        "/out/shard-00000.mcap already holds a file that is not this shard; move or delete it";
    c.name_taken(&a, la.shard, la.attempt, why, 2).unwrap();
    c.complete(report(&c, &b, lb.shard, lb.attempt, done()), 3)
        .unwrap();
    // Out of the run at once, with the way out as its last error, and the run is over.
    assert!(c.finished());
    let s = c.status(4);
    assert_eq!((s.quarantined, s.done), (1, 1));
    let errors = &s.quarantine[0].1;
    assert!(errors.last().unwrap().contains(why), "{errors:?}");
    assert_eq!(c.quarantined_shards()[0].objects.len(), 4);
    // Not a fault of the worker: nothing counted, nothing fenced.
    let wa = s.workers.iter().find(|w| w.id == a).unwrap();
    assert_eq!((wa.faults, wa.fenced_until_ms), (0, 0), "{wa:?}");
    assert!(wa.last_fault.is_empty(), "{wa:?}");
    drop(c);

    // Resumed (the operator cleared the name): the shard is queued again and commits.
    let mut c = Coordinator::open(&path, spec(), catalog(8), 10).unwrap();
    assert!(!c.finished());
    let s = c.status(10);
    assert_eq!((s.pending, s.quarantined, s.done), (1, 0, 1), "{s:?}");
    let l = lease(&mut c, &a, 11);
    assert_eq!(l.shard, la.shard);
    c.complete(report(&c, &a, l.shard, l.attempt, done()), 12)
        .unwrap();
    assert!(c.finished());
    drop(c);
    // A shard quarantined for another reason stays out on resume.
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("s.redb");
    let one = JobSpec {
        max_attempts: 1,
        ..spec()
    };
    let mut c = Coordinator::open(&path, one.clone(), catalog(4), 0).unwrap();
    let a = c.register("a", 1, 0).unwrap();
    let l = lease(&mut c, &a, 1);
    c.fail(&a, l.shard, l.attempt, "disk full", 2).unwrap();
    assert!(c.finished());
    drop(c);
    let c = Coordinator::open(&path, one, catalog(4), 10).unwrap();
    assert!(c.finished());
}

#[test]
fn a_taken_name_leaves_a_shard_a_duplicate_still_holds() {
    let dir = tempfile::tempdir().unwrap();
    let speculate = JobSpec {
        speculate: true,
        ..spec()
    };
    let mut c = Coordinator::open(&dir.path().join("s.redb"), speculate, catalog(8), 0).unwrap();
    let (a, b) = (
        c.register("a", 1, 0).unwrap(),
        c.register("b", 1, 0).unwrap(),
    );
    // Shard 0 takes 100 ms, the median; b's shard is duplicated to a at 161 ms.
    let l0 = lease(&mut c, &a, 0);
    let l1 = lease(&mut c, &b, 0);
    c.complete(report(&c, &a, l0.shard, l0.attempt, done()), 100)
        .unwrap();
    let dup = lease(&mut c, &a, 161);
    assert!(dup.duplicate && dup.shard == l1.shard);
    // a meets b's file half copied at the name (an exclusive copy under way) and reports it:
    // b still holds its lease, so the shard stays in the run, and b commits it.
    c.name_taken(&a, dup.shard, dup.attempt, "not a whole shard", 170)
        .unwrap();
    let s = c.status(171);
    assert_eq!((s.quarantined, s.leased), (0, 1), "{s:?}");
    c.complete(report(&c, &b, l1.shard, l1.attempt, done()), 180)
        .unwrap();
    assert!(c.finished());
}

/// The index, kept up to date shard by shard, against one built afresh from the records, after
/// every call of a long random run of leases, renewals, completions with and without failures,
/// releases, faults, shard failures, expiries and restarts: the same shards by state, the same
/// counts, and an expiry bound no later than the earliest lease's end.
#[test]
fn the_index_always_matches_the_records() {
    use super::index::Index;
    fn check(c: &Coordinator, step: usize) {
        let fresh = Index::build(
            &c.shards,
            |k| c.plan.count(&c.catalog, k) as u32,
            c.opened_ms,
            c.spec.max_lease_ms,
        );
        let ix = &c.index;
        assert_eq!(ix.pending, fresh.pending, "step {step}: pending");
        assert_eq!(ix.leased, fresh.leased, "step {step}: leased");
        assert_eq!(
            ix.quarantined, fresh.quarantined,
            "step {step}: quarantined"
        );
        assert_eq!(
            (ix.objects_done, ix.objects_failed, ix.objects_recent),
            (
                fresh.objects_done,
                fresh.objects_failed,
                fresh.objects_recent
            ),
            "step {step}: object counts"
        );
        assert_eq!(ix.failure_kinds, fresh.failure_kinds, "step {step}");
        assert_eq!(ix.failed_shards, fresh.failed_shards, "step {step}");
        assert_eq!(ix.audited, fresh.audited, "step {step}");
        assert_eq!(ix.audit_sum, fresh.audit_sum, "step {step}");
        assert!(
            ix.next_expiry_ms <= fresh.next_expiry_ms,
            "step {step}: the expiry bound {} is later than the earliest lease end {}",
            ix.next_expiry_ms,
            fresh.next_expiry_ms
        );
        assert_eq!(c.finished(), c.shards.iter().all(|s| s.is_settled()));
    }
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("s.redb");
    let mut sp = spec();
    sp.speculate = true;
    sp.max_lease_ms = 5000;
    let cat = catalog(60);
    let mut c = Coordinator::open(&path, sp.clone(), cat.clone(), 0).unwrap();
    // A small deterministic generator: the run is the same every time.
    let mut x: u64 = 0x9E37_79B9_7F4A_7C15;
    let mut next = move |n: u64| {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        x % n
    };
    let mut t = 0u64;
    let mut workers: Vec<String> = (0..4)
        .map(|i| c.register(&format!("w{i}"), 1, 0).unwrap())
        .collect();
    let mut held: Vec<(String, Lease)> = Vec::new();
    for step in 0..3000 {
        t += next(400);
        match next(10) {
            0..=2 => {
                let w = workers[next(workers.len() as u64) as usize].clone();
                if let Ok(LeaseOutcome::Lease(l)) = c.lease(&w, t) {
                    held.push((w, l));
                }
            }
            3..=5 if !held.is_empty() => {
                let (w, l) = held.swap_remove(next(held.len() as u64) as usize);
                let mut d = done();
                if next(3) == 0 {
                    let o = &c.plan().objects(c.catalog(), l.shard)[0];
                    d.failures.push(ObjectFailure {
                        object_id: o.object_id.clone(),
                        kind: FailureKind::Mesh.into(),
                        ..Default::default()
                    });
                }
                if let Some(s) = &mut d.summary {
                    if next(2) == 0 {
                        s.audit = Some(LabelAudit {
                            planes: 2,
                            slid: 1,
                            ..Default::default()
                        });
                    }
                }
                let req = report(&c, &w, l.shard, l.attempt, d);
                let _ = c.complete(req, t);
            }
            6 if !held.is_empty() => {
                let (w, l) = &held[next(held.len() as u64) as usize];
                let _ = c.renew(w, l.shard, l.attempt, t);
            }
            7 if !held.is_empty() => {
                let (w, l) = held.swap_remove(next(held.len() as u64) as usize);
                let _ = match next(3) {
                    0 => c.release(&w, l.shard, l.attempt, t),
                    1 => c.worker_fault(&w, l.shard, l.attempt, "disk full", t),
                    _ => c.fail(&w, l.shard, l.attempt, "bad shard", t),
                };
            }
            8 => c.tick(t).unwrap(),
            9 if next(20) == 0 => {
                // A restart: the index is built again from the stored records, and must agree
                // with what the records say from then on.
                drop(c);
                c = Coordinator::open(&path, sp.clone(), cat.clone(), t).unwrap();
                held.clear();
                workers = (0..4)
                    .map(|i| c.register(&format!("w{i}"), 1, t).unwrap())
                    .collect();
            }
            _ => {}
        }
        check(&c, step);
    }
    assert!(
        c.index.count(super::index::Class::Done) > 0,
        "the run committed shards"
    );
}
