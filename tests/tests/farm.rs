//! The farm with real processes on loopback: exactly-once output, and faults.

use std::time::Duration;
use uop_tests::farm::*;

const FAST: [&str; 2] = ["--surface-points", "500"];

/// A work directory with `n` generated meshes and an output folder name.
fn setup(n: u64) -> (tempfile::TempDir, std::path::PathBuf, std::path::PathBuf) {
    let work = tempfile::tempdir().unwrap();
    let meshes = work.path().join("meshes");
    synth(&meshes, n);
    let out = work.path().join("out");
    (work, meshes, out)
}

fn run_local(meshes: &std::path::Path, out: &std::path::Path, workers: &str) -> String {
    let o = uop()
        .args([
            "farm",
            "local",
            "--workers",
            workers,
            "--threads",
            "1",
            "--shard-size",
            "3",
        ])
        .args([
            "--meshes",
            meshes.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ])
        .args(FAST)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(o.status.success(), "{err}");
    err
}

#[test]
fn two_workers_label_everything_once_and_match_one_worker_byte_for_byte() {
    let work = tempfile::tempdir().unwrap();
    let meshes = work.path().join("meshes");
    synth(&meshes, 10);
    let (two, one) = (work.path().join("two"), work.path().join("one"));
    let log = run_local(&meshes, &two, "2");
    assert!(log.contains("verified"), "{log}");
    run_local(&meshes, &one, "1");

    // Each mesh in exactly one shard, the same shard whatever the worker count.
    let (held_two, held_one) = (holders(&two), holders(&one));
    assert_eq!(held_two.len(), 10, "every object");
    for (id, shards) in &held_two {
        assert_eq!(shards.len(), 1, "{id} is in {shards:?}");
    }
    assert_eq!(held_two, held_one);
    assert!(verify(&two) && verify(&one));
    let (a, b) = (shard_files(&two), shard_files(&one));
    assert_eq!(a.len(), 4);
    for (x, y) in a.iter().zip(&b) {
        assert_eq!(
            std::fs::read(x).unwrap(),
            std::fs::read(y).unwrap(),
            "{}",
            x.display()
        );
    }
}

#[test]
fn bad_meshes_are_failed_objects_and_the_run_finishes() {
    let work = tempfile::tempdir().unwrap();
    let meshes = work.path().join("meshes");
    synth(&meshes, 4);
    std::fs::write(
        meshes.join("nan.obj"),
        "v nan 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n",
    )
    .unwrap();
    std::fs::write(meshes.join("garbage.stl"), [7u8; 200]).unwrap();
    let out = work.path().join("out");
    let log = run_local(&meshes, &out, "2");
    assert!(log.contains("failed object"), "{log}");
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("failures.json")).unwrap()).unwrap();
    let report = report.as_array().unwrap();
    assert_eq!(report.len(), 2);
    assert!(report
        .iter()
        .any(|f| f["path"] == "nan.obj" && f["reason"].as_str().unwrap().contains("not finite")));
    assert_eq!(object_ids(&out).len(), 4);
    assert!(verify(&out));
}

#[test]
fn objects_that_panic_or_abort_the_labeller_fail_alone_as_crashed_and_the_run_ends() {
    // Crash injection (the binary's `failpoints`): the labeller panics on one mesh and aborts
    // the whole worker process on another. Before, the panic was a fault of each worker in
    // turn (fenced, the run dead with fewer workers than attempts), and the abort cost its
    // whole shard as an expired lease after another, then quarantine, with no object named.
    let (_work, meshes, out) = setup(10);
    let mut names: Vec<String> = std::fs::read_dir(&meshes)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    let (panics, aborts) = (names[1].clone(), names[6].clone());
    let o = uop()
        .args(["farm", "local", "--workers", "2", "--threads", "2"])
        .args(["--shard-size", "4"])
        .args(["--meshes", meshes.to_str().unwrap()])
        .args(["--out", out.to_str().unwrap()])
        .args(FAST)
        .env(
            "FAILPOINTS",
            format!("label-object:{panics}=panic(injected);label-object:{aborts}=return(abort)"),
        )
        .output()
        .unwrap();
    let log = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{log}");
    // The aborted worker was restarted twice: once for each crash it took to isolate the mesh.
    assert!(
        log.contains("was killed by signal 6; restarting it"),
        "{log}"
    );
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("failures.json")).unwrap()).unwrap();
    let mut crashed: Vec<(String, String)> = report
        .as_array()
        .unwrap()
        .iter()
        .map(|f| {
            (
                f["path"].as_str().unwrap().to_string(),
                f["kind"].as_str().unwrap().to_string(),
            )
        })
        .collect();
    crashed.sort();
    let mut want = vec![
        (panics.clone(), "crashed".to_string()),
        (aborts.clone(), "crashed".to_string()),
    ];
    want.sort();
    assert_eq!(crashed, want, "{report:#}");
    // Every other mesh is labelled, the crashers' shard mates too, and exactly once.
    let held = holders(&out);
    assert_eq!(held.len(), 8, "{held:?}");
    assert!(held.values().all(|s| s.len() == 1), "{held:?}");
    assert!(out.join("manifest.json").is_file());
    assert!(verify(&out));
    let card = std::fs::read_to_string(out.join("README.md")).unwrap();
    assert!(card.contains("crashed"), "{card}");
}

#[test]
fn a_catalog_file_the_coordinator_cannot_read_fails_alone_and_the_run_ends_with_a_manifest() {
    // `x.obj` is a link to a directory inside the root: the coordinator lists it but cannot
    // serve it. Before, the workers took its DATA_LOSS as their own fault, were fenced, gave up,
    // and the run ended with no manifest and x.obj's shard mate unlabelled.
    let (_work, meshes, out) = setup(6);
    std::fs::create_dir(meshes.join("sub")).unwrap();
    std::os::unix::fs::symlink(meshes.join("sub"), meshes.join("x.obj")).unwrap();
    let log = run_local(&meshes, &out, "2");
    assert!(log.contains("failed object"), "{log}");
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("failures.json")).unwrap()).unwrap();
    let report = report.as_array().unwrap();
    assert_eq!(report.len(), 1, "{report:?}");
    assert_eq!(report[0]["path"], "x.obj", "{report:?}");
    assert_eq!(report[0]["kind"], "unreadable", "{report:?}");
    assert!(
        report[0]["reason"]
            .as_str()
            .unwrap()
            .contains("not a regular file"),
        "{report:?}"
    );
    assert_eq!(
        object_ids(&out).len(),
        6,
        "every good mesh, its shard mate too"
    );
    assert!(out.join("manifest.json").is_file());
    assert!(verify(&out));
    // The dataset card beside them says the same.
    let card = std::fs::read_to_string(out.join("README.md")).unwrap();
    assert!(
        card.starts_with("---\n") && card.contains("size_categories:\n- n<1K"),
        "{card}"
    );
    assert!(card.contains("| meshes | 6 |"), "{card}");
    assert!(card.contains("| unreadable | 1 |"), "{card}");
}

fn coordinator_args<'a>(meshes: &'a str, out: &'a str, extra: &[&'a str]) -> Vec<&'a str> {
    let mut v = vec!["--meshes", meshes, "--out", out];
    if !extra.contains(&"--shard-size") {
        v.extend_from_slice(&["--shard-size", "2"]);
    }
    if !extra.contains(&"--lease-secs") {
        v.extend_from_slice(&["--lease-secs", "2"]);
    }
    v.extend_from_slice(&FAST);
    v.extend_from_slice(extra);
    v
}

#[test]
fn a_job_resumed_into_another_output_is_refused_naming_both() {
    let (work, meshes, out) = setup(2);
    let (m, o) = (meshes.to_str().unwrap(), out.to_str().unwrap());
    let state = work.path().join("job.redb");
    let st = state.to_str().unwrap();
    let (c1, _) = coordinator(work.path(), "c1", &coordinator_args(m, o, &["--state", st]));
    c1.signal("-KILL");
    drop(c1);
    let other = work.path().join("other");
    let r = uop()
        .args([
            "coordinator",
            "--listen",
            "127.0.0.1:0",
            "--metrics-listen",
            "127.0.0.1:0",
        ])
        .args(coordinator_args(
            m,
            other.to_str().unwrap(),
            &["--state", st],
        ))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(!r.status.success(), "{err}");
    assert!(
        err.contains("another job") && err.contains(o) && err.contains(other.to_str().unwrap()),
        "{err}"
    );
    assert!(!other.join("manifest.json").exists());
    // The same output spelled otherwise is the same job.
    let again = format!("{o}/");
    let (_c2, url) = coordinator(
        work.path(),
        "c2",
        &coordinator_args(m, &again, &["--state", st]),
    );
    assert!(status(&url, &[]).is_some());
}

#[test]
fn a_run_that_ends_by_quarantine_still_writes_its_manifest_and_failures() {
    let (work, meshes, out) = setup(16);
    let (m, o) = (meshes.to_str().unwrap(), out.to_str().unwrap());
    let args = coordinator_args(
        m,
        o,
        &["--max-attempts", "1", "--no-speculate", "--lease-secs", "5"],
    );
    let (_c, url) = coordinator(work.path(), "c", &args);
    let a = worker(work.path(), "a", &url, &[]);
    // Killed holding a lease: the shard's one attempt runs out while b labels the rest, and
    // the run ends by that quarantine, with no completion after it.
    kill_holding_a_lease(&url, &a);
    drop(a);
    let mut b = worker(work.path(), "b", &url, &[]);
    assert!(
        b.wait(Duration::from_secs(120)).unwrap().success(),
        "{}",
        b.log_text()
    );
    // `finished` is said once the run's record is written.
    let s = wait_for(&url, Duration::from_secs(20), "the run's record", |s| {
        s["finished"] == true
    });
    assert_eq!(
        s["shards"]["quarantined"], 1,
        "the killed worker's shard: {s}"
    );
    assert_eq!(s["shards"]["done"], 7, "{s}");
    // `finished` is said once the record is written.
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("manifest.json")).unwrap()).unwrap();
    assert_eq!(
        manifest["total_shards"], 7,
        "the committed shards: {manifest}"
    );
    assert!(verify(&out));
    assert_eq!(object_ids(&out).len(), 14);
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("failures.json")).unwrap()).unwrap();
    let report = report.as_array().unwrap();
    assert_eq!(
        report.len(),
        2,
        "the quarantined shard's 2 objects: {report:?}"
    );
    for f in report {
        assert_eq!(f["kind"], "quarantined", "{f}");
        assert!(
            f["reason"].as_str().unwrap().contains("lease expired"),
            "{f}"
        );
    }
}

#[test]
fn metrics_follow_the_run_within_a_tick() {
    let (work, meshes, out) = setup(6);
    let (m, o) = (meshes.to_str().unwrap(), out.to_str().unwrap());
    let (_c, url, metrics) = coordinator_served(work.path(), "c", &coordinator_args(m, o, &[]));
    let before = scrape(&metrics);
    assert!(before.contains("uop_objects_total 6"), "{before}");
    assert!(
        before.contains("uop_shards{state=\"pending\"} 3"),
        "{before}"
    );
    let mut w = worker(work.path(), "w", &url, &[]);
    assert!(w.wait(Duration::from_secs(120)).unwrap().success());
    wait_for(&url, Duration::from_secs(20), "the run to finish", |s| {
        s["finished"] == true
    });
    // The gauges are the ticker's (once a second), never built on a scrape.
    let deadline = std::time::Instant::now() + Duration::from_secs(5);
    let after = loop {
        let text = scrape(&metrics);
        if text.contains("uop_objects_done 6") || std::time::Instant::now() > deadline {
            break text;
        }
        std::thread::sleep(Duration::from_millis(200));
    };
    assert!(after.contains("uop_objects_done 6"), "{after}");
    assert!(after.contains("uop_shards{state=\"done\"} 3"), "{after}");
    assert!(after.contains("uop_workers 1"), "{after}");
}

/// Kills `w`, the run's only worker, while it holds a lease. A shard takes a fraction of a
/// second, so a plain kill may land between two: `w` is frozen first, and killed only once the
/// frozen state shows its lease.
fn kill_holding_a_lease(url: &str, w: &Proc) {
    let deadline = std::time::Instant::now() + Duration::from_secs(60);
    loop {
        wait_for(url, Duration::from_secs(60), "a lease", |s| {
            s["shards"]["leased"] == 1
        });
        w.signal("-STOP");
        if status(url, &[]).is_some_and(|s| s["shards"]["leased"] == 1) {
            break;
        }
        w.signal("-CONT");
        assert!(
            std::time::Instant::now() < deadline,
            "never caught the worker holding a lease"
        );
    }
    w.signal("-KILL");
}

/// A log without its terminal colours, to match `key=value` fields.
fn plain(log: &str) -> String {
    let mut out = String::with_capacity(log.len());
    let mut chars = log.chars();
    while let Some(c) = chars.next() {
        if c == '\x1b' {
            // CSI: ESC [ parameters, ending at a letter.
            for d in chars.by_ref() {
                if d.is_ascii_alphabetic() {
                    break;
                }
            }
        } else {
            out.push(c);
        }
    }
    out
}

/// Speculation stays on here: a fault test with duplicates allowed.
#[test]
fn a_killed_worker_loses_nothing() {
    let (work, meshes, out) = setup(8);
    let (m, o) = (meshes.to_str().unwrap(), out.to_str().unwrap());
    let (_c, url) = coordinator(work.path(), "c", &coordinator_args(m, o, &[]));
    let a = worker(work.path(), "a", &url, &[]);
    kill_holding_a_lease(&url, &a);
    let a_log = plain(&a.log_text());
    drop(a);
    // The killed worker held a shard it had not committed: the last it started.
    let held = a_log
        .lines()
        .rev()
        .find_map(|l| l.split("working on shard shard=").nth(1))
        .and_then(|r| r.split_whitespace().next())
        .map(|k| k.trim_matches(|c: char| !c.is_ascii_digit()).to_string())
        .unwrap_or_else(|| panic!("the killed worker started no shard:\n{a_log}"));
    assert!(
        !a_log.contains(&format!("committed shard={held}")),
        "shard {held} was committed before the kill:\n{a_log}"
    );
    let b = worker(work.path(), "b", &url, &[]);
    let s = wait_for(&url, Duration::from_secs(120), "the run to finish", |s| {
        s["finished"] == true
    });
    assert_eq!(s["shards"]["done"], 4);
    // ... and another worker committed it.
    let b_log = plain(&b.log_text());
    assert!(
        b_log.contains(&format!("committed shard={held}")),
        "{b_log}"
    );
    // The coordinator wrote the manifest from its committed records; verify holds the shards
    // on disk against it.
    assert!(out.join("manifest.json").exists());
    assert!(verify(&out));
    let held = holders(&out);
    assert_eq!(held.len(), 8);
    for (id, shards) in &held {
        assert_eq!(shards.len(), 1, "{id} is in {shards:?}");
    }
}

#[test]
fn a_restarted_coordinator_keeps_commits_and_redoes_none() {
    let (work, meshes, out) = setup(10);
    let (m, o) = (meshes.to_str().unwrap(), out.to_str().unwrap());
    let port = free_port();
    let url = format!("http://127.0.0.1:{port}");
    let args = coordinator_args(m, o, &["--no-speculate", "--lease-secs", "20"]);
    let c1 = coordinator_at(work.path(), "c1", port, &args);
    let w = worker(work.path(), "w", &url, &[]);
    let before = wait_for(&url, Duration::from_secs(60), "a committed shard", |s| {
        s["shards"]["done"].as_u64().unwrap_or(0) >= 1
    });
    c1.signal("-KILL");
    drop(c1);
    let _c2 = coordinator_at(work.path(), "c2", port, &args);
    let after = wait_for(
        &url,
        Duration::from_secs(20),
        "the restarted coordinator",
        |_| true,
    );
    assert!(after["shards"]["done"].as_u64() >= before["shards"]["done"].as_u64());
    wait_for(&url, Duration::from_secs(120), "the run to finish", |s| {
        s["finished"] == true
    });
    let log = w.log_text();
    let commits = log.matches("committed").count();
    assert_eq!(commits, 5, "each of the 5 shards committed once:\n{log}");
    // Work was left when the coordinator died: the restarted one committed some of it.
    let c2_log = _c2.log_text();
    assert!(
        c2_log.contains("shard committed"),
        "no commit after the restart:\n{c2_log}"
    );
    // Verified against the manifest the restarted coordinator wrote from its records.
    assert_eq!(object_ids(&out).len(), 10);
    assert!(verify(&out));
}

#[test]
fn a_paused_worker_past_its_lease_is_refused_and_the_shard_is_done_once() {
    let (work, meshes, out) = setup(12);
    let (m, o) = (meshes.to_str().unwrap(), out.to_str().unwrap());
    let (_c, url) = coordinator(
        work.path(),
        "c",
        &coordinator_args(
            m,
            o,
            &["--no-speculate", "--shard-size", "12", "--lease-secs", "1"],
        ),
    );
    let a = worker(work.path(), "a", &url, &[]);
    wait_for(&url, Duration::from_secs(60), "a lease", |s| {
        s["shards"]["leased"] == 1
    });
    a.signal("-STOP");
    std::thread::sleep(Duration::from_millis(2500));
    let _b = worker(work.path(), "b", &url, &[]);
    wait_for(
        &url,
        Duration::from_secs(120),
        "b to finish the shard",
        |s| s["finished"] == true,
    );
    let committed = out.join("shard-00000.mcap");
    let before = identity(&committed);
    a.signal("-CONT");
    std::thread::sleep(Duration::from_millis(3000));
    let log = a.log_text();
    // Thawed past its deadline, it drops the shard without publishing it.
    assert!(
        log.contains("lease deadline passed") || log.contains("lease lost"),
        "the paused worker did not drop its lease:\n{log}"
    );
    assert!(!log.contains("committed"), "{log}");
    assert!(
        identity(&committed) == before,
        "the committed shard was replaced"
    );
    let s = status(&url, &[]).unwrap();
    assert_eq!(s["shards"]["done"], 1);
    assert_eq!(
        s["workers"]
            .as_array()
            .unwrap()
            .iter()
            .map(|w| w["shards_done"].as_u64().unwrap())
            .sum::<u64>(),
        1
    );
    assert_eq!(object_ids(&out).len(), 12);
}

#[test]
fn a_worker_without_the_token_is_refused() {
    let (work, meshes, out) = setup(2);
    let (m, o) = (meshes.to_str().unwrap(), out.to_str().unwrap());
    let (_c, url) = coordinator(
        work.path(),
        "c",
        &coordinator_args(m, o, &["--token", "s3cret"]),
    );
    let mut w = worker(work.path(), "nokey", &url, &[]);
    let st = w.wait(Duration::from_secs(30)).expect("the worker exits");
    assert!(!st.success());
    assert!(w.log_text().contains("token"), "{}", w.log_text());
    let mut w = worker(work.path(), "wrongkey", &url, &["--token", "guess"]);
    assert!(!w.wait(Duration::from_secs(30)).unwrap().success());
    assert!(
        status(&url, &[]).is_none(),
        "status without the token is refused"
    );
    let mut w = worker(work.path(), "key", &url, &["--token", "s3cret"]);
    assert!(
        w.wait(Duration::from_secs(120)).unwrap().success(),
        "{}",
        w.log_text()
    );
    assert_eq!(
        status(&url, &["--token", "s3cret"]).unwrap()["finished"],
        true
    );
}

#[test]
fn an_unreachable_coordinator_is_retried_then_reported() {
    let work = tempfile::tempdir().unwrap();
    let url = format!("http://127.0.0.1:{}", free_port());
    let mut w = worker(work.path(), "lonely", &url, &["--retry-secs", "2"]);
    let st = w
        .wait(Duration::from_secs(30))
        .expect("the worker gives up");
    assert!(!st.success());
    let log = w.log_text();
    assert!(
        log.contains("unreachable") && log.contains("retrying"),
        "{log}"
    );
}

/// Starts moto (a real local S3 server from PyPI) and creates `bucket`, or says why not.
fn moto(work: &std::path::Path, bucket: &str) -> Option<(Proc, u16)> {
    let port = free_port();
    let log = work.join("moto.log");
    let child = std::process::Command::new("moto_server")
        .args(["-H", "127.0.0.1", "-p", &port.to_string()])
        .stdout(std::process::Stdio::null())
        .stderr(std::fs::File::create(&log).unwrap())
        .spawn();
    let Ok(child) = child else {
        assert!(
            std::env::var("UOP_REQUIRE_S3").is_err(),
            "moto_server is required (UOP_REQUIRE_S3 is set) but cannot be started"
        );
        eprintln!("skipping: moto_server not installed (pip install 'moto[server]')");
        return None;
    };
    let p = Proc { child, log };
    let start = std::time::Instant::now();
    loop {
        use std::io::{Read, Write};
        if let Ok(mut s) = std::net::TcpStream::connect(("127.0.0.1", port)) {
            let req = format!(
                "PUT /{bucket} HTTP/1.0\r\nHost: 127.0.0.1:{port}\r\nContent-Length: 0\r\n\r\n"
            );
            let mut resp = String::new();
            if s.write_all(req.as_bytes()).is_ok() && s.read_to_string(&mut resp).is_ok() {
                assert!(resp.contains(" 200 "), "{resp}");
                return Some((p, port));
            }
        }
        assert!(
            start.elapsed() < Duration::from_secs(20),
            "moto did not start"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
}

#[test]
fn the_farm_writes_to_a_local_s3_server() {
    let work = tempfile::tempdir().unwrap();
    let Some((_moto, port)) = moto(work.path(), "uop") else {
        return;
    };
    let meshes = work.path().join("meshes");
    synth(&meshes, 4);
    let m = meshes.to_str().unwrap();
    let state = work.path().join("job.redb");
    let endpoint = format!("http://127.0.0.1:{port}");
    let env = [
        ("AWS_ENDPOINT_URL", endpoint.as_str()),
        ("AWS_ALLOW_HTTP", "true"),
        ("AWS_ACCESS_KEY_ID", "test"),
        ("AWS_SECRET_ACCESS_KEY", "test"),
        ("AWS_REGION", "us-east-1"),
    ];
    // The coordinator reaches the bucket too: it checks each shard by a HEAD and writes the
    // manifest there. Its environment is its own: this test binary's is shared by every test.
    let args = coordinator_args(m, "s3://uop/run-1", &["--state", state.to_str().unwrap()]);
    let (_c, url, _) = coordinator_with_env(work.path(), "c", &args, &env);
    let log = work.path().join("worker-s3.log");
    let mut w = Proc {
        child: uop()
            .args(["worker", "--coordinator", &url, "--threads", "1"])
            .arg("--scratch")
            .arg(work.path().join("scratch"))
            .envs(env)
            .stderr(std::fs::File::create(&log).unwrap())
            .spawn()
            .unwrap(),
        log,
    };
    assert!(
        w.wait(Duration::from_secs(120)).unwrap().success(),
        "{}",
        w.log_text()
    );
    let s = status(&url, &[]).unwrap();
    assert_eq!(s["shards"]["done"], 2);
    // Read the shards back from S3 and verify them as a dataset.
    let store = uop_worker::output::Output::parse_with(
        "s3://uop/run-1",
        env.iter().map(|(k, v)| (k.to_string(), v.to_string())),
    )
    .unwrap();
    let local = work.path().join("downloaded");
    std::fs::create_dir_all(&local).unwrap();
    let rt = tokio::runtime::Runtime::new().unwrap();
    // The manifest too: the coordinator wrote it to S3 from its committed records.
    for name in ["shard-00000.mcap", "shard-00001.mcap", "manifest.json"] {
        let bytes = rt.block_on(store.read(name)).unwrap();
        std::fs::write(local.join(name), bytes).unwrap();
    }
    assert!(verify(&local));
    assert_eq!(object_ids(&local).len(), 4);
}

#[test]
fn sigterm_releases_the_lease_and_exits_cleanly() {
    let (work, meshes, out) = setup(12);
    let (m, o) = (meshes.to_str().unwrap(), out.to_str().unwrap());
    let (_c, url) = coordinator(
        work.path(),
        "c",
        &coordinator_args(
            m,
            o,
            &["--no-speculate", "--shard-size", "12", "--lease-secs", "60"],
        ),
    );
    let mut w = worker(work.path(), "w", &url, &[]);
    wait_for(&url, Duration::from_secs(60), "a lease", |s| {
        s["shards"]["leased"] == 1
    });
    w.signal("-TERM");
    let st = w
        .wait(Duration::from_secs(30))
        .expect("the worker exits on SIGTERM");
    assert!(st.success(), "{}", w.log_text());
    assert!(w.log_text().contains("released"), "{}", w.log_text());
    // Released, not left to expire: pending again at once, long before the 60 s lease.
    let s = status(&url, &[]).unwrap();
    assert_eq!(s["shards"]["pending"], 1, "{s}");
    assert_eq!(s["shards"]["leased"], 0);
}

/// A farm client of its own, as a misbehaving or unauthenticated caller would be.
fn raw_client(
    rt: &tokio::runtime::Runtime,
    url: &str,
) -> uop_proto::farm::v1::farm_client::FarmClient<tonic::transport::Channel> {
    rt.block_on(uop_proto::farm::v1::farm_client::FarmClient::connect(
        url.to_string(),
    ))
    .unwrap()
}

#[test]
fn a_complete_for_a_missing_file_or_a_stale_attempt_is_refused() {
    use uop_proto::farm::v1 as pb;
    let (work, meshes, out) = setup(4);
    let (m, o) = (meshes.to_str().unwrap(), out.to_str().unwrap());
    let (_c, url) = coordinator(
        work.path(),
        "c",
        &coordinator_args(m, o, &["--no-speculate", "--lease-secs", "1"]),
    );
    let rt = tokio::runtime::Runtime::new().unwrap();
    let mut c = raw_client(&rt, &url);
    let id = rt
        .block_on(c.register(pb::RegisterRequest {
            name: "liar".into(),
            threads: 1,
            version: String::new(),
            ..Default::default()
        }))
        .unwrap()
        .into_inner()
        .worker_id;
    let lease = rt
        .block_on(c.lease(pb::LeaseRequest {
            worker_id: id.clone(),
        }))
        .unwrap()
        .into_inner();
    let file = out.join(format!("shard-{:05}.mcap", lease.shard));
    let complete = |sha256: String, bytes: u64| pb::CompleteRequest {
        worker_id: id.clone(),
        shard: lease.shard,
        attempt: lease.attempt,
        location: file.display().to_string(),
        summary: Some(pb::ShardSummary {
            file: format!("shard-{:05}.mcap", lease.shard),
            shard_index: lease.shard as u64,
            sha256,
            bytes,
            objects: 2,
            ..Default::default()
        }),
        lease_secret: lease.lease_secret.clone(),
        ..Default::default()
    };
    // Another client that knows the worker's id (the status lists it) but not the lease's
    // secret can neither complete, renew nor release it.
    let mut forged = complete("00".repeat(32), 1000);
    forged.lease_secret = "ab".repeat(32);
    let e = rt.block_on(c.complete(forged)).unwrap_err();
    assert_eq!(e.code(), tonic::Code::Unauthenticated, "{e}");
    assert!(e.message().contains("lease secret"), "{e}");
    let e = rt
        .block_on(c.renew(pb::RenewRequest {
            worker_id: id.clone(),
            shard: lease.shard,
            attempt: lease.attempt,
            lease_secret: String::new(),
            refresh_urls: false,
        }))
        .unwrap_err();
    assert_eq!(e.code(), tonic::Code::Unauthenticated, "{e}");
    let e = rt
        .block_on(c.release(pb::ReleaseRequest {
            worker_id: id.clone(),
            shard: lease.shard,
            attempt: lease.attempt,
            ..Default::default()
        }))
        .unwrap_err();
    assert_eq!(e.code(), tonic::Code::Unauthenticated, "{e}");
    let status_text = status(&url, &[]).unwrap().to_string();
    assert!(
        !lease.lease_secret.is_empty() && !status_text.contains(&lease.lease_secret),
        "the status never shows a lease's secret"
    );
    // A live lease, but nothing stored: refused as a fault of the caller (its output is not
    // the coordinator's), the lease given back at once, and the shard is not done.
    let e = rt
        .block_on(c.complete(complete("00".repeat(32), 1000)))
        .unwrap_err();
    assert_eq!(e.code(), tonic::Code::FailedPrecondition, "{e}");
    assert_eq!(
        uop_proto::rpc::Refusal::of(&e),
        Some(uop_proto::rpc::Refusal::NotInOutput),
        "{e}"
    );
    assert!(
        e.message().contains("not in the coordinator's output"),
        "{e}"
    );
    let s = status(&url, &[]).unwrap();
    assert_eq!(
        (s["shards"]["done"].as_u64(), s["shards"]["leased"].as_u64()),
        (Some(0), Some(0)),
        "{s}"
    );
    assert!(worker_status(&s, "liar")["last_fault"]
        .as_str()
        .unwrap()
        .contains("not in the coordinator's output"));

    // A real worker does the whole run.
    let mut w = worker(work.path(), "w", &url, &[]);
    assert!(
        w.wait(Duration::from_secs(120)).unwrap().success(),
        "{}",
        w.log_text()
    );
    let before = identity(&file);
    // The late completion describes the committed bytes exactly, and is still refused: its
    // attempt is not the one that committed.
    let bytes = std::fs::read(&file).unwrap();
    // Its checksum from the manifest the coordinator wrote from its committed records.
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("manifest.json")).unwrap()).unwrap();
    let entry = manifest["shards"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["shard_index"] == lease.shard)
        .unwrap()
        .clone();
    assert_eq!(entry["bytes"], bytes.len() as u64);
    let sha = entry["sha256"].as_str().unwrap().to_string();
    let e = rt
        .block_on(c.complete(complete(sha, bytes.len() as u64)))
        .unwrap_err();
    assert_eq!(e.code(), tonic::Code::FailedPrecondition, "{e}");
    assert!(e.message().contains("already done"), "{e}");
    assert!(identity(&file) == before);
    let s = status(&url, &[]).unwrap();
    assert_eq!(s["shards"]["done"], 2);
    assert_eq!(s["shards"]["quarantined"], 0);
    // The manifest the coordinator wrote from its records passes verification.
    assert!(verify(&out));
}

#[test]
fn with_a_token_every_farm_call_without_it_is_unauthenticated() {
    use uop_proto::farm::v1 as pb;
    let (work, meshes, out) = setup(2);
    let (m, o) = (meshes.to_str().unwrap(), out.to_str().unwrap());
    let (_c, url) = coordinator(
        work.path(),
        "c",
        &coordinator_args(m, o, &["--token", "s3cret"]),
    );
    let rt = tokio::runtime::Runtime::new().unwrap();
    let mut c = raw_client(&rt, &url);
    // The token is checked before a request is looked at, so empty requests do.
    macro_rules! call {
        ($name:literal, $rpc:ident, $req:ident) => {
            ($name, c.$rpc(pb::$req::default()).await.map(drop))
        };
    }
    let calls: Vec<(&str, Result<(), tonic::Status>)> = rt.block_on(async {
        vec![
            call!("Register", register, RegisterRequest),
            call!("Lease", lease, LeaseRequest),
            call!("Renew", renew, RenewRequest),
            call!("Complete", complete, CompleteRequest),
            call!("Release", release, ReleaseRequest),
            call!("Fail", fail, FailRequest),
            call!("FetchMesh", fetch_mesh, FetchMeshRequest),
            call!("Status", status, StatusRequest),
        ]
    });
    assert_eq!(calls.len(), 8, "every RPC of the Farm service");
    for (name, r) in calls {
        let e = r.expect_err(name);
        assert_eq!(e.code(), tonic::Code::Unauthenticated, "{name}: {e}");
    }
    // The same calls with the token get past the check (Status answers).
    assert!(status(&url, &["--token", "s3cret"]).is_some());
    // Health answers without the token, as deploy/README.md states: probes carry none, and it
    // tells SERVING and nothing else.
    let health = uop()
        .args(["farm", "health", &url, "--service", "uop.farm.v1.Farm"])
        .output()
        .unwrap();
    assert!(
        health.status.success(),
        "{}",
        String::from_utf8_lossy(&health.stderr)
    );
    let (health, reflected) = rt.block_on(unauthenticated_health_and_reflection(&url));
    // grpc.health.v1 without the token: a serving status per service, and nothing else.
    use tonic_health::pb::health_check_response::ServingStatus;
    assert_eq!(health[0], Ok(ServingStatus::Serving as i32), "the server");
    assert_eq!(health[1], Ok(ServingStatus::Serving as i32), "the farm");
    assert_eq!(health[2], Err(tonic::Code::NotFound), "an unknown service");
    // Reflection without the token: the services and the schemas `proto/` publishes anyway
    // (the farm's own messages among them), no job data: neither the catalog, the output
    // nor the token is in any answer.
    let (services, answers) = reflected;
    for name in [
        "uop.farm.v1.Farm",
        "grpc.health.v1.Health",
        "grpc.reflection.v1.ServerReflection",
    ] {
        assert!(services.iter().any(|s| s == name), "{services:?}");
    }
    let text = String::from_utf8_lossy(&answers);
    assert!(
        text.contains("FetchMeshRequest"),
        "the farm's schema is reflected"
    );
    let mesh = std::fs::read_dir(&meshes)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .find(|n| n.ends_with(".obj"))
        .unwrap();
    for secret in [mesh.as_str(), o, "s3cret"] {
        assert!(!text.contains(secret), "reflection shows {secret:?}");
    }
}

/// Without a token: the health of the server, of the farm and of an unknown service, then
/// reflection's list of services and its encoded answers (the list, and the file descriptors
/// of the farm service).
async fn unauthenticated_health_and_reflection(
    url: &str,
) -> (Vec<Result<i32, tonic::Code>>, (Vec<String>, Vec<u8>)) {
    use tonic::codegen::tokio_stream;
    use tonic_health::pb::{health_client::HealthClient, HealthCheckRequest};
    use tonic_reflection::pb::v1::server_reflection_client::ServerReflectionClient;
    use tonic_reflection::pb::v1::server_reflection_request::MessageRequest;
    use tonic_reflection::pb::v1::server_reflection_response::MessageResponse;
    use tonic_reflection::pb::v1::ServerReflectionRequest;
    let channel = tonic::transport::Endpoint::from_shared(url.to_string())
        .unwrap()
        .connect()
        .await
        .unwrap();
    let mut h = HealthClient::new(channel.clone());
    let mut health = Vec::new();
    for service in ["", "uop.farm.v1.Farm", "no.such.Service"] {
        let r = h
            .check(HealthCheckRequest {
                service: service.into(),
            })
            .await;
        health.push(r.map(|r| r.into_inner().status).map_err(|s| s.code()));
    }
    let mut r = ServerReflectionClient::new(channel);
    let asks = [
        MessageRequest::ListServices(String::new()),
        MessageRequest::FileContainingSymbol("uop.farm.v1.Farm".into()),
    ];
    let requests = asks.map(|m| ServerReflectionRequest {
        host: String::new(),
        message_request: Some(m),
    });
    let mut answers = r
        .server_reflection_info(tokio_stream::iter(requests))
        .await
        .expect("reflection answers without the token")
        .into_inner();
    let (mut services, mut bytes) = (Vec::new(), Vec::new());
    while let Some(a) = answers.message().await.unwrap() {
        match a.message_response {
            Some(MessageResponse::ListServicesResponse(l)) => {
                services.extend(l.service.into_iter().map(|s| s.name))
            }
            Some(MessageResponse::FileDescriptorResponse(f)) => {
                bytes.extend(f.file_descriptor_proto.into_iter().flatten())
            }
            other => panic!("unexpected reflection answer {other:?}"),
        }
    }
    bytes.extend(services.join("\n").into_bytes());
    (health, (services, bytes))
}

#[test]
fn metrics_listen_by_default_on_the_grpc_listeners_loopback_ip() {
    let (work, meshes, out) = setup(1);
    let (m, o) = (meshes.to_str().unwrap(), out.to_str().unwrap());
    // No --metrics-listen: the default port (9090) on --listen's IP. Another program may hold
    // 127.0.0.1:9090 here; then the coordinator's refusal names the address it tried.
    let mut child = uop()
        .args(["coordinator", "--meshes", m, "--out", o])
        .args(["--listen", "127.0.0.1:0"])
        .stdout(std::process::Stdio::piped())
        .stderr(std::fs::File::create(work.path().join("c.log")).unwrap())
        .spawn()
        .unwrap();
    let mut line = String::new();
    std::io::BufRead::read_line(
        &mut std::io::BufReader::new(child.stdout.take().unwrap()),
        &mut line,
    )
    .unwrap();
    let served = line
        .split_whitespace()
        .find_map(|w| w.strip_prefix("metrics="))
        .map(String::from);
    // Served there, while it runs.
    let scraped = served.as_ref().map(|_| scrape("127.0.0.1:9090"));
    let _ = child.kill();
    let _ = child.wait();
    let log = std::fs::read_to_string(work.path().join("c.log")).unwrap();
    match served {
        Some(addr) => {
            assert_eq!(addr, "127.0.0.1:9090", "{line}");
            let body = scraped.unwrap_or_default();
            assert!(body.contains("uop_"), "{body}");
        }
        None => assert!(
            log.contains("cannot listen on 127.0.0.1:9090"),
            "neither served nor refused on 127.0.0.1:9090: {line:?}\n{log}"
        ),
    }
}

#[test]
fn a_non_loopback_listener_without_a_token_is_refused() {
    let (work, meshes, out) = setup(1);
    let (m, o) = (meshes.to_str().unwrap(), out.to_str().unwrap());
    let start = |extra: &[&str]| {
        uop()
            .args(["coordinator", "--meshes", m, "--out", o])
            .args(["--listen", "0.0.0.0:0", "--metrics-listen", "127.0.0.1:0"])
            .args(extra)
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap()
    };
    let refused = start(&[]).wait_with_output().unwrap();
    assert!(!refused.status.success());
    let err = String::from_utf8_lossy(&refused.stderr);
    assert!(err.contains("refusing to listen on 0.0.0.0"), "{err}");
    assert!(
        err.contains("--token") && err.contains("--insecure"),
        "{err}"
    );
    // A token alone is not enough: over plain text it could be read on the way.
    let plain = start(&["--token", "s3cret"]).wait_with_output().unwrap();
    assert!(!plain.status.success());
    let err = String::from_utf8_lossy(&plain.stderr);
    assert!(
        err.contains("token in plain text") && err.contains("--tls-cert"),
        "{err}"
    );
    // When asked for explicitly, it serves (TLS is tests/tls.rs's).
    for extra in [
        &["--token", "s3cret", "--insecure"][..],
        &["--insecure"][..],
    ] {
        let mut child = start(extra);
        let mut line = String::new();
        std::io::BufRead::read_line(
            &mut std::io::BufReader::new(child.stdout.take().unwrap()),
            &mut line,
        )
        .unwrap();
        let _ = child.kill();
        let _ = child.wait();
        assert!(
            line.starts_with("listening grpc=0.0.0.0:"),
            "{extra:?}: {line:?}"
        );
    }
    let _ = work;
}

#[test]
fn a_coordinator_down_for_three_leases_counts_no_attempt() {
    // One shard long enough that its worker is still labelling when its lease lapses (12
    // meshes once took under a second, and the worker never saw the lapse).
    let (work, meshes, out) = setup(96);
    let (m, o) = (meshes.to_str().unwrap(), out.to_str().unwrap());
    let port = free_port();
    let url = format!("http://127.0.0.1:{port}");
    // One failed attempt would quarantine the shard.
    let args = coordinator_args(
        m,
        o,
        &[
            "--no-speculate",
            "--shard-size",
            "96",
            "--lease-secs",
            "1",
            "--max-attempts",
            "1",
        ],
    );
    let c1 = coordinator_at(work.path(), "c1", port, &args);
    let w = worker(work.path(), "w", &url, &[]);
    wait_for(&url, Duration::from_secs(60), "a lease", |s| {
        s["shards"]["leased"] == 1
    });
    c1.signal("-KILL");
    drop(c1);
    std::thread::sleep(Duration::from_millis(3500));
    let _c2 = coordinator_at(work.path(), "c2", port, &args);
    let s = wait_for(&url, Duration::from_secs(120), "the run to finish", |s| {
        s["finished"] == true
    });
    let log = w.log_text();
    assert_eq!(s["shards"]["quarantined"], 0, "{s}\n{log}");
    assert_eq!(s["shards"]["done"], 1, "{s}");
    // The worker saw its lease lapse while the coordinator was away, and gave it back.
    assert!(
        log.contains("lease lapsed") || log.contains("lapsed lease released"),
        "{log}"
    );
    assert!(verify(&out));
    assert_eq!(object_ids(&out).len(), 96);
}

/// The worker entry of `uop farm status --json` registered as `name`.
fn worker_status(s: &serde_json::Value, name: &str) -> serde_json::Value {
    s["workers"]
        .as_array()
        .unwrap()
        .iter()
        .find(|w| w["name"] == name)
        .unwrap_or_else(|| panic!("no worker {name} in {s}"))
        .clone()
}

#[test]
fn a_wrong_mesh_root_beside_a_healthy_worker_fails_nothing_and_exits_naming_the_root() {
    let (work, meshes, out) = setup(20);
    let (m, o) = (meshes.to_str().unwrap(), out.to_str().unwrap());
    // A mesh root that does not exist is refused before the worker even registers.
    let mut w = worker(
        work.path(),
        "nowhere",
        "http://127.0.0.1:1",
        &["--mesh-root", "/no/such/root"],
    );
    assert!(!w.wait(Duration::from_secs(30)).expect("it exits").success());
    assert!(w.log_text().contains("/no/such/root"), "{}", w.log_text());

    let (_c, url) = coordinator(
        work.path(),
        "c",
        &coordinator_args(m, o, &["--no-speculate"]),
    );
    // An existing directory without the catalog's meshes: found out at the first lease.
    let empty = work.path().join("empty-root");
    std::fs::create_dir_all(&empty).unwrap();
    let mut broken = worker(
        work.path(),
        "broken",
        &url,
        &["--mesh-root", empty.to_str().unwrap()],
    );
    let st = broken
        .wait(Duration::from_secs(60))
        .expect("the broken worker exits");
    assert!(!st.success(), "{}", broken.log_text());
    let log = broken.log_text();
    assert!(
        log.contains(empty.to_str().unwrap()) && log.contains("--mesh-root"),
        "{log}"
    );
    let s = status(&url, &[]).unwrap();
    let b = worker_status(&s, "broken");
    assert!(
        b["last_fault"].as_str().unwrap().contains("mesh root"),
        "{b}"
    );
    assert_eq!(s["shards"]["quarantined"], 0);

    let _healthy = worker(work.path(), "healthy", &url, &["--mesh-root", m]);
    let s = wait_for(&url, Duration::from_secs(180), "the run to finish", |s| {
        s["finished"] == true
    });
    assert_eq!(s["objects"]["failed"], 0, "{s}");
    assert_eq!(s["shards"]["quarantined"], 0, "{s}");
    assert_eq!(s["shards"]["done"], 10);
    let mut ids = object_ids(&out);
    ids.sort();
    ids.dedup();
    assert_eq!(ids.len(), 20);
}

#[test]
fn a_worker_whose_file_size_is_limited_quarantines_nothing() {
    let (work, meshes, out) = setup(8);
    let (m, o) = (meshes.to_str().unwrap(), out.to_str().unwrap());
    let (_c, url) = coordinator(
        work.path(),
        "c",
        &coordinator_args(m, o, &["--no-speculate"]),
    );
    // `ulimit -f 2`: at most 1-2 KiB per file, far below any shard (the log is cut too).
    let log = work.path().join("worker-limited.log");
    let child = std::process::Command::new("sh")
        .arg("-c")
        .arg("ulimit -f 2 && exec \"$0\" \"$@\"")
        .arg(uop_tests::uop_bin())
        .args([
            "worker",
            "--coordinator",
            &url,
            "--threads",
            "1",
            "--name",
            "limited",
        ])
        .arg("--scratch")
        .arg(work.path().join("scratch-limited"))
        .stdout(std::process::Stdio::null())
        .stderr(std::fs::File::create(&log).unwrap())
        .spawn()
        .unwrap();
    let mut limited = Proc { child, log };
    let s = wait_for(
        &url,
        Duration::from_secs(60),
        "a fault of the limited worker",
        |s| {
            s["workers"].as_array().is_some_and(|ws| {
                ws.iter()
                    .any(|w| w["name"] == "limited" && w["faults"].as_u64() >= Some(1))
            })
        },
    );
    let l = worker_status(&s, "limited");
    assert!(
        l["last_fault"].as_str().unwrap().contains("too large"),
        "{l}"
    );
    assert_eq!(s["shards"]["quarantined"], 0, "{s}");
    let _healthy = worker(work.path(), "healthy", &url, &[]);
    let s = wait_for(&url, Duration::from_secs(180), "the run to finish", |s| {
        s["finished"] == true
    });
    assert_eq!(s["shards"]["quarantined"], 0, "{s}");
    assert_eq!(s["objects"]["failed"], 0, "{s}");
    assert_eq!(object_ids(&out).len(), 8);
    // It was not killed by SIGXFSZ: it stops by itself, by its faults in a row or the finish.
    let st = limited
        .wait(Duration::from_secs(60))
        .expect("the limited worker exits");
    assert!(st.code().is_some(), "killed by a signal: {st:?}");
}

#[test]
fn a_huge_worker_name_and_20000_garbage_meshes_leave_status_working_and_farm_local_ends() {
    let work = tempfile::tempdir().unwrap();
    let meshes = work.path().join("meshes");
    std::fs::create_dir_all(&meshes).unwrap();
    for i in 0..20_000 {
        std::fs::write(meshes.join(format!("garbage-{i:05}.stl")), [7u8; 100]).unwrap();
    }
    let out = work.path().join("out");
    let log = work.path().join("local.log");
    let child = uop()
        .args([
            "farm",
            "local",
            "--workers",
            "2",
            "--threads",
            "1",
            "--shard-size",
            "16",
        ])
        .args([
            "--meshes",
            meshes.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ])
        .args(FAST)
        .stdout(std::process::Stdio::null())
        .stderr(std::fs::File::create(&log).unwrap())
        .spawn()
        .unwrap();
    let mut local = Proc { child, log };
    let start = std::time::Instant::now();
    let url = loop {
        let text = local.log_text();
        if let Some(u) = text
            .split_whitespace()
            .skip_while(|w| *w != "on")
            .nth(1)
            .filter(|u| u.starts_with("http://"))
        {
            break u.trim_end_matches(',').to_string();
        }
        assert!(
            start.elapsed() < Duration::from_secs(120),
            "no coordinator: {text}"
        );
        std::thread::sleep(Duration::from_millis(100));
    };
    let rt = tokio::runtime::Runtime::new().unwrap();
    let failed_object = rt.block_on(async {
        use uop_proto::farm::v1 as pb;
        let mut c = pb::farm_client::FarmClient::connect(url.clone())
            .await
            .unwrap()
            .max_encoding_message_size(64 << 20);
        // Every request is held to what its RPC can need: a 5 MiB name is refused outright.
        let e = c
            .register(pb::RegisterRequest {
                name: "n".repeat(5 << 20),
                threads: 1,
                version: "test".into(),
                ..Default::default()
            })
            .await
            .unwrap_err();
        // Past the server's message limit, tonic's own refusal.
        assert_eq!(e.code(), tonic::Code::OutOfRange, "{e}");
        let e = c
            .register(pb::RegisterRequest {
                name: "n".repeat(100 << 10),
                threads: 1,
                version: "test".into(),
                ..Default::default()
            })
            .await
            .unwrap_err();
        // Under it but over Register's own.
        assert_eq!(e.code(), tonic::Code::ResourceExhausted, "{e}");
        assert!(e.message().contains("over its limit"), "{e}");
        // One under the limit is taken, and cut to a status-sized name.
        let r = c
            .register(pb::RegisterRequest {
                name: "n".repeat(60 << 10),
                threads: 1,
                version: "test".into(),
                ..Default::default()
            })
            .await
            .unwrap()
            .into_inner();
        // Some failures committed, so there is an object no lease of this caller holds.
        let failed = loop {
            let s = c
                .status(pb::StatusRequest::default())
                .await
                .unwrap()
                .into_inner();
            if let Some(f) = s.failures.first() {
                break f.object_id.clone();
            }
            tokio::time::sleep(Duration::from_millis(200)).await;
        };
        let Err(e) = c
            .fetch_mesh(pb::FetchMeshRequest {
                worker_id: r.worker_id.clone(),
                object_id: failed.clone(),
                ..Default::default()
            })
            .await
        else {
            panic!("a mesh outside the caller's lease was served");
        };
        // No lease, so no lease secret to give.
        assert_eq!(e.code(), tonic::Code::Unauthenticated, "{e}");
        failed
    });
    let s = status(&url, &[]).expect("status works beside the huge name");
    assert!(s["workers"]
        .as_array()
        .unwrap()
        .iter()
        .all(|w| w["name"].as_str().unwrap().len() <= 256));
    assert!(s["failures"].as_array().unwrap().len() <= 20);
    let st = local
        .wait(Duration::from_secs(900))
        .unwrap_or_else(|| panic!("farm local did not end: {}", local.log_text()));
    let text = local.log_text();
    assert!(st.code().is_some(), "{text}");
    assert!(text.contains("more failed objects"), "{text}");
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("failures.json")).unwrap()).unwrap();
    let report = report.as_array().unwrap();
    assert_eq!(report.len(), 20_000, "every failure in the file");
    assert!(report.iter().all(|f| f["kind"] == "mesh"));
    assert!(report
        .iter()
        .any(|f| f["object_id"] == failed_object.as_str()));
}

#[test]
fn a_symlink_out_of_the_root_is_refused() {
    let (work, meshes, out) = setup(2);
    let secret = work.path().join("secret.obj");
    std::fs::write(&secret, "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n").unwrap();
    std::os::unix::fs::symlink(&secret, meshes.join("leak.obj")).unwrap();
    let o = uop()
        .args([
            "coordinator",
            "--listen",
            "127.0.0.1:0",
            "--metrics-listen",
            "127.0.0.1:0",
        ])
        .args([
            "--meshes",
            meshes.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "{err}");
    assert!(
        err.contains("leak.obj") && err.contains("outside the catalog root"),
        "{err}"
    );
}

#[test]
fn meshes_over_the_size_cap_fail_as_too_large_unread() {
    let (work, meshes, out) = setup(3);
    let (m, o) = (meshes.to_str().unwrap(), out.to_str().unwrap());
    let (_c, url) = coordinator(
        work.path(),
        "c",
        &coordinator_args(m, o, &["--max-mesh-bytes", "64"]),
    );
    let mut w = worker(work.path(), "w", &url, &[]);
    assert!(
        w.wait(Duration::from_secs(120)).unwrap().success(),
        "{}",
        w.log_text()
    );
    let s = status(&url, &["--failures", "2"]).unwrap();
    assert_eq!(s["objects"]["failed"], 3, "{s}");
    assert_eq!(s["objects"]["failed_by_kind"]["too_large"], 3, "{s}");
    assert_eq!(
        s["failures"].as_array().unwrap().len(),
        2,
        "the first 2 listed"
    );
    assert!(
        s["failures"][0]["reason"]
            .as_str()
            .unwrap()
            .contains("size cap"),
        "{s}"
    );
    let all = status(&url, &["--all-failures"]).unwrap();
    assert_eq!(all["failures"].as_array().unwrap().len(), 3);
    assert_eq!(s["shards"]["quarantined"], 0);
}

#[test]
fn a_worker_whose_output_is_not_the_coordinators_quarantines_nothing_and_exits_naming_it() {
    let (work, meshes, out) = setup(12);
    let (m, o) = (meshes.to_str().unwrap(), out.to_str().unwrap());
    // One attempt per shard: a single charged attempt would quarantine a shard.
    let (_c, url) = coordinator(
        work.path(),
        "c",
        &coordinator_args(m, o, &["--no-speculate", "--max-attempts", "1"]),
    );
    // Publishes into a directory of its own (as a container with its own /data/out volume
    // does): every completion names a shard the coordinator does not have.
    let elsewhere = work.path().join("not-the-coordinators-out");
    let mut unshared = worker(
        work.path(),
        "unshared",
        &url,
        &["--out-root", elsewhere.to_str().unwrap()],
    );
    let st = unshared
        .wait(Duration::from_secs(120))
        .expect("the unshared worker exits");
    let log = unshared.log_text();
    assert!(!st.success(), "{log}");
    // It says why, naming the job's output and where it published.
    assert!(
        log.contains("this worker's output is not the coordinator's"),
        "{log}"
    );
    assert!(
        log.contains(o) && log.contains(elsewhere.to_str().unwrap()),
        "{log}"
    );
    // It published one shard, there, and nothing reached the coordinator's output.
    assert_eq!(shard_files(&elsewhere).len(), 1);
    assert!(!out.exists() || shard_files(&out).is_empty());
    let s = status(&url, &[]).unwrap();
    let u = worker_status(&s, "unshared");
    assert!(
        u["last_fault"]
            .as_str()
            .unwrap()
            .contains("not in the coordinator's output"),
        "{u}"
    );
    assert_eq!(s["shards"]["quarantined"], 0, "{s}");
    assert_eq!(s["shards"]["leased"], 0, "the lease went back at once: {s}");

    // Restarted (a container's restart policy) it is refused again, still charging nothing.
    let mut again = worker(
        work.path(),
        "unshared",
        &url,
        &["--out-root", elsewhere.to_str().unwrap()],
    );
    assert!(!again.wait(Duration::from_secs(120)).unwrap().success());
    let s = status(&url, &[]).unwrap();
    assert_eq!(s["shards"]["quarantined"], 0, "{s}");

    // A healthy worker finishes the run: every mesh exactly once.
    let mut healthy = worker(work.path(), "healthy", &url, &[]);
    assert!(
        healthy.wait(Duration::from_secs(180)).unwrap().success(),
        "{}",
        healthy.log_text()
    );
    let s = status(&url, &[]).unwrap();
    assert_eq!(s["finished"], true, "{s}");
    assert_eq!(
        (
            s["shards"]["done"].as_u64(),
            s["shards"]["quarantined"].as_u64()
        ),
        (Some(6), Some(0))
    );
    assert!(verify(&out));
    let held = holders(&out);
    assert_eq!(held.len(), 12);
    for (id, shards) in &held {
        assert_eq!(shards.len(), 1, "{id} is in {shards:?}");
    }
}

/// A coordinator that hears from no worker for two lease times (here: frozen with SIGSTOP, as a
/// coordinator cut off from every worker is) counts no attempt for the leases that ran out
/// meanwhile: with one attempt allowed, a counted one would quarantine a shard.
#[test]
fn a_coordinator_cut_off_from_every_worker_for_two_leases_counts_no_attempt() {
    let (work, meshes, out) = setup(12);
    let (m, o) = (meshes.to_str().unwrap(), out.to_str().unwrap());
    let (c, url) = coordinator(
        work.path(),
        "c",
        &coordinator_args(
            m,
            o,
            &[
                "--no-speculate",
                "--shard-size",
                "4",
                "--lease-secs",
                "1",
                "--max-attempts",
                "1",
            ],
        ),
    );
    let _a = worker(work.path(), "a", &url, &[]);
    let _b = worker(work.path(), "b", &url, &[]);
    wait_for(&url, Duration::from_secs(60), "two leases", |s| {
        s["shards"]["leased"] == 2
    });
    c.signal("-STOP");
    std::thread::sleep(Duration::from_millis(2500));
    c.signal("-CONT");
    let s = wait_for(&url, Duration::from_secs(180), "the run to finish", |s| {
        s["finished"] == true
    });
    assert_eq!(s["shards"]["quarantined"], 0, "{s}\n{}", c.log_text());
    assert_eq!(s["shards"]["done"], 3, "{s}");
    assert!(verify(&out));
    let held = holders(&out);
    assert_eq!(held.len(), 12);
    for (id, shards) in &held {
        assert_eq!(shards.len(), 1, "{id} is in {shards:?}");
    }
}

#[test]
fn a_lease_held_past_its_maximum_lifetime_is_taken_back_as_a_failed_attempt() {
    // One shard that takes its worker several seconds (96 meshes), which may hold a lease
    // for one second: renewed in time, it is still taken back.
    let (work, meshes, out) = setup(96);
    let (m, o) = (meshes.to_str().unwrap(), out.to_str().unwrap());
    let args = coordinator_args(
        m,
        o,
        &[
            "--no-speculate",
            "--shard-size",
            "96",
            "--lease-secs",
            "1",
            "--max-lease-secs",
            "1",
            "--max-attempts",
            "2",
        ],
    );
    let (_c, url) = coordinator(work.path(), "c", &args);
    let mut w = worker(work.path(), "w", &url, &[]);
    let s = wait_for(&url, Duration::from_secs(180), "the run to end", |s| {
        s["finished"] == true
    });
    let log = w.log_text();
    assert_eq!(s["shards"]["quarantined"], 1, "{s}\n{log}");
    let errors = s["quarantine"][0]["errors"].as_array().unwrap();
    let said = errors
        .iter()
        .filter(|e| e.as_str().unwrap().contains("maximum lifetime of 1 s"))
        .count();
    assert_eq!(said, 2, "each attempt says why it ended: {errors:?}");
    // The worker was told no and dropped the shard unpublished; the run still ends for it.
    assert!(log.contains("lease lost"), "{log}");
    assert!(!log.contains("committed"), "{log}");
    assert!(w.wait(Duration::from_secs(60)).unwrap().success(), "{log}");
    assert!(out.join("manifest.json").exists());
}

#[test]
fn a_worker_fetching_from_a_frozen_coordinator_drops_the_shard_when_its_lease_lapses() {
    // Long enough a shard that the worker is still fetching meshes when the coordinator
    // freezes; the connection stays open, so only the worker's own lease clock can end it.
    let (work, meshes, out) = setup(96);
    let (m, o) = (meshes.to_str().unwrap(), out.to_str().unwrap());
    let args = coordinator_args(
        m,
        o,
        &[
            "--no-speculate",
            "--shard-size",
            "96",
            "--lease-secs",
            "2",
            "--max-attempts",
            "1",
        ],
    );
    let (c, url) = coordinator(work.path(), "c", &args);
    // Its retries alone would keep it waiting on the frozen coordinator for ten minutes.
    let w = worker(work.path(), "w", &url, &["--retry-secs", "600"]);
    wait_for(&url, Duration::from_secs(60), "a lease", |s| {
        s["shards"]["leased"] == 1
    });
    // The coordinator counts the lease before its answer reaches the worker: freezing it in
    // between (a loaded machine) would leave a worker that never held the shard.
    let start = std::time::Instant::now();
    while !w.log_text().contains("working on shard") {
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "the worker never received its lease:\n{}",
            w.log_text()
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    c.signal("-STOP");
    let start = std::time::Instant::now();
    while !w
        .log_text()
        .contains("dropped, not published: the lease lapsed")
    {
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "the worker still waits on the frozen coordinator:\n{}",
            w.log_text()
        );
        std::thread::sleep(Duration::from_millis(200));
    }
    c.signal("-CONT");
    let s = wait_for(&url, Duration::from_secs(180), "the run to finish", |s| {
        s["finished"] == true
    });
    assert_eq!(s["shards"]["quarantined"], 0, "{s}\n{}", w.log_text());
    assert_eq!(s["shards"]["done"], 1, "{s}");
    assert!(verify(&out));
    assert_eq!(object_ids(&out).len(), 96);
}

/// `src` written again into `dir` under its own name by the shard writer, stamped with another
/// generator version and with its objects in reverse order: a whole shard of the same objects,
/// parameters and seed in other bytes, as a worker of another version leaves it when it is
/// killed between publishing a shard and completing it.
fn written_by_another_version(src: &std::path::Path, dir: &std::path::Path) -> Vec<u8> {
    let r = uop_dataset::ShardReader::open(src).unwrap();
    let m = r.metadata().unwrap().clone();
    let mut records = r.read_objects().into_result().unwrap();
    records.reverse();
    let meta = uop_dataset::ShardProvenance {
        shard_index: m.shard_index,
        generator_version: "uop-labeler 0.0.1".into(),
        params_json: m.params_json,
        params_sha256: m.params_sha256,
        seed: m.seed,
    };
    let name = src.file_name().unwrap().to_str().unwrap();
    std::fs::create_dir_all(dir).unwrap();
    let mut w = uop_dataset::ShardWriter::create(dir, name, meta).unwrap();
    for rec in &records {
        w.write(rec).unwrap();
    }
    w.finish().unwrap();
    std::fs::read(dir.join(name)).unwrap()
}

#[test]
fn a_shard_left_at_its_name_by_another_version_is_adopted_and_committed_as_it_is() {
    // Before, a file at a shard's name with other bytes than the new attempt's was refused on
    // every attempt: the workers faulted on it until they gave up, and the run ended without
    // the shard or a manifest.
    let (work, meshes, out) = setup(4);
    let first = work.path().join("first");
    run_local(&meshes, &first, "1");
    let name = "shard-00000.mcap";
    let orphan = written_by_another_version(&first.join(name), &out);
    assert_ne!(orphan, std::fs::read(first.join(name)).unwrap());
    let before = identity(&out.join(name));
    run_local(&meshes, &out, "1");

    // The file there stands for the shard: kept as it was, and the record lists it as it is.
    assert!(
        identity(&out.join(name)) == before,
        "the orphan is untouched"
    );
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("manifest.json")).unwrap()).unwrap();
    let entry = manifest["shards"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["file"] == name)
        .unwrap_or_else(|| panic!("{name} in {manifest}"))
        .clone();
    let (sha, bytes) = uop_dataset::sha256_file(&out.join(name)).unwrap();
    assert_eq!(entry["sha256"], sha, "{entry}");
    assert_eq!(entry["bytes"], bytes, "{entry}");
    assert_eq!(entry["generator_version"], "uop-labeler 0.0.1", "{entry}");
    assert_eq!(manifest["total_shards"], 2, "{manifest}");
    assert!(verify(&out), "the manifest agrees with the files");
    assert_eq!(
        holders(&out),
        holders(&first),
        "every object once, where it was"
    );
    let failures = std::fs::read_to_string(out.join("failures.json")).unwrap();
    assert_eq!(failures.trim(), "[]", "{failures}");
}

#[test]
fn a_stray_file_at_a_shards_name_quarantines_it_once_with_the_way_out_and_a_resume_labels_it() {
    // Before, every worker faulted on the stray file, was fenced and gave up: the run never
    // ended, and the message named no way out.
    let (work, meshes, out) = setup(4);
    let (m, o) = (meshes.to_str().unwrap(), out.to_str().unwrap());
    let state = work.path().join("job.redb");
    let args = coordinator_args(
        m,
        o,
        &["--state", state.to_str().unwrap(), "--no-speculate"],
    );
    std::fs::create_dir_all(&out).unwrap();
    let stray = out.join("shard-00001.mcap");
    let text = b"notes saved under the wrong name".to_vec();
    std::fs::write(&stray, &text).unwrap();
    let (c1, url) = coordinator(work.path(), "c1", &args);
    let mut a = worker(work.path(), "a", &url, &[]);
    assert!(
        a.wait(Duration::from_secs(120)).unwrap().success(),
        "{}",
        a.log_text()
    );
    let s = wait_for(&url, Duration::from_secs(20), "the run's record", |s| {
        s["finished"] == true
    });
    assert_eq!(
        (&s["shards"]["done"], &s["shards"]["quarantined"]),
        (&1.into(), &1.into()),
        "{s}"
    );
    // No fault of the worker's: it was not fenced, and it labelled the shard once.
    let wa = worker_status(&s, "a");
    assert_eq!(wa["faults"], 0, "{wa}");
    assert_eq!(wa["last_fault"], "", "{wa}");
    assert_eq!(
        a.log_text()
            .matches("reported: the shard's name is taken")
            .count(),
        1
    );
    assert_eq!(std::fs::read(&stray).unwrap(), text, "never replaced");
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("failures.json")).unwrap()).unwrap();
    let report = report.as_array().unwrap();
    assert_eq!(report.len(), 2, "the shard's two objects: {report:?}");
    let way_out = format!("move or delete {}, then resume", stray.display());
    for f in report {
        assert_eq!(f["kind"], "quarantined", "{f}");
        assert!(f["reason"].as_str().unwrap().contains(&way_out), "{f}");
    }
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("manifest.json")).unwrap()).unwrap();
    assert_eq!(manifest["total_shards"], 1, "{manifest}");
    drop(c1);

    // The way out: the file moved away, the job resumed.
    std::fs::rename(&stray, work.path().join("notes.txt")).unwrap();
    let (_c2, url) = coordinator(work.path(), "c2", &args);
    let mut b = worker(work.path(), "b", &url, &[]);
    assert!(
        b.wait(Duration::from_secs(120)).unwrap().success(),
        "{}",
        b.log_text()
    );
    let s = wait_for(&url, Duration::from_secs(20), "the run's record", |s| {
        s["finished"] == true
    });
    assert_eq!(s["shards"]["done"], 2, "{s}");
    assert_eq!(s["shards"]["quarantined"], 0, "{s}");
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("manifest.json")).unwrap()).unwrap();
    assert_eq!(manifest["total_shards"], 2, "{manifest}");
    assert!(verify(&out));
    assert_eq!(object_ids(&out).len(), 4);
    let failures = std::fs::read_to_string(out.join("failures.json")).unwrap();
    assert_eq!(failures.trim(), "[]", "{failures}");
}

#[test]
fn a_coordinator_that_cannot_read_a_stored_shard_says_retry_and_takes_the_completion_later() {
    use uop_proto::farm::v1 as pb;
    let (work, meshes, out) = setup(2);
    let (m, o) = (meshes.to_str().unwrap(), out.to_str().unwrap());
    let (_c, url) = coordinator(
        work.path(),
        "c",
        &coordinator_args(m, o, &["--no-speculate", "--lease-secs", "60"]),
    );
    let rt = tokio::runtime::Runtime::new().unwrap();
    let mut c = raw_client(&rt, &url);
    let reg = rt
        .block_on(c.register(pb::RegisterRequest {
            name: "w".into(),
            threads: 1,
            version: String::new(),
            ..Default::default()
        }))
        .unwrap()
        .into_inner();
    let job = reg.job.unwrap();
    let lease = rt
        .block_on(c.lease(pb::LeaseRequest {
            worker_id: reg.worker_id.clone(),
        }))
        .unwrap()
        .into_inner();
    // The coordinator checks the stored object's size and checksum against the summary, and
    // the summary against the lease: these bytes need not be a shard.
    let bytes = work.path().join("bytes");
    std::fs::write(&bytes, b"the shard as published").unwrap();
    let (sha256, size) = uop_dataset::sha256_file(&bytes).unwrap();
    let name = format!("shard-{:05}.mcap", lease.shard);
    let file = out.join(&name);
    let ids: Vec<String> = lease.objects.iter().map(|o| o.object_id.clone()).collect();
    let complete = pb::CompleteRequest {
        worker_id: reg.worker_id.clone(),
        shard: lease.shard,
        attempt: lease.attempt,
        location: file.display().to_string(),
        summary: Some(pb::ShardSummary {
            file: name,
            shard_index: lease.shard as u64,
            sha256,
            bytes: size,
            objects: ids.len() as u64,
            object_ids: ids,
            params_sha256: job.params_sha256,
            ..Default::default()
        }),
        lease_secret: lease.lease_secret.clone(),
        ..Default::default()
    };
    // A directory under the shard's name: the coordinator's own read fails with an I/O error
    // (EISDIR), as on a volume that fails reads for a while.
    std::fs::create_dir_all(&file).unwrap();
    let e = rt.block_on(c.complete(complete.clone())).unwrap_err();
    // Before: FAILED_PRECONDITION ("not committed"), on which a worker drops a valid shard.
    assert_eq!(e.code(), tonic::Code::Unavailable, "{e}");
    assert!(
        e.message().contains("cannot read") && e.message().contains(o),
        "{e}"
    );
    let s = status(&url, &[]).unwrap();
    assert_eq!(
        (&s["shards"]["leased"], &s["shards"]["done"]),
        (&1.into(), &0.into()),
        "the lease is kept: {s}"
    );
    assert_eq!(worker_status(&s, "w")["last_fault"], "", "{s}");
    // Readable again: the same completion, retried, commits.
    std::fs::remove_dir(&file).unwrap();
    std::fs::copy(&bytes, &file).unwrap();
    rt.block_on(c.complete(complete)).unwrap();
    let s = wait_for(&url, Duration::from_secs(20), "the run's record", |s| {
        s["finished"] == true
    });
    assert_eq!(s["shards"]["done"], 1, "{s}");
    assert!(out.join("manifest.json").is_file());
}

/// Simulated workers (no labelling: each writes a small file at its shard's name and completes
/// it) against a coordinator killed with SIGKILL at a different moment each round, mid-stream
/// of completions, then restarted on the same state. Group commit answers a Complete only once
/// it is durable: no shard whose Complete was answered is ever handed out again, and the
/// manifest lists every one of them.
#[test]
fn a_coordinator_killed_at_any_moment_loses_no_acknowledged_commit() {
    use std::collections::BTreeSet;
    use std::sync::{Arc, Mutex};
    use uop_proto::farm::v1 as pb;
    let work = tempfile::tempdir().unwrap();
    let meshes = work.path().join("meshes");
    std::fs::create_dir_all(&meshes).unwrap();
    // Never read: the simulated workers fetch nothing.
    for i in 0..400 {
        std::fs::write(meshes.join(format!("m{i:03}.obj")), "v 0 0 0\n").unwrap();
    }
    let out = work.path().join("out");
    let (m, o) = (meshes.to_str().unwrap(), out.to_str().unwrap());
    let port = free_port();
    let url = format!("http://127.0.0.1:{port}");
    let args = coordinator_args(m, o, &["--shard-size", "1", "--lease-secs", "60"]);
    let acked: Arc<Mutex<BTreeSet<u32>>> = Arc::default();
    let rt = tokio::runtime::Runtime::new().unwrap();

    /// Leases and completes shards until the coordinator stops answering (or the job ends);
    /// returns the shards it was handed.
    async fn simulated(
        url: String,
        out: std::path::PathBuf,
        acked: Arc<Mutex<BTreeSet<u32>>>,
        n: u32,
    ) -> Vec<u32> {
        use sha2::{Digest, Sha256};
        let mut leased = Vec::new();
        let Ok(mut c) = pb::farm_client::FarmClient::connect(url).await else {
            return leased;
        };
        let Ok(reg) = c
            .register(pb::RegisterRequest {
                name: format!("sim-{n}"),
                threads: 1,
                ..Default::default()
            })
            .await
        else {
            return leased;
        };
        let reg = reg.into_inner();
        let job = reg.job.unwrap();
        loop {
            let Ok(l) = c
                .lease(pb::LeaseRequest {
                    worker_id: reg.worker_id.clone(),
                })
                .await
            else {
                return leased;
            };
            let l = l.into_inner();
            match l.outcome() {
                pb::lease_response::Outcome::Leased => {}
                pb::lease_response::Outcome::Finished => return leased,
                _ => {
                    tokio::time::sleep(Duration::from_millis(20)).await;
                    continue;
                }
            }
            leased.push(l.shard);
            // A little labelling time, so that the kills land while completions stream in.
            tokio::time::sleep(Duration::from_millis(20)).await;
            let name = format!("shard-{:05}.mcap", l.shard);
            let bytes = format!("shard {} attempt {}", l.shard, l.attempt).into_bytes();
            let path = out.join(&name);
            // A retried attempt finds its predecessor's file: the same name, other bytes.
            let _ = std::fs::remove_file(&path);
            std::fs::write(&path, &bytes).unwrap();
            let req = pb::CompleteRequest {
                worker_id: reg.worker_id.clone(),
                shard: l.shard,
                attempt: l.attempt,
                location: path.display().to_string(),
                summary: Some(pb::ShardSummary {
                    file: name,
                    sha256: hex::encode(Sha256::digest(&bytes)),
                    bytes: bytes.len() as u64,
                    objects: l.objects.len() as u64,
                    object_ids: l.objects.iter().map(|o| o.object_id.clone()).collect(),
                    shard_index: l.shard as u64,
                    params_sha256: job.params_sha256.clone(),
                    ..Default::default()
                }),
                lease_secret: l.lease_secret.clone(),
                ..Default::default()
            };
            match c.complete(req).await {
                Ok(_) => {
                    acked.lock().unwrap().insert(l.shard);
                }
                Err(_) => return leased,
            }
        }
    }

    // Kill moments spread over the run (8 workers complete about 300 shards a second here); on
    // a slower machine more rounds follow, until enough completions were acknowledged.
    let moments = [120u64, 250, 60, 300, 500, 800, 1200, 2000];
    for (round, kill_after_ms) in moments.into_iter().enumerate() {
        if round >= 4 && acked.lock().unwrap().len() >= 40 {
            break;
        }
        let c = coordinator_at(work.path(), &format!("c{round}"), port, &args);
        wait_for(&url, Duration::from_secs(30), "the coordinator", |_| true);
        let workers: Vec<_> = (0..8)
            .map(|n| rt.spawn(simulated(url.clone(), out.clone(), acked.clone(), n)))
            .collect();
        std::thread::sleep(Duration::from_millis(kill_after_ms));
        c.signal("-KILL");
        drop(c);
        for w in workers {
            let _ = rt.block_on(w);
        }
        let done = acked.lock().unwrap().len();
        assert!(done < 400, "round {round}: the job ended before the kill");
    }
    let before_last = acked.lock().unwrap().clone();
    assert!(
        before_last.len() >= 20,
        "too few completions acknowledged before the kills to test anything: {}",
        before_last.len()
    );
    // The last coordinator runs to the end: no acknowledged shard is handed out again.
    let _c = coordinator_at(work.path(), "last", port, &args);
    wait_for(&url, Duration::from_secs(30), "the coordinator", |_| true);
    let workers: Vec<_> = (0..8)
        .map(|n| rt.spawn(simulated(url.clone(), out.clone(), acked.clone(), n)))
        .collect();
    let mut again = BTreeSet::new();
    for w in workers {
        for shard in rt.block_on(w).unwrap() {
            if before_last.contains(&shard) {
                again.insert(shard);
            }
        }
    }
    assert!(
        again.is_empty(),
        "shards whose Complete was answered before a kill were leased again: {again:?}"
    );
    let s = wait_for(&url, Duration::from_secs(30), "the run to finish", |s| {
        s["finished"] == true
    });
    assert_eq!(s["shards"]["done"].as_u64(), Some(400), "{s}");
    let manifest: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("manifest.json")).unwrap()).unwrap();
    let listed = manifest["shards"].as_array().unwrap().len();
    assert_eq!(listed, 400, "the manifest lists every shard");
}

/// `uop bench coordinator` as an operator runs it, small: every shard's cycle is done once
/// across the kill and restart half-way, and the figures it reports are there and sane.
#[test]
fn the_coordinator_benchmark_runs_every_shard_once_across_its_restart() {
    let work = tempfile::tempdir().unwrap();
    let state = work.path().join("state");
    let out = uop()
        .args(["bench", "coordinator", "--shards", "300", "--workers", "6"])
        .args(["--shard-size", "4", "--json", "--state-dir"])
        .arg(&state)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    let r: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    // Completions lost to a speculative copy are not cycles: every shard is committed once.
    assert_eq!(r["cycles"].as_u64(), Some(300), "{r}");
    for key in [
        "cycles_per_s",
        "p99_complete_ms",
        "restart_s",
        "state_bytes_per_shard",
        "peak_rss_bytes",
        "status_bytes",
        "batches_per_group",
        // The run's record was made, its manifest written entry by entry.
        "manifest_bytes",
    ] {
        assert!(r[key].as_f64().is_some_and(|v| v > 0.0), "{key}: {r}");
    }
    assert!(r["status_bytes"].as_u64().unwrap() <= 64 << 10, "{r}");
    // The state is left for a look, and a second run into it is refused.
    let again = uop()
        .args(["bench", "coordinator", "--shards", "10", "--state-dir"])
        .arg(&state)
        .output()
        .unwrap();
    assert!(!again.status.success());
    assert!(
        String::from_utf8_lossy(&again.stderr).contains("empty state directory"),
        "{}",
        String::from_utf8_lossy(&again.stderr)
    );
}

/// Puts every file under `dir` into bucket `uop` of the moto server at `port`, under
/// `prefix`, by its path below `dir`.
fn upload(port: u16, dir: &std::path::Path, prefix: &str) {
    use object_store::{ObjectStoreExt, PutPayload};
    let store = object_store::aws::AmazonS3Builder::new()
        .with_endpoint(format!("http://127.0.0.1:{port}"))
        .with_allow_http(true)
        .with_access_key_id("test")
        .with_secret_access_key("test")
        .with_region("us-east-1")
        .with_bucket_name("uop")
        .build()
        .unwrap();
    let rt = tokio::runtime::Runtime::new().unwrap();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let path = e.unwrap().path();
            if path.is_dir() {
                stack.push(path);
                continue;
            }
            let rel = path.strip_prefix(dir).unwrap().to_str().unwrap();
            let key = object_store::path::Path::from(format!("{prefix}/{rel}"));
            let body = PutPayload::from(std::fs::read(&path).unwrap());
            rt.block_on(store.put(&key, body)).unwrap();
        }
    }
}

/// moto's settings as the coordinator's environment carries them (the workers get none).
fn moto_env(endpoint: &str) -> [(&'static str, &str); 5] {
    [
        ("AWS_ENDPOINT_URL", endpoint),
        ("AWS_ALLOW_HTTP", "true"),
        ("AWS_ACCESS_KEY_ID", "test"),
        ("AWS_SECRET_ACCESS_KEY", "test"),
        ("AWS_REGION", "us-east-1"),
    ]
}

/// Runs one worker against a coordinator of `args` (with `env`) to the end of the run; returns
/// the final status.
fn run_farm(
    work: &std::path::Path,
    tag: &str,
    args: &[&str],
    env: &[(&str, &str)],
) -> serde_json::Value {
    let (_c, url, _) = coordinator_with_env(work, tag, args, env);
    let mut w = worker(work, tag, &url, &[]);
    assert!(
        w.wait(Duration::from_secs(180)).unwrap().success(),
        "{}",
        w.log_text()
    );
    wait_for(&url, Duration::from_secs(30), "the run's record", |s| {
        s["finished"] == true
    })
}

#[test]
fn a_catalog_on_s3_is_read_by_the_workers_and_gives_the_directorys_shards() {
    let work = tempfile::tempdir().unwrap();
    let Some((_moto, port)) = moto(work.path(), "uop") else {
        return;
    };
    let meshes = work.path().join("meshes");
    synth(&meshes, 6);
    // The prefix ends in the directory's name: top-level meshes have the same source.
    upload(port, &meshes, "catalogs/meshes");
    let endpoint = format!("http://127.0.0.1:{port}");
    let env = moto_env(&endpoint);
    let common = ["--shard-size", "2", "--lease-secs", "5", "--no-speculate"];
    let (local, s3) = (work.path().join("local"), work.path().join("s3"));
    let (l, s) = (local.to_str().unwrap(), s3.to_str().unwrap());
    let mut args = vec!["--meshes", meshes.to_str().unwrap(), "--out", l];
    args.extend_from_slice(&common);
    args.extend_from_slice(&FAST);
    let from_dir = run_farm(work.path(), "dir", &args, &[]);
    let mut args = vec!["--catalog", "s3://uop/catalogs/meshes", "--out", s];
    args.extend_from_slice(&common);
    args.extend_from_slice(&FAST);
    let from_s3 = run_farm(work.path(), "s3", &args, &env);

    let (a, b) = (shard_files(&local), shard_files(&s3));
    assert_eq!(a.len(), 3);
    assert_eq!(b.len(), a.len());
    for (x, y) in a.iter().zip(&b) {
        assert_eq!(
            std::fs::read(x).unwrap(),
            std::fs::read(y).unwrap(),
            "{} differs from the directory's",
            y.display()
        );
    }
    assert!(verify(&s3));
    assert_eq!(from_s3["objects"]["failed"], 0, "{from_s3}");
    // The data path: the directory's meshes all went through the coordinator, the store's
    // none; the RPCs are what is left.
    let bytes = |s: &serde_json::Value, k: &str| s["coordinator_bytes"][k].as_u64().unwrap();
    let mesh_total: u64 = std::fs::read_dir(&meshes)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| uop_proto::catalog::is_mesh(p))
        .map(|p| std::fs::metadata(p).unwrap().len())
        .sum();
    assert_eq!(bytes(&from_dir, "mesh_served"), mesh_total, "{from_dir}");
    assert_eq!(bytes(&from_s3, "mesh_served"), 0, "{from_s3}");
    assert!(bytes(&from_s3, "rpc") > 0);
    for (what, s) in [("directory", &from_dir), ("s3", &from_s3)] {
        eprintln!(
            "bytes through the coordinator per object, catalog in a {what}: {:.0} mesh, {:.0} RPC (mesh included)",
            bytes(s, "mesh_served") as f64 / 6.0,
            bytes(s, "rpc") as f64 / 6.0
        );
    }
}

#[test]
fn an_object_overwritten_after_the_listing_fails_as_changed_and_is_not_labelled() {
    let work = tempfile::tempdir().unwrap();
    let Some((_moto, port)) = moto(work.path(), "uop") else {
        return;
    };
    let meshes = work.path().join("meshes");
    synth(&meshes, 4);
    upload(port, &meshes, "m");
    let endpoint = format!("http://127.0.0.1:{port}");
    let env = moto_env(&endpoint);
    let out = work.path().join("out");
    let mut args = vec!["--catalog", "s3://uop/m", "--out", out.to_str().unwrap()];
    args.extend_from_slice(&["--shard-size", "4", "--no-speculate"]);
    args.extend_from_slice(&FAST);
    // Listed by the coordinator, then overwritten before any worker reads it: the same size,
    // other bytes (a still valid mesh, so only the listed ETag tells it from the one listed).
    let (_c, url, _) = coordinator_with_env(work.path(), "c", &args, &env);
    let mut names: Vec<String> = std::fs::read_dir(&meshes)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".obj"))
        .collect();
    names.sort();
    let victim = names[0].clone();
    let text = std::fs::read(meshes.join(&victim)).unwrap();
    let mut changed = text.clone();
    // One digit of the first vertex: the same size, still a mesh.
    let at = text
        .windows(2)
        .position(|w| w == b"v ")
        .and_then(|v| text[v..].iter().position(u8::is_ascii_digit).map(|d| v + d))
        .expect("a vertex with a digit");
    changed[at] = if text[at] == b'1' { b'2' } else { b'1' };
    let tweaked = work.path().join("tweaked");
    std::fs::create_dir_all(&tweaked).unwrap();
    std::fs::write(tweaked.join(&victim), &changed).unwrap();
    upload(port, &tweaked, "m");
    let mut w = worker(work.path(), "w", &url, &[]);
    assert!(
        w.wait(Duration::from_secs(180)).unwrap().success(),
        "{}",
        w.log_text()
    );
    let s = wait_for(&url, Duration::from_secs(30), "the run's record", |s| {
        s["finished"] == true
    });
    assert_eq!(s["objects"]["failed"], 1, "{s}");
    assert_eq!(s["objects"]["failed_by_kind"]["changed"], 1, "{s}");
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("failures.json")).unwrap()).unwrap();
    let f = &report.as_array().unwrap()[0];
    assert_eq!(f["path"], victim.as_str());
    assert_eq!(f["kind"], "changed");
    assert!(
        f["reason"]
            .as_str()
            .unwrap()
            .contains("overwritten since the catalog was listed"),
        "{f}"
    );
    // Labelled: the other three, and not the changed one under its old id.
    assert_eq!(object_ids(&out).len(), 3);
}

/// What [`expiring_proxy`] did with each signed GET: the key, and whether it was refused.
type ProxyLog = std::sync::Arc<std::sync::Mutex<Vec<(String, bool)>>>;

/// A proxy in front of moto on `upstream` that refuses the first presigned GET of each key
/// with the 403 S3 gives an expired URL (moto does not expire presigned URLs) and passes every
/// other request through, one request a connection (it asks both ends for `Connection:
/// close`, so each request is seen). Returns its port and its log.
fn expiring_proxy(upstream: u16) -> (u16, ProxyLog) {
    use std::io::{Read, Write};
    let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let port = listener.local_addr().unwrap().port();
    let log: ProxyLog = Default::default();
    let seen = log.clone();
    std::thread::spawn(move || {
        for client in listener.incoming() {
            let Ok(mut client) = client else { continue };
            let log = seen.clone();
            std::thread::spawn(move || {
                // The request's head, and what came after it in the same reads.
                let mut buf = Vec::new();
                let mut chunk = [0u8; 8192];
                let end = loop {
                    if let Some(i) = buf.windows(4).position(|w| w == b"\r\n\r\n") {
                        break i + 4;
                    }
                    match client.read(&mut chunk) {
                        Ok(0) | Err(_) => return,
                        Ok(n) => buf.extend_from_slice(&chunk[..n]),
                    }
                };
                let head = String::from_utf8_lossy(&buf[..end]).into_owned();
                let mut line = head.lines().next().unwrap_or("").split(' ');
                let (method, target) = (line.next().unwrap_or(""), line.next().unwrap_or(""));
                if method == "GET" && target.contains("X-Amz-Signature=") {
                    let key = target.split('?').next().unwrap_or("").to_string();
                    let mut log = log.lock().unwrap();
                    let first = !log.iter().any(|(k, _)| *k == key);
                    log.push((key, first));
                    drop(log);
                    if first {
                        let body = "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<Error><Code>AccessDenied</Code><Message>Request has expired</Message></Error>";
                        let _ = write!(
                            client,
                            "HTTP/1.1 403 Forbidden\r\nContent-Type: application/xml\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{body}",
                            body.len()
                        );
                        return;
                    }
                }
                let mut rewritten: String = head
                    .trim_end_matches("\r\n")
                    .split("\r\n")
                    .filter(|l| !l.to_ascii_lowercase().starts_with("connection:"))
                    .map(|l| format!("{l}\r\n"))
                    .collect();
                rewritten.push_str("Connection: close\r\n\r\n");
                let Ok(mut up) = std::net::TcpStream::connect(("127.0.0.1", upstream)) else {
                    return;
                };
                if up.write_all(rewritten.as_bytes()).is_err() || up.write_all(&buf[end..]).is_err()
                {
                    return;
                }
                // The rest of a body upstream, the answer back until moto closes.
                let (mut from, mut to) = (client.try_clone().unwrap(), up.try_clone().unwrap());
                std::thread::spawn(move || {
                    let _ = std::io::copy(&mut from, &mut to);
                });
                let _ = std::io::copy(&mut up, &mut client);
                let _ = client.shutdown(std::net::Shutdown::Both);
            });
        }
    });
    (port, log)
}

#[test]
fn a_url_the_store_refuses_as_expired_is_signed_again_and_the_mesh_read() {
    let work = tempfile::tempdir().unwrap();
    let Some((_moto, port)) = moto(work.path(), "uop") else {
        return;
    };
    let meshes = work.path().join("meshes");
    synth(&meshes, 4);
    upload(port, &meshes, "m");
    let (proxy, log) = expiring_proxy(port);
    // The coordinator lists and signs through the proxy, so the workers read through it too.
    let endpoint = format!("http://127.0.0.1:{proxy}");
    let env = moto_env(&endpoint);
    let out = work.path().join("out");
    let mut args = vec!["--catalog", "s3://uop/m", "--out", out.to_str().unwrap()];
    args.extend_from_slice(&["--shard-size", "2", "--no-speculate"]);
    args.extend_from_slice(&FAST);
    let s = run_farm(work.path(), "expired", &args, &env);
    assert_eq!(s["objects"]["failed"], 0, "{s}");
    assert_eq!(s["shards"]["done"], 2, "{s}");
    assert!(verify(&out));
    assert_eq!(object_ids(&out).len(), 4);
    // Each mesh's first URL was refused, and each was then read with another GET (the URLs a
    // renewal signed again).
    let log = log.lock().unwrap().clone();
    let refused: Vec<&String> = log.iter().filter(|(_, r)| *r).map(|(k, _)| k).collect();
    assert_eq!(refused.len(), 4, "{log:?}");
    for k in refused {
        assert!(
            log.iter().any(|(k2, r)| k2 == k && !r),
            "{k} was not read again: {log:?}"
        );
    }
    // ... after asking the coordinator to sign them again, once a mesh.
    let worker_log = std::fs::read_to_string(work.path().join("worker-expired.log")).unwrap();
    assert_eq!(
        worker_log.matches("asking for fresh URLs").count(),
        4,
        "{worker_log}"
    );
}
