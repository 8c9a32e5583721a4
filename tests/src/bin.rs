//! Finding the `uop` binary that the suites run.
//!
//! Cargo's `CARGO_BIN_EXE_<name>` exists only for the tests of the binary's own package, so this
//! crate finds the binary where cargo puts it, beside the test executable:
//! `<target-dir>/[<triple>/]<profile>/uop`. `cargo test --workspace` builds it there before any
//! test runs (the CLI's own tests need it), with the features of the workspace test build. When
//! it is missing, or older than any source it is built from (`cargo test -p uop-tests` alone
//! after an edit), the first call builds it with `$CARGO build -p uop --bin uop` for the same
//! profile, target and target directory, and takes its path from cargo's JSON messages. That
//! build is not the default because it resolves other dependency features than the workspace
//! test build and would recompile their crates every time.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::OnceLock;
use std::time::SystemTime;

/// The workspace root (the directory holding the workspace `Cargo.toml`).
pub fn workspace_root() -> PathBuf {
    let here = Path::new(env!("CARGO_MANIFEST_DIR"));
    here.parent().unwrap_or(here).to_path_buf()
}

/// A `uop` command with `RUST_LOG=info`, so the suites can read the processes' logs.
pub fn uop() -> Command {
    let mut c = Command::new(uop_bin());
    c.env("RUST_LOG", "info");
    c
}

/// The path of a `uop` binary no older than its sources, built on the first call if needed.
/// Panics (failing the test) with cargo's message when it cannot be built.
pub fn uop_bin() -> &'static Path {
    static BIN: OnceLock<PathBuf> = OnceLock::new();
    BIN.get_or_init(|| match find_or_build() {
        Ok(p) => p,
        Err(e) => panic!("the uop binary for the end-to-end tests: {e}"),
    })
}

/// The packages the binary is built from, relative to the workspace root.
const SOURCES: [&str; 11] = [
    "cli",
    "geometry",
    "meshio",
    "synth",
    "labeler",
    "dataset",
    "proto",
    "coordinator",
    "worker",
    "eval",
    "trainer",
];

/// The newest modification time of what the binary is built from: the workspace manifest and
/// lock file, and each package's manifest, build script, `src/` and `proto/` trees.
fn newest_source(root: &Path) -> std::io::Result<SystemTime> {
    fn walk(p: &Path, newest: &mut SystemTime) -> std::io::Result<()> {
        let meta = match std::fs::metadata(p) {
            Ok(m) => m,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
            Err(e) => return Err(e),
        };
        if meta.is_dir() {
            for entry in std::fs::read_dir(p)? {
                walk(&entry?.path(), newest)?;
            }
        } else {
            *newest = (*newest).max(meta.modified()?);
        }
        Ok(())
    }
    let mut newest = SystemTime::UNIX_EPOCH;
    walk(&root.join("Cargo.toml"), &mut newest)?;
    walk(&root.join("Cargo.lock"), &mut newest)?;
    for package in SOURCES {
        let dir = root.join(package);
        for part in ["Cargo.toml", "build.rs", "src", "proto"] {
            walk(&dir.join(part), &mut newest)?;
        }
    }
    Ok(newest)
}

fn find_or_build() -> Result<PathBuf, String> {
    let exe = std::env::current_exe().map_err(|e| format!("locating the test executable: {e}"))?;
    let dir = build_dir(&exe, looks_like_target_dir)
        .ok_or_else(|| format!("{} is not inside a cargo target directory", exe.display()))?;
    let built = dir
        .profile_dir
        .join(format!("uop{}", std::env::consts::EXE_SUFFIX));
    let newest = newest_source(&workspace_root()).map_err(|e| format!("reading sources: {e}"))?;
    let fresh = std::fs::metadata(&built)
        .and_then(|m| m.modified())
        .is_ok_and(|t| t >= newest);
    if fresh {
        return Ok(built);
    }
    eprintln!(
        "{} is missing or older than its sources: building it",
        built.display()
    );
    build(&dir)
}

/// Where the test executable was built: the target directory, the profile and, when cargo was
/// given `--target`, the target triple.
#[derive(Debug, PartialEq)]
struct BuildDir {
    target_dir: PathBuf,
    profile_dir: PathBuf,
    profile: String,
    triple: Option<String>,
}

/// Reads the [`BuildDir`] off a test executable's path,
/// `<target-dir>/[<triple>/]<profile-dir>/deps/<test>-<hash>`; the profile directory is `debug`
/// for the `dev` and `test` profiles and the profile's name otherwise. `is_target_dir` tells the
/// target directory (see [`looks_like_target_dir`]); when neither candidate passes, the one
/// without a triple is taken, as a plain `cargo test` lays it out.
fn build_dir(exe: &Path, is_target_dir: impl Fn(&Path) -> bool) -> Option<BuildDir> {
    let deps = exe.parent()?;
    let profile_dir = deps.parent()?;
    let profile = match profile_dir.file_name()?.to_str()? {
        "debug" => "dev".to_string(),
        other => other.to_string(),
    };
    let above = profile_dir.parent()?;
    let plain = BuildDir {
        target_dir: above.to_path_buf(),
        profile_dir: profile_dir.to_path_buf(),
        profile: profile.clone(),
        triple: None,
    };
    if is_target_dir(above) {
        return Some(plain);
    }
    match (above.parent(), above.file_name().and_then(|n| n.to_str())) {
        (Some(root), Some(triple)) if is_target_dir(root) => Some(BuildDir {
            target_dir: root.to_path_buf(),
            profile_dir: profile_dir.to_path_buf(),
            profile,
            triple: Some(triple.to_string()),
        }),
        _ => Some(plain),
    }
}

/// Whether `dir` is a cargo target directory: cargo leaves its rustc cache there on every run,
/// and a `CACHEDIR.TAG` when it created the directory itself.
fn looks_like_target_dir(dir: &Path) -> bool {
    dir.join(".rustc_info.json").is_file() || dir.join("CACHEDIR.TAG").is_file()
}

/// Builds the binary with cargo for the build directory `dir`; its path as cargo reports it.
fn build(dir: &BuildDir) -> Result<PathBuf, String> {
    // Cargo runs tests with CARGO set to itself; `cargo` on PATH otherwise.
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    let mut cmd = Command::new(&cargo);
    cmd.current_dir(workspace_root())
        .args(["build", "--locked", "-p", "uop", "--bin", "uop"])
        .args(["--message-format", "json-render-diagnostics"])
        .arg("--profile")
        .arg(&dir.profile)
        .arg("--target-dir")
        .arg(&dir.target_dir);
    if let Some(t) = &dir.triple {
        cmd.args(["--target", t]);
    }
    let out = cmd
        .stderr(Stdio::inherit())
        .output()
        .map_err(|e| format!("running {}: {e}", cargo.to_string_lossy()))?;
    if !out.status.success() {
        return Err(format!("{cmd:?} failed ({})", out.status));
    }
    executable(&String::from_utf8_lossy(&out.stdout))
        .ok_or_else(|| format!("{cmd:?} reported no uop executable"))
}

/// The `uop` executable named in cargo's `--message-format json` output.
fn executable(messages: &str) -> Option<PathBuf> {
    messages
        .lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .filter(|m| m["reason"] == "compiler-artifact" && m["target"]["name"] == "uop")
        .find_map(|m| m["executable"].as_str().map(PathBuf::from))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn build_dir_reads_profile_and_target_off_the_test_path() {
        let is_root = |d: &Path| d == Path::new("/t");
        assert_eq!(
            build_dir(Path::new("/t/debug/deps/farm-0123"), is_root),
            Some(BuildDir {
                target_dir: "/t".into(),
                profile_dir: "/t/debug".into(),
                profile: "dev".into(),
                triple: None
            })
        );
        assert_eq!(
            build_dir(
                Path::new("/t/x86_64-unknown-linux-gnu/release/deps/farm-0123"),
                is_root
            ),
            Some(BuildDir {
                target_dir: "/t".into(),
                profile_dir: "/t/x86_64-unknown-linux-gnu/release".into(),
                profile: "release".into(),
                triple: Some("x86_64-unknown-linux-gnu".into())
            })
        );
        // No marker found: the plain layout.
        assert_eq!(
            build_dir(Path::new("/other/debug/deps/farm-0123"), is_root),
            Some(BuildDir {
                target_dir: "/other".into(),
                profile_dir: "/other/debug".into(),
                profile: "dev".into(),
                triple: None
            })
        );
        assert_eq!(build_dir(Path::new("farm"), is_root), None);
    }

    #[test]
    fn newest_source_sees_an_edit_under_any_package_source_tree() {
        let root = tempfile::tempdir().unwrap();
        let file = |rel: &str, secs: u64| {
            let p = root.path().join(rel);
            std::fs::create_dir_all(p.parent().unwrap()).unwrap();
            let f = std::fs::File::create(&p).unwrap();
            f.set_modified(SystemTime::UNIX_EPOCH + std::time::Duration::from_secs(secs))
                .unwrap();
        };
        file("Cargo.toml", 100);
        file("cli/src/main.rs", 200);
        // Not a source of the binary: its tests and README.
        file("labeler/tests/big.rs", 900);
        file("labeler/README.md", 900);
        let at = |secs| SystemTime::UNIX_EPOCH + std::time::Duration::from_secs(secs);
        assert_eq!(newest_source(root.path()).unwrap(), at(200));
        file("proto/proto/uop/farm/v1/farm.proto", 300);
        assert_eq!(newest_source(root.path()).unwrap(), at(300));
        file("meshio/src/load.rs", 400);
        assert_eq!(newest_source(root.path()).unwrap(), at(400));
        // The geometry under the labeler is a source of the binary too.
        file("geometry/src/hull.rs", 500);
        assert_eq!(newest_source(root.path()).unwrap(), at(500));
    }

    #[test]
    fn executable_is_taken_from_the_uop_artifact_only() {
        let messages = r#"{"reason":"compiler-artifact","target":{"name":"uop_dataset"},"executable":null}
{"reason":"compiler-artifact","target":{"name":"uop"},"executable":"/t/debug/uop"}
{"reason":"build-finished","success":true}"#;
        assert_eq!(executable(messages), Some(PathBuf::from("/t/debug/uop")));
        assert_eq!(executable(r#"{"reason":"build-finished"}"#), None);
    }
}
