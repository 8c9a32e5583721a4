//! TLS on the farm's gRPC link, with real processes and certificates made here at run time.

use rcgen::{
    BasicConstraints, CertificateParams, CertifiedIssuer, DnType, ExtendedKeyUsagePurpose, IsCa,
    KeyPair, KeyUsagePurpose,
};
use std::path::{Path, PathBuf};
use std::time::Duration;
use uop_tests::farm::*;

const FAST: [&str; 2] = ["--surface-points", "500"];

struct Ca {
    issuer: CertifiedIssuer<'static, KeyPair>,
    pem: PathBuf,
}

fn ca(dir: &Path, name: &str) -> Ca {
    let mut p = CertificateParams::new(Vec::<String>::new()).unwrap();
    p.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
    p.distinguished_name.push(DnType::CommonName, name);
    p.key_usages = vec![KeyUsagePurpose::KeyCertSign, KeyUsagePurpose::CrlSign];
    let issuer = CertifiedIssuer::self_signed(p, KeyPair::generate().unwrap()).unwrap();
    let pem = dir.join(format!("{name}.pem"));
    std::fs::write(&pem, issuer.pem()).unwrap();
    Ca { issuer, pem }
}

/// A leaf certificate signed by `ca`; returns (cert, key) paths.
fn leaf(dir: &Path, ca: &Ca, name: &str, sans: &[&str], client: bool) -> (PathBuf, PathBuf) {
    let mut p =
        CertificateParams::new(sans.iter().map(|s| s.to_string()).collect::<Vec<_>>()).unwrap();
    p.distinguished_name.push(DnType::CommonName, name);
    p.extended_key_usages = vec![if client {
        ExtendedKeyUsagePurpose::ClientAuth
    } else {
        ExtendedKeyUsagePurpose::ServerAuth
    }];
    let key = KeyPair::generate().unwrap();
    let cert = p.signed_by(&key, &ca.issuer).unwrap();
    let (c, k) = (
        dir.join(format!("{name}.crt")),
        dir.join(format!("{name}.key")),
    );
    std::fs::write(&c, cert.pem()).unwrap();
    std::fs::write(&k, key.serialize_pem()).unwrap();
    (c, k)
}

struct Pki {
    ca: PathBuf,
    other_ca: PathBuf,
    server: (PathBuf, PathBuf),
    client: (PathBuf, PathBuf),
    /// Another worker's client certificate, from the same CA.
    client2: (PathBuf, PathBuf),
    /// A client certificate from a CA the coordinator does not trust.
    stranger: (PathBuf, PathBuf),
}

fn pki(dir: &Path) -> Pki {
    let ca1 = ca(dir, "farm-ca");
    let ca2 = ca(dir, "other-ca");
    Pki {
        server: leaf(dir, &ca1, "coordinator", &["localhost", "127.0.0.1"], false),
        client: leaf(dir, &ca1, "worker", &["worker"], true),
        client2: leaf(dir, &ca1, "worker-2", &["worker-2"], true),
        stranger: leaf(dir, &ca2, "stranger", &["stranger"], true),
        ca: ca1.pem,
        other_ca: ca2.pem,
    }
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// Meshes, output folder and a coordinator with TLS (and `extra`); returns the https URL.
fn tls_coordinator(
    work: &Path,
    pki: &Pki,
    objects: u64,
    extra: &[&str],
) -> (Proc, String, PathBuf) {
    let meshes = work.join("meshes");
    synth(&meshes, objects);
    // One mesh that cannot be labelled, for the failure report.
    std::fs::write(
        meshes.join("nan.obj"),
        "v nan 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n",
    )
    .unwrap();
    let out = work.join("out");
    let mut args = vec![
        "--meshes",
        s(&meshes),
        "--out",
        s(&out),
        "--shard-size",
        "2",
        "--tls-cert",
        s(&pki.server.0),
        "--tls-key",
        s(&pki.server.1),
    ];
    args.extend_from_slice(&FAST);
    args.extend_from_slice(extra);
    let (c, plain_url) = coordinator(work, "c", &args);
    let port = plain_url.rsplit(':').next().unwrap().to_string();
    (c, format!("https://localhost:{port}"), out)
}

fn refused(w: &mut Proc, what: &str) -> String {
    let st = w
        .wait(Duration::from_secs(60))
        .unwrap_or_else(|| panic!("{what}: the worker should give up:\n{}", w.log_text()));
    assert!(!st.success(), "{what}: the worker should fail");
    w.log_text()
}

#[test]
fn a_worker_needs_the_right_ca_and_tls() {
    let work = tempfile::tempdir().unwrap();
    let pki = pki(work.path());
    let (_c, url, out) = tls_coordinator(
        work.path(),
        &pki,
        4,
        &["--token", "s3cret", "--health-listen", "127.0.0.1:0"],
    );
    let token = ["--token", "s3cret"];

    // A CA that did not sign the server's certificate: refused at once, saying why.
    let mut w = worker(
        work.path(),
        "wrong-ca",
        &url,
        &[&token[..], &["--tls-ca", s(&pki.other_ca)]].concat(),
    );
    let log = refused(&mut w, "wrong CA");
    assert!(
        log.contains("TLS") && log.contains("certificate"),
        "wrong CA: {log}"
    );
    assert!(
        !log.contains("retrying"),
        "a bad certificate is not retried: {log}"
    );

    // No CA at all: the system roots do not know this CA either.
    let mut w = worker(work.path(), "no-ca", &url, &token);
    let log = refused(&mut w, "system roots");
    assert!(log.contains("UnknownIssuer"), "system roots: {log}");

    // Plain text against the TLS port: no gRPC conversation happens.
    let plain = url.replace("https://localhost", "http://127.0.0.1");
    let mut w = worker(
        work.path(),
        "plain",
        &plain,
        &[&token[..], &["--retry-secs", "2"]].concat(),
    );
    let log = refused(&mut w, "plain text");
    assert!(log.contains("https://"), "plain text: {log}");
    assert!(
        status(&plain, &token).is_none(),
        "status in plain text is refused"
    );

    // TLS flags on an http:// URL are a usage error, not a silent downgrade.
    let mut w = worker(
        work.path(),
        "mixed",
        &plain,
        &[&token[..], &["--tls-ca", s(&pki.ca)]].concat(),
    );
    let log = refused(&mut w, "TLS flags on http://");
    assert!(log.contains("use https://"), "{log}");

    let tls = ["--tls-ca", s(&pki.ca)];
    let st = status(&url, &[&token[..], &tls].concat()).expect("status over TLS");
    assert_eq!(
        st["workers"].as_array().unwrap().len(),
        0,
        "nobody got in: {st}"
    );

    // The right CA: the worker labels every shard.
    let mut w = worker(work.path(), "good", &url, &[&token[..], &tls].concat());
    let st = w
        .wait(Duration::from_secs(120))
        .expect("the worker finishes");
    assert!(st.success(), "{}", w.log_text());
    let st = wait_for_with(
        &url,
        &[&token[..], &tls].concat(),
        Duration::from_secs(20),
        "the run to finish",
        |s| s["finished"] == true,
    );
    assert_eq!(st["shards"]["done"], 3);
    assert_eq!(object_ids(&out).len(), 4);
    let failures = st["failures"].as_array().unwrap();
    assert_eq!(failures.len(), 1, "{st}");
    assert_eq!(failures[0]["path"], "nan.obj");
    assert!(failures[0]["reason"]
        .as_str()
        .unwrap()
        .contains("not finite"));
    // TLS does not replace the token.
    assert!(
        status(&url, &tls).is_none(),
        "TLS without the token is refused"
    );
}

#[test]
fn mutual_tls_refuses_workers_without_a_trusted_client_certificate() {
    let work = tempfile::tempdir().unwrap();
    let pki = pki(work.path());
    let (_c, url, out) = tls_coordinator(work.path(), &pki, 2, &["--tls-client-ca", s(&pki.ca)]);
    let tls = ["--tls-ca", s(&pki.ca)];

    // TLS 1.3 checks the client's certificate after the client finished its handshake: the
    // refusal may arrive as an alert or as a closed connection, so the worker retries briefly.
    let brief = [&tls[..], &["--retry-secs", "3"]].concat();
    let mut w = worker(work.path(), "anonymous", &url, &brief);
    let log = refused(&mut w, "no client certificate");
    assert!(log.contains("client certificate"), "{log}");

    let stranger = [
        "--tls-cert",
        s(&pki.stranger.0),
        "--tls-key",
        s(&pki.stranger.1),
    ];
    let mut w = worker(
        work.path(),
        "stranger",
        &url,
        &[&brief[..], &stranger].concat(),
    );
    let log = refused(&mut w, "untrusted client certificate");
    assert!(log.contains("client certificate"), "{log}");

    let mine = [
        "--tls-cert",
        s(&pki.client.0),
        "--tls-key",
        s(&pki.client.1),
    ];
    let with_cert = [&tls[..], &mine].concat();
    assert!(
        status(&url, &tls).is_none(),
        "status without a client certificate"
    );
    let mut w = worker(work.path(), "trusted", &url, &with_cert);
    let st = w
        .wait(Duration::from_secs(120))
        .expect("the worker finishes");
    assert!(st.success(), "{}", w.log_text());
    let st = status(&url, &with_cert).expect("status with a client certificate");
    assert_eq!(st["finished"], true);
    assert_eq!(st["workers"].as_array().unwrap().len(), 1, "{st}");
    assert_eq!(object_ids(&out).len(), 2);
    assert_eq!(st["objects"]["failed"], 1, "{st}");

    // A worker speaks only for itself: a client with another certificate of the same CA cannot
    // act for the worker that registered with this one, though the status shows its id.
    let id = st["workers"][0]["id"].as_str().unwrap().to_string();
    let rt = tokio::runtime::Runtime::new().unwrap();
    rt.block_on(async {
        use tonic::transport::{Certificate, ClientTlsConfig, Endpoint, Identity};
        use uop_proto::farm::v1 as pb;
        let client = |cert: &(PathBuf, PathBuf)| {
            let tls = ClientTlsConfig::new()
                .ca_certificate(Certificate::from_pem(std::fs::read(&pki.ca).unwrap()))
                .identity(Identity::from_pem(
                    std::fs::read(&cert.0).unwrap(),
                    std::fs::read(&cert.1).unwrap(),
                ))
                .domain_name("localhost");
            let endpoint = Endpoint::from_shared(url.clone())
                .unwrap()
                .tls_config(tls)
                .unwrap();
            async move { pb::farm_client::FarmClient::new(endpoint.connect().await.unwrap()) }
        };
        let ask = |id: &str| pb::LeaseRequest {
            worker_id: id.to_string(),
        };
        let e = client(&pki.client2)
            .await
            .lease(ask(&id))
            .await
            .unwrap_err();
        assert_eq!(e.code(), tonic::Code::Unauthenticated, "{e}");
        assert!(e.message().contains("another client certificate"), "{e}");
        // With the certificate it registered with, the call is answered: the run is over.
        let r = client(&pki.client)
            .await
            .lease(ask(&id))
            .await
            .unwrap()
            .into_inner();
        assert_eq!(r.outcome(), pb::lease_response::Outcome::Finished);
    });
}

#[test]
fn bad_pem_files_are_named_at_start() {
    let work = tempfile::tempdir().unwrap();
    let pki = pki(work.path());
    let meshes = work.path().join("meshes");
    synth(&meshes, 1);
    let junk = work.path().join("junk.pem");
    std::fs::write(&junk, "not a certificate\n").unwrap();
    let missing = work.path().join("missing.pem");
    let out = work.path().join("out");
    let base = ["coordinator", "--meshes", s(&meshes), "--out", s(&out)];
    let base = [
        &base[..],
        &["--listen", "127.0.0.1:0", "--metrics-listen", "127.0.0.1:0"],
    ]
    .concat();
    let run = |args: &[&str]| {
        let o = uop().args(&base).args(args).output().unwrap();
        assert!(!o.status.success(), "{args:?} should fail");
        String::from_utf8_lossy(&o.stderr).into_owned()
    };
    let e = run(&["--tls-cert", s(&junk), "--tls-key", s(&pki.server.1)]);
    assert!(
        e.contains("junk.pem") && e.contains("no PEM certificate"),
        "{e}"
    );
    let e = run(&[
        "--tls-cert",
        s(&pki.server.0),
        "--tls-key",
        s(&pki.server.0),
    ]);
    assert!(e.contains("no PEM private key"), "{e}");
    let e = run(&["--tls-cert", s(&missing), "--tls-key", s(&pki.server.1)]);
    assert!(
        e.contains("cannot read") && e.contains("missing.pem"),
        "{e}"
    );
    assert!(
        !out.join("uop-job.redb").exists(),
        "a bad certificate leaves no job state behind"
    );
    let e = run(&["--tls-cert", s(&pki.server.0)]);
    assert!(
        e.contains("--tls-key"),
        "a certificate without its key: {e}"
    );
    // A key that belongs to another certificate.
    let e = run(&[
        "--tls-cert",
        s(&pki.server.0),
        "--tls-key",
        s(&pki.client.1),
    ]);
    assert!(e.contains("TLS"), "mismatched key: {e}");

    let o = uop()
        .args([
            "worker",
            "--coordinator",
            "https://localhost:1",
            "--tls-ca",
            s(&junk),
        ])
        .output()
        .unwrap();
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && e.contains("junk.pem"), "{e}");
}

/// Kubernetes' gRPC probes speak plain text: the health-only listener answers them while the
/// farm port requires TLS, and it serves nothing else.
#[test]
fn the_health_listener_answers_probes_in_plain_text() {
    use tonic_health::pb::health_check_response::ServingStatus;
    use tonic_health::pb::health_client::HealthClient;
    use tonic_health::pb::HealthCheckRequest;

    let work = tempfile::tempdir().unwrap();
    let pki = pki(work.path());
    let meshes = work.path().join("meshes");
    synth(&meshes, 1);
    let log = work.path().join("c.log");
    let mut child = uop()
        .args(["coordinator", "--meshes", s(&meshes), "--out"])
        .arg(work.path().join("out"))
        .args(["--listen", "127.0.0.1:0", "--metrics-listen", "127.0.0.1:0"])
        .args(["--health-listen", "127.0.0.1:0"])
        .args([
            "--tls-cert",
            s(&pki.server.0),
            "--tls-key",
            s(&pki.server.1),
        ])
        .stdout(std::process::Stdio::piped())
        .stderr(std::fs::File::create(&log).unwrap())
        .spawn()
        .unwrap();
    let mut line = String::new();
    std::io::BufRead::read_line(
        &mut std::io::BufReader::new(child.stdout.take().unwrap()),
        &mut line,
    )
    .unwrap();
    let _c = Proc { child, log };
    let addr = |key: &str| {
        line.split_whitespace()
            .find_map(|w| w.strip_prefix(key))
            .unwrap_or_else(|| panic!("{key} in {line:?}"))
            .to_string()
    };
    let (health, grpc) = (addr("health="), addr("grpc="));

    let rt = tokio::runtime::Runtime::new().unwrap();
    rt.block_on(async {
        let channel = tonic::transport::Endpoint::from_shared(format!("http://{health}"))
            .unwrap()
            .connect()
            .await
            .unwrap();
        let mut h = HealthClient::new(channel.clone());
        for service in ["", "uop.farm.v1.Farm"] {
            let r = h
                .check(HealthCheckRequest {
                    service: service.into(),
                })
                .await
                .unwrap()
                .into_inner();
            assert_eq!(r.status(), ServingStatus::Serving, "{service:?}");
        }
        let mut farm = uop_proto::farm::v1::farm_client::FarmClient::new(channel);
        let e = farm
            .status(uop_proto::farm::v1::StatusRequest::default())
            .await
            .unwrap_err();
        assert_eq!(e.code(), tonic::Code::Unimplemented, "{e}");

        // The same health check in plain text on the TLS port fails.
        let plain = tonic::transport::Endpoint::from_shared(format!("http://{grpc}"))
            .unwrap()
            .connect_timeout(Duration::from_secs(5))
            .connect()
            .await;
        if let Ok(ch) = plain {
            let r = HealthClient::new(ch)
                .check(HealthCheckRequest {
                    service: String::new(),
                })
                .await;
            assert!(r.is_err(), "plain text on the TLS port answered: {r:?}");
        }
    });
}
