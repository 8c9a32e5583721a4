//! Real coordinator and worker processes on loopback, and the `uop` calls the farm suites make
//! around them (synthesising meshes, reading status, listing shards).

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

pub use crate::bin::uop;

/// A child process killed when dropped; its stderr goes to a log file.
#[derive(Debug)]
pub struct Proc {
    /// The running process.
    pub child: Child,
    /// The file its stderr (the tracing log) goes to.
    pub log: PathBuf,
}

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl Proc {
    /// The log so far (empty if it cannot be read).
    pub fn log_text(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }
    /// Sends `kill SIG` (e.g. `-TERM`) to the process; panics if that fails.
    pub fn signal(&self, sig: &str) {
        let ok = Command::new("kill")
            .args([sig, &self.child.id().to_string()])
            .status()
            .map(|s| s.success())
            .unwrap_or(false);
        assert!(ok, "kill {sig} failed");
    }
    /// Waits for the process to exit by itself.
    pub fn wait(&mut self, limit: Duration) -> Option<std::process::ExitStatus> {
        let start = Instant::now();
        while start.elapsed() < limit {
            if let Ok(Some(st)) = self.child.try_wait() {
                return Some(st);
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        None
    }
}

/// Writes `count` generated meshes to `dir` with `uop synth`.
pub fn synth(dir: &Path, count: u64) {
    let out = uop()
        .args([
            "synth",
            "--out",
            dir.to_str().unwrap(),
            "--count",
            &count.to_string(),
        ])
        .output()
        .unwrap();
    assert!(out.status.success());
}

/// Starts `uop coordinator ARGS` on free loopback ports; returns it and its gRPC URL.
pub fn coordinator(work: &Path, tag: &str, args: &[&str]) -> (Proc, String) {
    let (proc, grpc, _) = coordinator_served(work, tag, args);
    (proc, grpc)
}

/// [`coordinator`], also returning where its metrics are served (`HOST:PORT`).
pub fn coordinator_served(work: &Path, tag: &str, args: &[&str]) -> (Proc, String, String) {
    coordinator_with_env(work, tag, args, &[])
}

/// [`coordinator_served`], with `env` added to the coordinator's environment only.
pub fn coordinator_with_env(
    work: &Path,
    tag: &str,
    args: &[&str],
    env: &[(&str, &str)],
) -> (Proc, String, String) {
    let log = work.join(format!("coordinator-{tag}.log"));
    let mut child = uop()
        .envs(env.iter().copied())
        .arg("coordinator")
        .args(["--listen", "127.0.0.1:0", "--metrics-listen", "127.0.0.1:0"])
        .args(args)
        .stdout(Stdio::piped())
        .stderr(std::fs::File::create(&log).unwrap())
        .spawn()
        .unwrap();
    let stdout = child.stdout.take().unwrap();
    let mut line = String::new();
    BufReader::new(stdout).read_line(&mut line).unwrap();
    let proc = Proc { child, log };
    let grpc = line
        .split_whitespace()
        .find_map(|w| w.strip_prefix("grpc="))
        .unwrap_or_else(|| panic!("coordinator did not start: {line:?} {}", proc.log_text()))
        .to_string();
    let metrics = line
        .split_whitespace()
        .find_map(|w| w.strip_prefix("metrics="))
        .unwrap_or_default()
        .to_string();
    (proc, format!("http://{grpc}"), metrics)
}

/// The body of `GET /metrics` from `addr` (`HOST:PORT`), over plain HTTP/1.0.
pub fn scrape(addr: &str) -> String {
    use std::io::{Read, Write};
    let mut s = std::net::TcpStream::connect(addr).expect("metrics listener");
    s.set_read_timeout(Some(std::time::Duration::from_secs(10)))
        .unwrap();
    write!(s, "GET /metrics HTTP/1.0\r\nHost: {addr}\r\n\r\n").unwrap();
    let mut text = String::new();
    s.read_to_string(&mut text).unwrap();
    text.split_once("\r\n\r\n")
        .map(|(_, body)| body.to_string())
        .unwrap_or(text)
}

/// Starts the coordinator on a fixed port (to restart it at the same address).
pub fn coordinator_at(work: &Path, tag: &str, port: u16, args: &[&str]) -> Proc {
    let log = work.join(format!("coordinator-{tag}.log"));
    let child = uop()
        .arg("coordinator")
        .args([
            "--listen",
            &format!("127.0.0.1:{port}"),
            "--metrics-listen",
            "127.0.0.1:0",
        ])
        .args(args)
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(&log).unwrap())
        .spawn()
        .unwrap();
    Proc { child, log }
}

/// Starts `uop worker` (one thread, scratch under `work`) against the coordinator at `url`.
pub fn worker(work: &Path, tag: &str, url: &str, extra: &[&str]) -> Proc {
    let log = work.join(format!("worker-{tag}.log"));
    let child = uop()
        .args([
            "worker",
            "--coordinator",
            url,
            "--threads",
            "1",
            "--name",
            tag,
        ])
        .arg("--scratch")
        .arg(work.join(format!("scratch-{tag}")))
        .args(extra)
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(&log).unwrap())
        .spawn()
        .unwrap();
    Proc { child, log }
}

/// The coordinator's `uop farm status --json`, or `None` while it does not answer.
pub fn status(url: &str, extra: &[&str]) -> Option<serde_json::Value> {
    let out = uop()
        .args(["farm", "status", url, "--json"])
        .args(extra)
        .output()
        .ok()?;
    if !out.status.success() {
        return None;
    }
    serde_json::from_slice(&out.stdout).ok()
}

/// Polls until `pred` holds for the status, or panics after `limit`.
pub fn wait_for(
    url: &str,
    limit: Duration,
    what: &str,
    pred: impl Fn(&serde_json::Value) -> bool,
) -> serde_json::Value {
    wait_for_with(url, &[], limit, what, pred)
}

/// [`wait_for`] with extra `uop farm status` flags (token, TLS).
pub fn wait_for_with(
    url: &str,
    extra: &[&str],
    limit: Duration,
    what: &str,
    pred: impl Fn(&serde_json::Value) -> bool,
) -> serde_json::Value {
    let start = Instant::now();
    loop {
        if let Some(s) = status(url, extra) {
            if pred(&s) {
                return s;
            }
        }
        assert!(start.elapsed() < limit, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(200));
    }
}

/// A loopback port free at the time of the call.
pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// Object ids of every shard in `dir`, via `uop dataset cat`.
pub fn object_ids(dir: &Path) -> Vec<String> {
    let out = uop()
        .args([
            "dataset",
            "cat",
            dir.to_str().unwrap(),
            "--topic",
            "annotation",
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| {
            let v: serde_json::Value = serde_json::from_str(l).unwrap();
            v["object_id"].as_str().unwrap().to_string()
        })
        .collect()
}

/// Whether `uop dataset verify` passes on `dir`.
pub fn verify(dir: &Path) -> bool {
    uop()
        .args(["dataset", "verify", dir.to_str().unwrap()])
        .output()
        .map(|o| o.status.success())
        .unwrap_or(false)
}

/// Writes the manifest of `dir` with `uop dataset manifest`; panics if that fails.
pub fn manifest(dir: &Path) {
    let out = uop()
        .args(["dataset", "manifest", dir.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// The shard files (`*.mcap`) of `dir`, sorted.
pub fn shard_files(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "mcap"))
        .collect();
    v.sort();
    v
}

/// Object id → the shard files (names) that hold it, read shard by shard with
/// `uop dataset cat`: an object labelled twice shows as two holders.
pub fn holders(dir: &Path) -> std::collections::BTreeMap<String, Vec<String>> {
    let mut m: std::collections::BTreeMap<String, Vec<String>> = Default::default();
    for shard in shard_files(dir) {
        let name = shard.file_name().unwrap().to_string_lossy().into_owned();
        for id in object_ids(&shard) {
            m.entry(id).or_default().push(name.clone());
        }
    }
    m
}

/// What tells one file from another with the same bytes: inode, modification time, bytes. A
/// file replaced by a rename or a rewrite changes at least one of them.
pub fn identity(path: &Path) -> (u64, std::time::SystemTime, Vec<u8>) {
    use std::os::unix::fs::MetadataExt;
    let meta = std::fs::metadata(path).unwrap();
    (
        meta.ino(),
        meta.modified().unwrap(),
        std::fs::read(path).unwrap(),
    )
}
