//! The deployment files under deploy/: valid Kubernetes objects, and flags, environment
//! variables, ports, paths and CPU counts that agree with the binary and with each other.

use serde_norway::Value;
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::process::Command;

/// The Kubernetes version whose schemas the manifests are checked against (bundled offline
/// by kubernetes-validate).
const KUBERNETES: &str = "1.34.0";

fn deploy_dir() -> PathBuf {
    uop_tests::workspace_root().join("deploy")
}

fn yaml_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            yaml_files(&p, out);
        } else if p.extension().is_some_and(|e| e == "yaml" || e == "yml") {
            out.push(p);
        }
    }
}

fn manifests() -> Vec<PathBuf> {
    let mut v = Vec::new();
    yaml_files(&deploy_dir().join("k8s"), &mut v);
    v.sort();
    assert!(v.len() >= 5, "manifests under deploy/k8s: {v:?}");
    v
}

fn documents(path: &Path) -> Vec<Value> {
    let text = std::fs::read_to_string(path).unwrap();
    serde_norway::Deserializer::from_str(&text)
        .map(|d| {
            serde::Deserialize::deserialize(d).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        })
        .filter(|v: &Value| !v.is_null())
        .collect()
}

#[test]
fn every_manifest_validates_against_the_kubernetes_schemas() {
    let files = manifests();
    let run = Command::new("kubernetes-validate")
        .args(["--strict", "--kubernetes-version", KUBERNETES])
        .args(&files)
        .output();
    let out = match run {
        Ok(o) => o,
        Err(e) => {
            assert!(
                std::env::var("UOP_REQUIRE_KUBEVAL").is_err(),
                "kubernetes-validate is required (UOP_REQUIRE_KUBEVAL is set) but cannot run: {e}"
            );
            eprintln!(
                "skipping: kubernetes-validate not installed (pip install kubernetes-validate)"
            );
            return;
        }
    };
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.status.success(), "{text}");
    // Every document of every file was checked, multi-document files included.
    let docs: usize = files.iter().map(|f| documents(f).len()).sum();
    assert_eq!(
        text.matches(" passed for resource ").count(),
        docs,
        "{text}"
    );
    assert!(!text.contains("ERROR"), "{text}");
}

/// Long flags and `[env: X]` names that `uop SUB --help` lists.
fn accepted(sub: &str) -> (BTreeSet<String>, BTreeSet<String>) {
    let out = Command::new(uop_tests::uop_bin())
        .args([sub, "--help"])
        .output()
        .unwrap();
    assert!(out.status.success());
    let help = String::from_utf8_lossy(&out.stdout).into_owned();
    let mut flags = BTreeSet::new();
    let mut envs = BTreeSet::new();
    for w in help.split(|c: char| c.is_whitespace() || c == ',' || c == '[' || c == ']') {
        if let Some(f) = w.strip_prefix("--") {
            let f = f.split(['=', '<']).next().unwrap();
            if !f.is_empty() {
                flags.insert(f.to_string());
            }
        }
    }
    for part in help.split("[env: ").skip(1) {
        let name: String = part
            .chars()
            .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
            .collect();
        envs.insert(name);
    }
    assert!(flags.contains("help") && !envs.is_empty(), "{help}");
    (flags, envs)
}

/// Variables uop reads that are not its own flags: logging and the object store's AWS_* set.
const OTHER_ENV: [&str; 7] = [
    "RUST_LOG",
    "AWS_REGION",
    "AWS_ENDPOINT_URL",
    "AWS_ACCESS_KEY_ID",
    "AWS_SECRET_ACCESS_KEY",
    "AWS_SESSION_TOKEN",
    "AWS_ALLOW_HTTP",
];

/// One `uop` container as a deployment file describes it.
#[derive(Debug)]
struct Container {
    file: String,
    sub: String,
    /// `--flag` → value ("" for a switch).
    args: BTreeMap<String, String>,
    env: BTreeSet<String>,
    mounts: Vec<String>,
    /// containerPort by name (Kubernetes) or host:container pairs (compose).
    ports: BTreeMap<String, u16>,
    cpu_request: Option<f64>,
    cpu_limit: Option<f64>,
    grace_secs: Option<u64>,
    pod: Value,
    spec: Value,
}

fn parse_args(file: &str, args: &[Value]) -> (String, BTreeMap<String, String>) {
    let args: Vec<String> = args
        .iter()
        .map(|a| {
            a.as_str()
                .unwrap_or_else(|| panic!("{file}: {a:?}"))
                .to_string()
        })
        .collect();
    let sub = args.first().cloned().unwrap_or_default();
    let mut map = BTreeMap::new();
    let mut i = 1;
    while i < args.len() {
        let a = &args[i];
        let f = a
            .strip_prefix("--")
            .unwrap_or_else(|| panic!("{file}: stray argument {a:?}"));
        match f.split_once('=') {
            Some((k, v)) => map.insert(k.to_string(), v.to_string()),
            None if args.get(i + 1).is_some_and(|n| !n.starts_with("--")) => {
                i += 1;
                map.insert(f.to_string(), args[i].clone())
            }
            None => map.insert(f.to_string(), String::new()),
        };
        i += 1;
    }
    (sub, map)
}

fn cpus(v: &Value) -> Option<f64> {
    let s = match v {
        Value::String(s) => s.clone(),
        Value::Number(n) => n.to_string(),
        _ => return None,
    };
    match s.strip_suffix('m') {
        Some(m) => m.parse::<f64>().ok().map(|m| m / 1000.0),
        None => s.parse().ok(),
    }
}

fn k8s_containers() -> (Vec<Container>, Vec<Value>) {
    let mut out = Vec::new();
    let mut all = Vec::new();
    for f in manifests() {
        let name = f.file_name().unwrap().to_string_lossy().into_owned();
        for doc in documents(&f) {
            all.push(doc.clone());
            let pod = match doc["kind"].as_str() {
                Some("StatefulSet" | "Deployment" | "Job") => doc["spec"]["template"].clone(),
                _ => continue,
            };
            for c in pod["spec"]["containers"].as_sequence().unwrap() {
                let (sub, args) = parse_args(&name, c["args"].as_sequence().unwrap());
                let mut env: BTreeSet<String> = c["env"]
                    .as_sequence()
                    .map(|s| {
                        s.iter()
                            .map(|e| e["name"].as_str().unwrap().to_string())
                            .collect()
                    })
                    .unwrap_or_default();
                // Keys of Secrets / ConfigMaps pulled in whole.
                if let Some(from) = c["envFrom"].as_sequence() {
                    for e in from {
                        let (kind, r) = if e["secretRef"].is_mapping() {
                            ("Secret", &e["secretRef"])
                        } else {
                            ("ConfigMap", &e["configMapRef"])
                        };
                        env.extend(keys_of(kind, r["name"].as_str().unwrap()));
                    }
                }
                let ports = c["ports"]
                    .as_sequence()
                    .map(|s| {
                        s.iter()
                            .map(|p| {
                                (
                                    p["name"].as_str().unwrap().to_string(),
                                    p["containerPort"].as_u64().unwrap() as u16,
                                )
                            })
                            .collect()
                    })
                    .unwrap_or_default();
                out.push(Container {
                    file: name.clone(),
                    sub,
                    args,
                    env,
                    mounts: c["volumeMounts"]
                        .as_sequence()
                        .map(|s| {
                            s.iter()
                                .map(|m| m["mountPath"].as_str().unwrap().to_string())
                                .collect()
                        })
                        .unwrap_or_default(),
                    ports,
                    cpu_request: cpus(&c["resources"]["requests"]["cpu"]),
                    cpu_limit: cpus(&c["resources"]["limits"]["cpu"]),
                    grace_secs: pod["spec"]["terminationGracePeriodSeconds"].as_u64(),
                    pod: pod.clone(),
                    spec: c.clone(),
                });
            }
        }
    }
    (out, all)
}

/// Keys a Secret or ConfigMap of that name holds in deploy/k8s (examples included).
fn keys_of(kind: &str, name: &str) -> BTreeSet<String> {
    for f in manifests() {
        for d in documents(&f) {
            if d["kind"] == kind && d["metadata"]["name"] == name {
                let mut keys = BTreeSet::new();
                for field in ["data", "stringData"] {
                    if let Some(m) = d[field].as_mapping() {
                        keys.extend(m.keys().map(|k| k.as_str().unwrap().to_string()));
                    }
                }
                return keys;
            }
        }
    }
    panic!("no {kind} {name} under deploy/k8s");
}

fn port_of(addr: &str) -> u16 {
    addr.rsplit(':').next().unwrap().parse().unwrap()
}

/// Flags the help accepts, environment variables it reads, files under mounted paths.
fn check_against_help(c: &Container, mounts: &[String]) {
    let (flags, envs) = accepted(&c.sub);
    for f in c.args.keys() {
        assert!(
            flags.contains(f),
            "{}: `uop {} --{f}` is not a flag of `uop {} --help`",
            c.file,
            c.sub,
            c.sub
        );
    }
    for e in &c.env {
        assert!(
            envs.contains(e) || OTHER_ENV.contains(&e.as_str()),
            "{}: {e} is read by neither `uop {} --help` nor the object store",
            c.file,
            c.sub
        );
    }
    for f in [
        "meshes",
        "state",
        "params",
        "scratch",
        "tls-cert",
        "tls-key",
        "tls-ca",
        "tls-client-ca",
    ] {
        if let Some(path) = c.args.get(f) {
            assert!(
                mounts
                    .iter()
                    .any(|m| Path::new(path).starts_with(m.trim_end_matches('/'))),
                "{}: --{f}={path} lies on no mounted volume ({mounts:?})",
                c.file
            );
        }
    }
}

#[test]
fn kubernetes_flags_ports_and_resources_match_the_binary() {
    let (containers, docs) = k8s_containers();
    let coordinators: Vec<_> = containers
        .iter()
        .filter(|c| c.sub == "coordinator")
        .collect();
    let workers: Vec<_> = containers.iter().filter(|c| c.sub == "worker").collect();
    assert_eq!(coordinators.len(), 1);
    assert_eq!(workers.len(), 2, "a Deployment and an Indexed Job");
    for c in &containers {
        assert!(
            c.spec["image"].as_str().unwrap().starts_with("uop-farm:"),
            "{c:?}"
        );
        check_against_help(c, &c.mounts);
    }

    let co = coordinators[0];
    let grpc = port_of(&co.args["listen"]);
    let metrics = port_of(&co.args["metrics-listen"]);
    let health = port_of(&co.args["health-listen"]);
    assert_eq!(co.ports["grpc"], grpc);
    assert_eq!(co.ports["metrics"], metrics);
    assert_eq!(co.ports["health"], health);
    for probe in ["startupProbe", "readinessProbe", "livenessProbe"] {
        let p = &co.spec[probe]["grpc"];
        assert_eq!(
            p["port"].as_u64(),
            Some(health as u64),
            "{probe} must use the plain-text health port"
        );
        if let Some(s) = p["service"].as_str() {
            assert_eq!(s, "uop.farm.v1.Farm", "{probe}");
        }
    }
    let ann = &co.pod["metadata"]["annotations"];
    assert_eq!(ann["prometheus.io/scrape"], "true");
    assert_eq!(ann["prometheus.io/port"], metrics.to_string().as_str());
    assert_eq!(ann["prometheus.io/path"], "/metrics");
    // The job state lives on the persistent volume.
    assert!(co.args["state"].starts_with("/var/lib/uop/"));
    let sts = docs.iter().find(|d| d["kind"] == "StatefulSet").unwrap();
    let claim = sts["spec"]["volumeClaimTemplates"][0]["metadata"]["name"]
        .as_str()
        .unwrap();
    let state_mount = co.spec["volumeMounts"]
        .as_sequence()
        .unwrap()
        .iter()
        .find(|m| m["name"] == claim)
        .expect("the claim template is mounted");
    assert!(co.args["state"].starts_with(state_mount["mountPath"].as_str().unwrap()));
    // Labelling parameters come from the ConfigMap and are a valid parameter file.
    let cm = docs
        .iter()
        .find(|d| d["kind"] == "ConfigMap" && d["metadata"]["name"] == "uop-config")
        .unwrap();
    let params = uop_labeler::Params::from_toml(cm["data"]["params.toml"].as_str().unwrap())
        .expect("params.toml of the ConfigMap parses");
    params.validate().expect("params.toml is valid");

    // The Service routes grpc and metrics to the coordinator's ports.
    let svc = docs
        .iter()
        .find(|d| d["kind"] == "Service" && d["metadata"]["name"] == "uop-coordinator")
        .unwrap();
    let mut service_grpc = 0;
    for p in svc["spec"]["ports"].as_sequence().unwrap() {
        let target = match &p["targetPort"] {
            Value::String(name) => co.ports[name.as_str()],
            v => v.as_u64().unwrap() as u16,
        };
        let name = p["name"].as_str().unwrap();
        assert_eq!(target, co.ports[name], "Service port {name}");
        if name == "grpc" {
            service_grpc = p["port"].as_u64().unwrap() as u16;
        }
    }
    assert_eq!(
        svc["metadata"]["annotations"]["prometheus.io/port"],
        metrics.to_string().as_str()
    );

    let tls = co.args.contains_key("tls-cert");
    for w in &workers {
        let url = &w.args["coordinator"];
        let rest = url
            .strip_prefix(if tls { "https://" } else { "http://" })
            .unwrap_or_else(|| panic!("{}: {url} and the coordinator's TLS disagree", w.file));
        let (host, port) = rest.split_once(':').unwrap();
        assert!(
            host == "uop-coordinator" || host.starts_with("uop-coordinator."),
            "{}: {host}",
            w.file
        );
        assert_eq!(port.parse::<u16>().unwrap(), service_grpc, "{}", w.file);
        if tls {
            assert!(
                w.args.contains_key("tls-ca"),
                "{}: trusts which CA?",
                w.file
            );
        }
        // One labelling thread per requested core, and no more cores than that.
        let threads: f64 = w.args["threads"].parse().unwrap();
        assert_eq!(w.cpu_request, Some(threads), "{}: CPU request", w.file);
        assert_eq!(w.cpu_limit, Some(threads), "{}: CPU limit", w.file);
        // Long enough to finish the current object and release the lease.
        assert!(w.grace_secs.unwrap_or(30) >= 60, "{}", w.file);
        for (e, r) in [("UOP_TOKEN", "uop-token"), ("AWS_ACCESS_KEY_ID", "uop-s3")] {
            assert!(w.env.contains(e), "{}: {e}", w.file);
            let _ = keys_of("Secret", r);
        }
    }
    let job = docs.iter().find(|d| d["kind"] == "Job").unwrap();
    assert_eq!(job["spec"]["completionMode"], "Indexed");
    // Every Secret and ConfigMap key an env entry names exists.
    for c in &containers {
        for e in c.spec["env"].as_sequence().unwrap() {
            for (field, kind) in [("secretKeyRef", "Secret"), ("configMapKeyRef", "ConfigMap")] {
                let r = &e["valueFrom"][field];
                if r.is_mapping() {
                    let key = r["key"].as_str().unwrap();
                    assert!(
                        keys_of(kind, r["name"].as_str().unwrap()).contains(key),
                        "{}: {kind} key {key}",
                        c.file
                    );
                }
            }
        }
    }
}

/// A compose value with its `${NAME:-default}` references replaced by their defaults and
/// `${NAME:?message}` / `${NAME}` by "": the file as it runs with none of its variables set.
fn interpolate(s: &str) -> String {
    let mut out = String::new();
    let mut rest = s;
    while let Some(i) = rest.find("${") {
        out.push_str(&rest[..i]);
        let end = rest[i..]
            .find('}')
            .unwrap_or_else(|| panic!("unclosed ${{ in {s:?}"));
        let inner = &rest[i + 2..i + end];
        if let Some((_, default)) = inner.split_once(":-") {
            out.push_str(default);
        }
        rest = &rest[i + end + 1..];
    }
    out.push_str(rest);
    out
}

/// Every string in a YAML value interpolated (see [`interpolate`]).
fn interpolated(v: &Value) -> Value {
    match v {
        Value::String(s) => Value::String(interpolate(s)),
        Value::Sequence(q) => Value::Sequence(q.iter().map(interpolated).collect()),
        Value::Mapping(m) => Value::Mapping(
            m.iter()
                .map(|(k, v)| (k.clone(), interpolated(v)))
                .collect(),
        ),
        other => other.clone(),
    }
}

fn compose() -> Value {
    interpolated(&documents(&deploy_dir().join("docker-compose.yaml"))[0])
}

#[test]
fn compose_values_interpolate_to_their_defaults() {
    assert_eq!(
        interpolate("--lease-secs=${UOP_LEASE_SECS:-60}"),
        "--lease-secs=60"
    );
    assert_eq!(
        interpolate("${A:-./m}:/data/meshes:ro"),
        "./m:/data/meshes:ro"
    );
    assert_eq!(interpolate("${UOP_TOKEN:?set it}"), "");
    assert_eq!(interpolate("127.0.0.1:${P:-1}:${Q:-2}"), "127.0.0.1:1:2");
}

#[test]
fn compose_flags_and_ports_match_the_binary() {
    let doc = &compose();
    let services = doc["services"].as_mapping().unwrap();
    let mut grpc = None;
    let mut urls = Vec::new();
    for (name, s) in services {
        let name = name.as_str().unwrap();
        let (sub, args) = parse_args(name, s["command"].as_sequence().unwrap());
        let env: BTreeSet<String> = s["environment"]
            .as_mapping()
            .map(|m| m.keys().map(|k| k.as_str().unwrap().to_string()).collect())
            .unwrap_or_default();
        let mut mounts: Vec<String> = s["volumes"]
            .as_sequence()
            .map(|v| {
                v.iter()
                    .map(|m| {
                        // SOURCE:TARGET[:ro]; SOURCE may be "${VAR:-default}".
                        let m = m.as_str().unwrap();
                        let m = m.strip_suffix(":ro").unwrap_or(m);
                        m.rsplit(':').next().unwrap().to_string()
                    })
                    .collect()
            })
            .unwrap_or_default();
        if let Some(t) = s["tmpfs"].as_sequence() {
            // PATH[:OPTIONS]
            mounts.extend(t.iter().map(|m| {
                let m = m.as_str().unwrap();
                m.split(':').next().unwrap().to_string()
            }));
        }
        let c = Container {
            file: format!("docker-compose.yaml service {name}"),
            sub: sub.clone(),
            args: args.clone(),
            env,
            mounts: mounts.clone(),
            ports: BTreeMap::new(),
            cpu_request: None,
            cpu_limit: cpus(&s["deploy"]["resources"]["limits"]["cpus"]),
            grace_secs: None,
            pod: Value::Null,
            spec: s.clone(),
        };
        check_against_help(&c, &mounts);
        match sub.as_str() {
            "coordinator" => {
                let port = port_of(&args["listen"]);
                grpc = Some((name.to_string(), port));
                let published: Vec<u16> = s["ports"]
                    .as_sequence()
                    .unwrap()
                    .iter()
                    .map(|p| port_of(p.as_str().unwrap()))
                    .collect();
                assert!(published.contains(&port), "{published:?}");
                assert!(published.contains(&port_of(&args["metrics-listen"])));
            }
            "worker" => {
                urls.push(args["coordinator"].clone());
                let threads: f64 = args["threads"].parse().unwrap();
                assert_eq!(c.cpu_limit, Some(threads), "worker cpus vs --threads");
                assert_eq!(s["deploy"]["replicas"].as_u64(), Some(2), "two workers");
            }
            other => panic!("unexpected service command {other}"),
        }
    }
    let (host, port) = grpc.expect("a coordinator service");
    assert!(!urls.is_empty());
    for u in urls {
        assert_eq!(u, format!("http://{host}:{port}"));
    }
}

/// The runtime stage of deploy/Dockerfile (`FROM … AS runtime` up to the next `FROM`), with
/// continuation lines joined: what the image that runs is made of.
fn runtime_stage() -> Vec<String> {
    let text = std::fs::read_to_string(deploy_dir().join("Dockerfile")).unwrap();
    let mut lines = Vec::new();
    let mut cur = String::new();
    for l in text.lines() {
        let l = l.trim();
        if l.starts_with('#') || l.is_empty() {
            continue;
        }
        match l.strip_suffix('\\') {
            Some(head) => {
                cur.push_str(head);
                cur.push(' ');
            }
            None => {
                cur.push_str(l);
                lines.push(std::mem::take(&mut cur));
            }
        }
    }
    let start = lines
        .iter()
        .position(|l| l.starts_with("FROM ") && l.ends_with(" AS runtime"))
        .expect("a stage named runtime");
    let mut stage: Vec<String> = lines[start + 1..]
        .iter()
        .take_while(|l| !l.starts_with("FROM "))
        .cloned()
        .collect();
    stage.retain(|l| !l.is_empty());
    stage
}

/// The instruction's argument text of the stage's last `KEY …` line.
fn instruction(stage: &[String], key: &str) -> String {
    stage
        .iter()
        .rev()
        .find_map(|l| l.strip_prefix(&format!("{key} ")))
        .unwrap_or_else(|| panic!("no {key} in the runtime stage"))
        .trim()
        .to_string()
}

/// Whether a compose service or a Kubernetes container sets this flag to this value.
fn flag<'a>(args: &'a BTreeMap<String, String>, name: &str) -> &'a str {
    args.get(name)
        .unwrap_or_else(|| panic!("--{name} missing: {args:?}"))
}

#[test]
fn compose_kubernetes_and_the_image_agree_on_image_user_flags_ports_and_paths() {
    // The image: user, entrypoint, environment, ports, directories.
    let stage = runtime_stage();
    let user = instruction(&stage, "USER");
    assert_eq!(user, "10001:10001");
    let (uid, gid) = user.split_once(':').unwrap();
    let (uid, gid): (u64, u64) = (uid.parse().unwrap(), gid.parse().unwrap());
    let entrypoint: Vec<String> = serde_json::from_str(&instruction(&stage, "ENTRYPOINT")).unwrap();
    assert_eq!(entrypoint, ["/usr/local/bin/uop"]);
    let env = instruction(&stage, "ENV");
    let scratch = env
        .strip_prefix("UOP_SCRATCH=")
        .unwrap_or_else(|| panic!("ENV {env}"));
    let exposed: BTreeSet<u16> = instruction(&stage, "EXPOSE")
        .split_whitespace()
        .map(|p| p.parse().unwrap())
        .collect();
    let run = stage
        .iter()
        .find(|l| l.starts_with("RUN ") && l.contains("mkdir -p"))
        .expect("the stage makes its directories");
    let made: Vec<&str> = run
        .split("mkdir -p ")
        .nth(1)
        .unwrap()
        .split("&&")
        .next()
        .unwrap()
        .split_whitespace()
        .collect();
    let owned: Vec<&str> = run
        .split("chown uop:uop ")
        .nth(1)
        .expect("the writable directories are the user's")
        .split_whitespace()
        .take_while(|w| w.starts_with('/'))
        .collect();
    assert!(run.contains(&format!("--uid {uid}")) && run.contains(&format!("--gid {gid}")));

    let (k8s, _) = k8s_containers();
    let doc = compose();
    let services = doc["services"].as_mapping().unwrap();
    let service = |name: &str| {
        services
            .get(name)
            .unwrap_or_else(|| panic!("service {name}"))
    };
    let k8s_coord = k8s.iter().find(|c| c.sub == "coordinator").unwrap();
    let k8s_workers: Vec<&Container> = k8s.iter().filter(|c| c.sub == "worker").collect();

    // One image everywhere.
    let images: BTreeSet<String> = k8s
        .iter()
        .map(|c| c.spec["image"].as_str().unwrap().to_string())
        .chain(
            services
                .values()
                .map(|s| s["image"].as_str().unwrap().to_string()),
        )
        .collect();
    assert_eq!(images.len(), 1, "{images:?}");

    for c in &k8s {
        // The image's entrypoint runs: manifests pass arguments only.
        assert!(
            c.spec["command"].is_null(),
            "{}: command replaces the entrypoint",
            c.file
        );
        let pod = &c.pod["spec"]["securityContext"];
        assert_eq!(pod["runAsUser"].as_u64(), Some(uid), "{}", c.file);
        assert_eq!(pod["runAsGroup"].as_u64(), Some(gid), "{}", c.file);
        assert_eq!(pod["runAsNonRoot"].as_bool(), Some(true), "{}", c.file);
        let sc = &c.spec["securityContext"];
        assert_eq!(
            sc["readOnlyRootFilesystem"].as_bool(),
            Some(true),
            "{}",
            c.file
        );
        assert_eq!(
            sc["allowPrivilegeEscalation"].as_bool(),
            Some(false),
            "{}",
            c.file
        );
        assert_eq!(
            sc["capabilities"]["drop"][0].as_str(),
            Some("ALL"),
            "{}",
            c.file
        );
    }
    for (name, s) in services {
        let name = name.as_str().unwrap();
        assert!(s["entrypoint"].is_null(), "{name}: entrypoint replaced");
        assert_eq!(s["user"].as_str(), Some(user.as_str()), "{name}");
        assert_eq!(s["read_only"].as_bool(), Some(true), "{name}");
        assert_eq!(s["cap_drop"][0].as_str(), Some("ALL"), "{name}");
        assert!(
            s["security_opt"]
                .as_sequence()
                .is_some_and(|o| o.iter().any(|o| o == "no-new-privileges:true")),
            "{name}"
        );
    }

    // The coordinator: the same flags (those that are not the deployment's own choice) with
    // the same values, ports the image exposes, paths the image makes.
    let (sub, cargs) = parse_args(
        "compose coordinator",
        service("coordinator")["command"].as_sequence().unwrap(),
    );
    assert_eq!(sub, "coordinator");
    for f in [
        "meshes",
        "state",
        "params",
        "listen",
        "metrics-listen",
        "health-listen",
    ] {
        assert_eq!(flag(&cargs, f), flag(&k8s_coord.args, f), "--{f}");
    }
    // What may differ: the output (a bucket on the cluster), TLS (on one host's docker network
    // compose takes the token in plain text, which --insecure must say is meant), and run sizes.
    let own = [
        "out",
        "shard-size",
        "lease-secs",
        "tls-cert",
        "tls-key",
        "insecure",
    ];
    let names = |a: &BTreeMap<String, String>| -> BTreeSet<String> {
        a.keys()
            .filter(|k| !own.contains(&k.as_str()))
            .cloned()
            .collect()
    };
    assert_eq!(names(&cargs), names(&k8s_coord.args));
    for f in ["listen", "metrics-listen", "health-listen"] {
        let port = port_of(flag(&cargs, f));
        assert!(
            exposed.contains(&port),
            "--{f} port {port} is not EXPOSEd ({exposed:?})"
        );
    }
    for f in ["meshes", "state"] {
        let p = Path::new(flag(&cargs, f));
        assert!(
            made.iter().any(|d| p.starts_with(d)),
            "--{f}={} is under none of the image's directories {made:?}",
            p.display()
        );
    }
    let state = Path::new(flag(&cargs, "state"));
    assert!(
        owned.iter().any(|d| state.starts_with(d)),
        "the state is writable by {user}"
    );
    assert_eq!(flag(&cargs, "out"), "/data/out");
    assert!(owned.contains(&"/data/out"));
    // Compose publishes the coordinator's container ports as the Service does.
    let published: BTreeSet<u16> = service("coordinator")["ports"]
        .as_sequence()
        .unwrap()
        .iter()
        .map(|p| port_of(p.as_str().unwrap()))
        .collect();
    let k8s_ports: BTreeSet<u16> = k8s_coord.ports.values().copied().collect();
    assert_eq!(published, k8s_ports);
    // The compose healthcheck is the Kubernetes readiness probe.
    let ready = &k8s_coord.spec["readinessProbe"]["grpc"];
    let check: Vec<&str> = service("coordinator")["healthcheck"]["test"]
        .as_sequence()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    assert_eq!(
        check,
        [
            "CMD".to_string(),
            "uop".into(),
            "farm".into(),
            "health".into(),
            format!("http://127.0.0.1:{}", ready["port"].as_u64().unwrap()),
            "--service".into(),
            ready["service"].as_str().unwrap().into(),
        ]
    );
    // The same labelling parameters as the ConfigMap.
    let params_mount = flag(&cargs, "params");
    assert!(service("coordinator")["volumes"]
        .as_sequence()
        .unwrap()
        .iter()
        .any(|v| v.as_str().unwrap() == format!("./params.toml:{params_mount}:ro")));
    let cm = k8s_config_params();
    let ours = uop_labeler::Params::from_toml(
        &std::fs::read_to_string(deploy_dir().join("params.toml")).unwrap(),
    )
    .unwrap();
    assert_eq!(
        ours, cm,
        "deploy/params.toml and the ConfigMap's params.toml"
    );

    // Workers: scratch where the image says, on a writable scratch mount, the same grace.
    let (sub, wargs) = parse_args(
        "compose worker",
        service("worker")["command"].as_sequence().unwrap(),
    );
    assert_eq!(sub, "worker");
    assert_eq!(flag(&wargs, "scratch"), scratch);
    assert!(owned.contains(&scratch));
    // A tmpfs of its own, owned by the image's user (the root file system is read-only).
    assert!(service("worker")["tmpfs"]
        .as_sequence()
        .unwrap()
        .iter()
        .any(|t| t.as_str() == Some(&format!("{scratch}:uid={uid},gid={gid}"))));
    let grace = |v: &Value| -> u64 {
        v.as_str()
            .unwrap()
            .strip_suffix('s')
            .unwrap()
            .parse()
            .unwrap()
    };
    for w in &k8s_workers {
        assert_eq!(flag(&w.args, "scratch"), scratch, "{}", w.file);
        assert!(w.mounts.iter().any(|m| m == scratch), "{}", w.file);
        assert_eq!(
            w.grace_secs,
            Some(grace(&service("worker")["stop_grace_period"]))
        );
        let names = |a: &BTreeMap<String, String>| -> BTreeSet<String> {
            a.keys().filter(|k| *k != "tls-ca").cloned().collect()
        };
        assert_eq!(names(&w.args), names(&wargs), "{}", w.file);
        let port = |u: &str| port_of(u);
        assert_eq!(
            port(flag(&w.args, "coordinator")),
            port(flag(&wargs, "coordinator"))
        );
    }
    assert_eq!(
        k8s_coord.grace_secs,
        Some(grace(&service("coordinator")["stop_grace_period"]))
    );
}

fn k8s_config_params() -> uop_labeler::Params {
    for f in manifests() {
        for d in documents(&f) {
            if d["kind"] == "ConfigMap" && d["metadata"]["name"] == "uop-config" {
                return uop_labeler::Params::from_toml(d["data"]["params.toml"].as_str().unwrap())
                    .unwrap();
            }
        }
    }
    panic!("no ConfigMap uop-config");
}
