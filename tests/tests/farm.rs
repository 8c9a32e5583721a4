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

    let mut ids = object_ids(&two);
    assert_eq!(ids.len(), 10, "every object once");
    ids.sort();
    ids.dedup();
    assert_eq!(ids.len(), 10, "no object twice");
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
fn a_killed_worker_loses_nothing() {
    let (work, meshes, out) = setup(8);
    let (m, o) = (meshes.to_str().unwrap(), out.to_str().unwrap());
    let (_c, url) = coordinator(
        work.path(),
        "c",
        &coordinator_args(m, o, &["--no-speculate"]),
    );
    let a = worker(work.path(), "a", &url, &[]);
    wait_for(&url, Duration::from_secs(60), "a lease", |s| {
        s["shards"]["leased"] == 1
    });
    std::thread::sleep(Duration::from_millis(300));
    a.signal("-KILL");
    drop(a);
    let _b = worker(work.path(), "b", &url, &[]);
    let s = wait_for(&url, Duration::from_secs(120), "the run to finish", |s| {
        s["finished"] == true
    });
    assert_eq!(s["shards"]["done"], 4);
    manifest(&out);
    let mut ids = object_ids(&out);
    ids.sort();
    ids.dedup();
    assert_eq!(ids.len(), 8);
    assert!(verify(&out));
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
    manifest(&out);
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
    a.signal("-CONT");
    std::thread::sleep(Duration::from_millis(3000));
    let log = a.log_text();
    assert!(
        log.contains("lease lost") || log.contains("completion refused"),
        "the paused worker was not refused:\n{log}"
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
    let args = coordinator_args(m, "s3://uop/run-1", &["--state", state.to_str().unwrap()]);
    let (_c, url) = coordinator(work.path(), "c", &args);
    let endpoint = format!("http://127.0.0.1:{port}");
    let env = [
        ("AWS_ENDPOINT_URL", endpoint.as_str()),
        ("AWS_ALLOW_HTTP", "true"),
        ("AWS_ACCESS_KEY_ID", "test"),
        ("AWS_SECRET_ACCESS_KEY", "test"),
        ("AWS_REGION", "us-east-1"),
    ];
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
    for (k, v) in env {
        std::env::set_var(k, v);
    }
    let store = uop_worker::output::Output::parse("s3://uop/run-1").unwrap();
    let local = work.path().join("downloaded");
    std::fs::create_dir_all(&local).unwrap();
    let rt = tokio::runtime::Runtime::new().unwrap();
    for k in 0..2 {
        let name = format!("shard-{k:05}.mcap");
        let bytes = rt.block_on(store.read(&name)).unwrap();
        std::fs::write(local.join(&name), bytes).unwrap();
    }
    manifest(&local);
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
