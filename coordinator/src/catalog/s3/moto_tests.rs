//! An S3 catalog against a real local S3 server (moto, from PyPI; `.ci/run` installs it and
//! sets `UOP_REQUIRE_S3=1`, without which a machine lacking it skips these tests).

use super::*;
use crate::commit::Nowhere;
use crate::jobs::{Coordinator, JobSpec};
use crate::metrics::Metrics;
use crate::service::{now_ms, FarmService};
use object_store::{ObjectStoreExt, PutPayload};
use std::io::{Read, Write};
use std::process::{Child, Command, Stdio};
use std::sync::Mutex;
use std::time::Instant;
use tonic::Request;
use uop_proto::farm::v1 as pb;
use uop_proto::farm::v1::farm_server::Farm;

struct Moto(Child, u16);

impl Drop for Moto {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// An HTTP/1.0 exchange with the server on `port`: the status line's code and the body.
fn http(port: u16, head: &str, body: &[u8]) -> Option<(u16, Vec<u8>)> {
    let mut s = std::net::TcpStream::connect(("127.0.0.1", port)).ok()?;
    s.write_all(head.as_bytes()).ok()?;
    s.write_all(body).ok()?;
    let mut out = Vec::new();
    s.read_to_end(&mut out).ok()?;
    let at = out.windows(4).position(|w| w == b"\r\n\r\n")?;
    let code = std::str::from_utf8(&out[..at])
        .ok()?
        .split_whitespace()
        .nth(1)?
        .parse()
        .ok()?;
    Some((code, out[at + 4..].to_vec()))
}

/// moto on a free loopback port with bucket `b`, or `None` (the test skips) when moto is not
/// installed and `UOP_REQUIRE_S3` is not set.
fn moto() -> Option<Moto> {
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .expect("a free port")
        .port();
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
    let m = Moto(child, port);
    let start = Instant::now();
    while start.elapsed() < Duration::from_secs(20) {
        let put =
            format!("PUT /cat HTTP/1.0\r\nHost: 127.0.0.1:{port}\r\nContent-Length: 0\r\n\r\n");
        if let Some((code, _)) = http(port, &put, b"") {
            assert_eq!(code, 200, "creating the bucket");
            return Some(m);
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    panic!("moto_server did not start on port {port}");
}

fn store(port: u16) -> Arc<AmazonS3> {
    let vars = [
        ("AWS_ENDPOINT_URL", format!("http://127.0.0.1:{port}")),
        ("AWS_ALLOW_HTTP", "true".into()),
        ("AWS_ACCESS_KEY_ID", "test".into()),
        ("AWS_SECRET_ACCESS_KEY", "test".into()),
        ("AWS_REGION", "us-east-1".into()),
    ];
    let vars = vars.into_iter().map(|(k, v)| (k.to_string(), v));
    Arc::new(store_for("s3://cat/x/meshes", vars).expect("a store"))
}

/// Writes `files` (relative path, bytes) under `dir` and under `prefix` in the store.
async fn put_both(store: &Arc<AmazonS3>, dir: &Path, prefix: &str, files: &[(String, Vec<u8>)]) {
    let mut puts = tokio::task::JoinSet::new();
    for (rel, bytes) in files {
        let at = dir.join(rel);
        std::fs::create_dir_all(at.parent().unwrap()).unwrap();
        std::fs::write(&at, bytes).unwrap();
        let (store, key, body) = (
            store.clone(),
            StorePath::from(format!("{prefix}/{rel}")),
            PutPayload::from(bytes.clone()),
        );
        puts.spawn(async move { store.put(&key, body).await.map(|_| ()) });
        // A few in flight: moto is one Python process.
        while puts.len() >= 16 {
            puts.join_next().await.unwrap().unwrap().unwrap();
        }
    }
    while let Some(r) = puts.join_next().await {
        r.unwrap().unwrap();
    }
}

/// Meshes in folders and at the top, a few keys that are no meshes, enough of them for two
/// listing pages and more (S3 gives 1,000 keys a page).
fn files() -> Vec<(String, Vec<u8>)> {
    (0..1_250)
        .map(|i| {
            let rel = match i % 5 {
                0 => format!("top-{i}.obj"),
                1 => format!("ycb/a/{i}.STL"),
                2 => format!("ycb/b/{i}.ply"),
                3 => format!("google/{i}.glb"),
                _ => format!("notes/{i}.txt"),
            };
            // Distinct bytes (and sizes), so an ETag out of line with its entry shows.
            (rel, format!("v {i} 0 0\n").repeat(1 + i % 7).into_bytes())
        })
        .collect()
}

fn md5_hex(bytes: &[u8]) -> String {
    use md5::Digest;
    hex::encode(md5::Md5::digest(bytes))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_listed_prefix_is_the_catalog_of_the_same_files_in_a_directory() {
    let Some(m) = moto() else { return };
    let store = store(m.1);
    let work = tempfile::tempdir().unwrap();
    let dir = work.path().join("meshes");
    let files = files();
    put_both(&store, &dir, "x/meshes", &files).await;
    // A neighbour of the prefix that shares its first letters: not under it.
    store
        .put(
            &StorePath::from("x/meshes-old/z.obj"),
            PutPayload::from_static(b"v"),
        )
        .await
        .unwrap();
    let started = Instant::now();
    let listed = Catalog::list_store("s3://cat/x/meshes/", store.clone())
        .await
        .unwrap();
    let secs = started.elapsed().as_secs_f64();
    let scanned = Catalog::scan(&dir).unwrap();
    assert_eq!(listed.len(), 1_000, "the meshes, not the notes");
    assert_eq!(
        listed.iter().collect::<Vec<_>>(),
        scanned.iter().collect::<Vec<_>>(),
        "same ids, paths, sources and sizes in the same order"
    );
    assert_eq!(listed.digest(), scanned.digest());
    // Each ETag is its own entry's after the sort: the MD5 of that file's bytes.
    let store_catalog = listed.store().expect("listed from a store");
    for (i, e) in listed.iter().enumerate() {
        let etag = store_catalog.etag(i).expect("moto gives MD5 ETags");
        assert!(etag.is_md5());
        let bytes = std::fs::read(dir.join(&e.rel_path)).unwrap();
        assert_eq!(
            etag.quoted(),
            format!("\"{}\"", md5_hex(&bytes)),
            "{}",
            e.rel_path
        );
    }
    eprintln!("listed 1,250 keys (1,000 meshes) from moto in {secs:.2} s");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_resumed_job_reads_its_listing_back_from_the_cache() {
    let Some(m) = moto() else { return };
    let store = store(m.1);
    let work = tempfile::tempdir().unwrap();
    let files: Vec<_> = files().into_iter().take(40).collect();
    put_both(&store, &work.path().join("meshes"), "x/meshes", &files).await;
    let url = "s3://cat/x/meshes";
    let cache = work.path().join("job.catalog");
    let (listed, how) = Catalog::open_store(url, store.clone(), &cache, false)
        .await
        .unwrap();
    assert_eq!(how, ListOpen::Read);
    assert!(cache.exists());
    // A key removed after the start: the resumed job keeps the catalog it started with, ETags
    // and all (a worker reading the missing key fails on it, as for any object gone).
    let (gone, _) = &files[1];
    store
        .delete(&StorePath::from(format!("x/meshes/{gone}")))
        .await
        .unwrap();
    let (again, how) = Catalog::open_store(url, store.clone(), &cache, true)
        .await
        .unwrap();
    assert_eq!(how, ListOpen::Cached);
    assert_eq!(again, listed, "entries and ETags");
    assert_eq!(again.digest(), listed.digest());
    let s = again.store().unwrap();
    assert_eq!(s.url(), url);
    let url0 = s
        .sign_get(&again.entry(0).rel_path, std::time::Duration::from_secs(60))
        .await
        .unwrap();
    assert!(url0.contains("/x/meshes/"), "{url0}");
    // A new job, another prefix's cache or a damaged one: listed again.
    let (fresh, how) = Catalog::open_store(url, store.clone(), &cache, false)
        .await
        .unwrap();
    assert_eq!((fresh.len(), how), (listed.len() - 1, ListOpen::Read));
    let other = "s3://cat/x";
    let (_, how) = Catalog::open_store(other, store.clone(), &cache, true)
        .await
        .unwrap();
    assert_eq!(how, ListOpen::Read, "a cache of another URL is not used");
    let (_, how) = Catalog::open_store(url, store.clone(), &cache, true)
        .await
        .unwrap();
    assert_eq!(how, ListOpen::Read, "the cache was the other URL's");
    let mut bytes = std::fs::read(&cache).unwrap();
    let last = bytes.len() - 30;
    bytes[last] ^= 1;
    std::fs::write(&cache, &bytes).unwrap();
    let (c, how) = Catalog::open_store(url, store, &cache, true).await.unwrap();
    assert_eq!(
        (how, c.len()),
        (ListOpen::Read, fresh.len()),
        "a damaged ETag column"
    );
}

/// The job tests' spec, with a lease long enough for a listing and a signing round.
fn spec() -> JobSpec {
    JobSpec {
        lease_ms: 60_000,
        ..crate::jobs::tests::spec()
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn leases_carry_urls_renewals_refresh_them_and_fetch_mesh_is_refused() {
    let Some(m) = moto() else { return };
    let store = store(m.1);
    let work = tempfile::tempdir().unwrap();
    let files: Vec<(String, Vec<u8>)> = (0..6)
        .map(|i| (format!("s/{i}.obj"), format!("v {i} 1 2\n").into_bytes()))
        .collect();
    put_both(&store, &work.path().join("meshes"), "x/meshes", &files).await;
    let catalog = Catalog::list_store("s3://cat/x/meshes", store)
        .await
        .unwrap();
    let c = Coordinator::open(&work.path().join("s.redb"), spec(), catalog, now_ms()).unwrap();
    let metrics = Arc::new(Metrics::new());
    let svc = FarmService::new(Arc::new(Mutex::new(c)), metrics.clone(), Arc::new(Nowhere));
    let worker_id = svc
        .register(Request::new(pb::RegisterRequest {
            name: "w".into(),
            threads: 1,
            ..Default::default()
        }))
        .await
        .unwrap()
        .into_inner()
        .worker_id;
    let lease = svc
        .lease(Request::new(pb::LeaseRequest {
            worker_id: worker_id.clone(),
        }))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(lease.objects.len(), 4);
    for o in &lease.objects {
        // The URL reads the very object listed, with no credentials of the reader's own.
        let url = url::Url::parse(&o.url).unwrap();
        let target = match url.query() {
            Some(q) => format!("{}?{q}", url.path()),
            None => url.path().to_string(),
        };
        let get = format!("GET {target} HTTP/1.0\r\nHost: 127.0.0.1:{}\r\n\r\n", m.1);
        let (code, body) = http(m.1, &get, b"").unwrap();
        assert_eq!(code, 200, "{}", o.url);
        let (_, bytes) = files
            .iter()
            .find(|(rel, _)| *rel == o.rel_path)
            .expect("a listed file");
        assert_eq!(&body, bytes);
        assert_eq!(body.len() as u64, o.bytes);
        assert_eq!(o.etag, format!("\"{}\"", md5_hex(bytes)));
        assert!(url.query().is_some_and(|q| q.contains("X-Amz-Expires")));
    }
    let renew = |refresh_urls| pb::RenewRequest {
        worker_id: worker_id.clone(),
        shard: lease.shard,
        attempt: lease.attempt,
        lease_secret: lease.lease_secret.clone(),
        refresh_urls,
    };
    let plain = svc
        .renew(Request::new(renew(false)))
        .await
        .unwrap()
        .into_inner();
    assert!(plain.urls.is_empty(), "URLs only when asked for");
    let fresh = svc
        .renew(Request::new(renew(true)))
        .await
        .unwrap()
        .into_inner();
    let ids: Vec<&str> = fresh.urls.iter().map(|u| u.object_id.as_str()).collect();
    let leased: Vec<&str> = lease.objects.iter().map(|o| o.object_id.as_str()).collect();
    assert_eq!(ids, leased, "a URL for each object of the lease");
    for (u, o) in fresh.urls.iter().zip(&lease.objects) {
        let path = url::Url::parse(&u.url).unwrap().path().to_string();
        assert!(
            path.ends_with(&format!("/x/meshes/{}", o.rel_path)),
            "{path}"
        );
    }
    let refused = svc
        .fetch_mesh(Request::new(pb::FetchMeshRequest {
            worker_id: worker_id.clone(),
            object_id: lease.objects[0].object_id.clone(),
            shard: lease.shard,
            attempt: lease.attempt,
            lease_secret: lease.lease_secret.clone(),
        }))
        .await
        .err()
        .expect("refused");
    assert_eq!(refused.code(), tonic::Code::FailedPrecondition);
    assert_eq!(
        uop_proto::rpc::Refusal::of(&refused),
        Some(uop_proto::rpc::Refusal::ReadFromStore)
    );
    assert!(
        refused.message().contains("s3://cat/x/meshes"),
        "{refused:?}"
    );
    let (rpc, mesh) = metrics.carried();
    assert_eq!(mesh, 0, "no mesh byte through the coordinator");
    assert!(rpc > 0);
}
