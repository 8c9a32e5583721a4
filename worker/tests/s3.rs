//! Shards published to a real local S3 server (moto, from PyPI; `.ci/run` installs it).

use sha2::Digest;
use std::io::{Read, Write};
use std::net::{TcpListener, TcpStream};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};
use uop_dataset::ShardSummary;
use uop_worker::output::{Claim, Output, OutputError};

struct Moto(Child, u16);

impl Drop for Moto {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn http(port: u16, req: &str) -> Option<String> {
    let mut s = TcpStream::connect(("127.0.0.1", port)).ok()?;
    s.write_all(req.as_bytes()).ok()?;
    let mut out = String::new();
    s.read_to_string(&mut out).ok()?;
    Some(out)
}

/// Starts moto on a free loopback port, or says why the test is skipped.
fn moto() -> Option<Moto> {
    let port = free_port();
    let child = Command::new("moto_server")
        .args(["-H", "127.0.0.1", "-p", &port.to_string()])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn();
    let Ok(child) = child else {
        assert!(
            std::env::var("UOP_REQUIRE_S3").is_err(),
            "moto_server is required (UOP_REQUIRE_S3 is set) but cannot be started"
        );
        eprintln!("skipping: moto_server not installed (pip install 'moto[server]')");
        return None;
    };
    let moto = Moto(child, port);
    let start = Instant::now();
    while start.elapsed() < Duration::from_secs(20) {
        if http(port, "GET / HTTP/1.0\r\n\r\n").is_some() {
            return Some(moto);
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    panic!("moto_server did not start on port {port}");
}

#[tokio::test]
async fn publish_and_read_back_through_s3() {
    let Some(m) = moto() else { return };
    let req = format!(
        "PUT /shards HTTP/1.0\r\nHost: 127.0.0.1:{}\r\nContent-Length: 0\r\n\r\n",
        m.1
    );
    let r = http(m.1, &req).unwrap();
    assert!(
        r.starts_with("HTTP/1.0 200") || r.starts_with("HTTP/1.1 200"),
        "{r}"
    );
    // The endpoint and credentials as the environment gives them in production, passed in
    // rather than set on this process.
    let env = [
        ("AWS_ENDPOINT_URL", format!("http://127.0.0.1:{}", m.1)),
        ("AWS_ALLOW_HTTP", "true".into()),
        ("AWS_ACCESS_KEY_ID", "test".into()),
        ("AWS_SECRET_ACCESS_KEY", "test".into()),
        ("AWS_REGION", "us-east-1".into()),
    ];
    let out = Output::parse_with(
        "s3://shards/run-1",
        env.iter().map(|(k, v)| (k.to_string(), v.clone())),
    )
    .unwrap();
    let dir = tempfile::tempdir().unwrap();
    let local = dir.path().join("x");
    std::fs::write(&local, b"mcap bytes").unwrap();
    // These bytes are no shard: what matters here is the store, not what a shard holds.
    let summary = |b: &[u8]| ShardSummary {
        sha256: hex::encode(sha2::Sha256::digest(b)),
        bytes: b.len() as u64,
        ..Default::default()
    };
    let p = out
        .publish(
            &local,
            "shard-00003.mcap",
            "w-1-a1",
            Claim {
                summary: &summary(b"mcap bytes"),
                seed: 0,
            },
        )
        .await
        .unwrap();
    assert_eq!(p.location, "s3://shards/run-1/shard-00003.mcap");
    assert_eq!(out.read("shard-00003.mcap").await.unwrap(), b"mcap bytes");
    assert!(out.read("shard-00004.mcap").await.is_err());
    // What the coordinator checks: size and ETag by a HEAD.
    let stored = out.stat("shard-00003.mcap").await.unwrap();
    assert_eq!(stored.bytes, 10);
    assert!(
        stored.etag.is_some() && stored.etag == p.etag,
        "{stored:?} {p:?}"
    );
    assert!(out.stat("shard-00004.mcap").await.is_err());
    // A second writer with other bytes is refused by the conditional put, and what is there
    // does not verify as its shard: refused, naming it and the way out; the first stays.
    std::fs::write(&local, b"late bytes").unwrap();
    let e = out
        .publish(
            &local,
            "shard-00003.mcap",
            "w-2-a2",
            Claim {
                summary: &summary(b"late bytes"),
                seed: 0,
            },
        )
        .await
        .unwrap_err();
    assert!(matches!(e, OutputError::Taken { .. }), "{e}");
    assert!(
        e.to_string()
            .contains("move or delete s3://shards/run-1/shard-00003.mcap"),
        "{e}"
    );
    assert_eq!(out.read("shard-00003.mcap").await.unwrap(), b"mcap bytes");
    // The same bytes again are accepted as already published.
    std::fs::write(&local, b"mcap bytes").unwrap();
    let again = out
        .publish(
            &local,
            "shard-00003.mcap",
            "w-3-a3",
            Claim {
                summary: &summary(b"mcap bytes"),
                seed: 0,
            },
        )
        .await
        .unwrap();
    assert_eq!(again.etag, p.etag);
    assert!(again.adopted);

    // A run's manifest, larger than one part, goes up as a multipart upload and comes back
    // byte for byte; a small one in one put; either replaces what was there.
    let big: Vec<u8> = (0..uop_worker::output::UPLOAD_PART_BYTES * 2 + 12_345)
        .map(|i| (i % 251) as u8)
        .collect();
    std::fs::write(&local, &big).unwrap();
    let at = out.write_file("manifest.json", &local).await.unwrap();
    assert_eq!(at, "s3://shards/run-1/manifest.json");
    assert!(out.read("manifest.json").await.unwrap() == big);
    std::fs::write(&local, b"{}\n").unwrap();
    out.write_file("manifest.json", &local).await.unwrap();
    assert_eq!(out.read("manifest.json").await.unwrap(), b"{}\n");
    // A local file that is not there is an error naming the manifest's location.
    let e = out
        .write_file("manifest.json", &dir.path().join("gone"))
        .await
        .unwrap_err();
    assert!(e.to_string().contains("manifest.json"), "{e}");
}
