"""Fixtures: shards written by the real `uop` binary (the Rust side is the reference).

The binary is found as CI builds it: ``$UOP_BIN``, else ``$CARGO_TARGET_DIR/debug/uop`` (CI sets
``CARGO_TARGET_DIR=~/.cache/uop-farm/target`` unless it is set, and its workspace test build
leaves ``uop`` there),
else ``<repo>/target/debug/uop``. Without one the tests that need it skip, saying so, unless
``UOP_REQUIRE_BINARY=1`` (CI), which makes its absence a failure.
"""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
#: Small but real labelling runs: few surface points keep the debug binary quick.
LABEL_FLAGS = ["--surface-points", "3000", "--seed", "5"]


def find_uop():
    """The `uop` binary to test against, or None."""
    if os.environ.get("UOP_BIN"):
        return Path(os.environ["UOP_BIN"])
    target = Path(os.environ.get("CARGO_TARGET_DIR") or REPO / "target")
    for profile in ("debug", "release"):
        p = target / profile / "uop"
        if p.is_file() and os.access(p, os.X_OK):
            return p
    return None


class Uop:
    """Runs the binary; a failed command fails the test with its output."""

    def __init__(self, path: Path):
        self.path = path

    def __call__(self, *args, **kw) -> subprocess.CompletedProcess:
        cmd = [str(self.path), *map(str, args)]
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=kw.pop("timeout", 900),
                           **kw)
        if r.returncode != 0:
            pytest.fail(f"{' '.join(cmd)} exited {r.returncode}\n{r.stdout}\n{r.stderr}")
        return r


@pytest.fixture(scope="session")
def uop() -> Uop:
    p = find_uop()
    if p is None or not p.exists():
        why = (f"no uop binary (looked at $UOP_BIN, $CARGO_TARGET_DIR/debug/uop and "
               f"{REPO / 'target/debug/uop'}; build it with `cargo build -p uop`)")
        if os.environ.get("UOP_REQUIRE_BINARY") == "1":
            pytest.fail(f"UOP_REQUIRE_BINARY=1 but {why}")
        pytest.skip(f"skipping: {why}")
    return Uop(p)


@pytest.fixture(scope="session")
def label_run(uop, tmp_path_factory):
    """`uop synth` meshes labelled by `uop label DIR --out shard.mcap`: (shard, meshes dir)."""
    root = tmp_path_factory.mktemp("label")
    meshes = root / "meshes"
    uop("synth", "--out", meshes, "--count", "4", "--seed", "11")
    shard = root / "shard.mcap"
    uop("label", meshes, "--out", shard, *LABEL_FLAGS)
    return shard, meshes


@pytest.fixture(scope="session")
def label_shard(label_run) -> Path:
    return label_run[0]


@pytest.fixture(scope="session")
def exports(uop, label_shard, tmp_path_factory):
    """`uop dataset export` of every object of the label shard: {object_id: directory}."""
    root = tmp_path_factory.mktemp("export")
    out = {}
    ids = [json.loads(line)["object_id"]
           for line in uop("dataset", "cat", label_shard).stdout.splitlines() if line.strip()]
    assert ids, "uop dataset cat printed no annotation"
    for oid in ids:
        d = root / oid
        uop("dataset", "export", label_shard, "--id", oid, "--out", d)
        out[oid] = d
    return out


@pytest.fixture(scope="session")
def farm_dir(uop, tmp_path_factory) -> Path:
    """A dataset from `uop farm local` (several shards, manifest, meshes). Read-only: tests that
    damage it work on a copy."""
    out = tmp_path_factory.mktemp("farm") / "uop-data"
    uop("farm", "local", "--synth", "5", "--workers", "1", "--threads", "2", "--shard-size", "2",
        "--out", out, *LABEL_FLAGS)
    return out
