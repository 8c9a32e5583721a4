//! Finding the `uop` binary that the suites run.
//!
//! Cargo's `CARGO_BIN_EXE_<name>` exists only for the tests of the binary's own package, so this
//! crate asks cargo itself: the first call runs `$CARGO build -p uop --bin uop` for the profile
//! (and target, and target directory) the test executable was built for, and takes the path of
//! the binary from cargo's JSON messages. Cargo decides freshness, so a run never uses a binary
//! older than the sources, and a clean clone builds it on first use; when `cargo test` has just
//! built it, the call costs one fingerprint check.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::OnceLock;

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

/// The path of an up-to-date `uop` binary, built on the first call. Panics (failing the test)
/// with cargo's message when it cannot be built.
pub fn uop_bin() -> &'static Path {
    static BIN: OnceLock<PathBuf> = OnceLock::new();
    BIN.get_or_init(|| match build() {
        Ok(p) => p,
        Err(e) => panic!("building the uop binary for the end-to-end tests: {e}"),
    })
}

/// Where the test executable was built: the target directory, the profile and, when cargo was
/// given `--target`, the target triple.
#[derive(Debug, PartialEq)]
struct BuildDir {
    target_dir: PathBuf,
    profile: String,
    triple: Option<String>,
}

/// Reads the [`BuildDir`] off a test executable's path,
/// `<target-dir>/[<triple>/]<profile-dir>/deps/<test>-<hash>`. The target directory is the one
/// holding cargo's `CACHEDIR.TAG`; the profile directory is `debug` for the `dev` and `test`
/// profiles and the profile's name otherwise.
fn build_dir(exe: &Path, is_target_dir: impl Fn(&Path) -> bool) -> Option<BuildDir> {
    let deps = exe.parent()?;
    let profile_dir = deps.parent()?;
    let profile = match profile_dir.file_name()?.to_str()? {
        "debug" => "dev".to_string(),
        other => other.to_string(),
    };
    let above = profile_dir.parent()?;
    if is_target_dir(above) {
        return Some(BuildDir {
            target_dir: above.to_path_buf(),
            profile,
            triple: None,
        });
    }
    let root = above.parent()?;
    if !is_target_dir(root) {
        return None;
    }
    Some(BuildDir {
        target_dir: root.to_path_buf(),
        profile,
        triple: Some(above.file_name()?.to_str()?.to_string()),
    })
}

fn build() -> Result<PathBuf, String> {
    let exe = std::env::current_exe().map_err(|e| format!("locating the test executable: {e}"))?;
    let dir = build_dir(&exe, |d| d.join("CACHEDIR.TAG").is_file())
        .ok_or_else(|| format!("{} is not inside a cargo target directory", exe.display()))?;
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
                profile: "release".into(),
                triple: Some("x86_64-unknown-linux-gnu".into())
            })
        );
        assert_eq!(build_dir(Path::new("/elsewhere/bin/farm"), is_root), None);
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
