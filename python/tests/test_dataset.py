"""A `uop farm local` directory: manifest, random access across shards, checksums, and splits equal
to the ones `uop dataset split` writes."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

import uop_dataset as ud


def test_manifest_and_shards_agree(farm_dir):
    ds = ud.Dataset(farm_dir)
    m = ds.manifest
    assert m is not None and len(m.shards) == len(list(farm_dir.glob("*.mcap"))) >= 2
    per_shard = [oid for s in ds.shards for oid in s.object_ids]
    assert ds.object_ids == per_shard and len(ds) == m.total_objects == 5
    objects = list(ds)
    assert [o.object_id for o in objects] == ds.object_ids
    assert sum(len(o.views) for o in objects) == m.total_views
    assert ud.Dataset(farm_dir / "manifest.json").object_ids == ds.object_ids
    ds.verify_checksums()
    assert ds.checksum_problems() == []


def test_random_access_goes_to_the_right_shard(farm_dir):
    ds = ud.Dataset(farm_dir)
    by_id = {o.object_id: o for o in ds}
    locations = ds.manifest.object_locations()
    for oid in reversed(ds.object_ids):
        obj = ds[oid]
        assert np.array_equal(obj.surface.points, by_id[oid].surface.points)
        assert oid in ud.Shard(farm_dir / locations[oid]).object_ids
    with pytest.raises(ud.ObjectNotFoundError):
        ds["no-such-object"]


def test_one_shard_and_a_directory_without_manifest(farm_dir, tmp_path):
    first = sorted(farm_dir.glob("*.mcap"))[0]
    assert ud.Dataset(first).object_ids == ud.Shard(first).object_ids
    d = tmp_path / "bare"
    d.mkdir()
    for p in farm_dir.glob("*.mcap"):
        shutil.copy(p, d)
    bare = ud.Dataset(d)
    assert bare.manifest is None and bare.object_ids == ud.Dataset(farm_dir).object_ids
    with pytest.raises(ud.ManifestError, match="manifest"):
        bare.verify_checksums()


def test_checksum_mismatches_name_the_file(farm_dir, tmp_path):
    d = tmp_path / "copy"
    shutil.copytree(farm_dir, d, ignore=shutil.ignore_patterns("meshes"))
    shards = sorted(d.glob("*.mcap"))
    data = bytearray(shards[0].read_bytes())
    data[len(data) // 2] ^= 1
    shards[0].write_bytes(bytes(data))
    shutil.copy(shards[1], d / "extra.mcap")
    shards[-1].unlink()
    with pytest.raises(ud.ChecksumError) as e:
        ud.Dataset(d).verify_checksums()
    problems = e.value.problems
    assert len(problems) == 3
    assert any(str(shards[0]) in p and "sha256" in p for p in problems)
    assert any("extra.mcap" in p and "not listed" in p for p in problems)
    assert any(str(shards[-1]) in p and "missing" in p for p in problems)
    data.append(0)
    shards[0].write_bytes(bytes(data))
    assert any(str(shards[0]) in p and "bytes" in p for p in ud.Dataset(d).checksum_problems())


def test_bad_manifest(tmp_path):
    (tmp_path / "manifest.json").write_text(json.dumps({"format": "something-else"}))
    with pytest.raises(ud.ManifestError, match="unknown manifest format"):
        ud.Dataset(tmp_path)
    (tmp_path / "manifest.json").write_text("{not json")
    with pytest.raises(ud.ManifestError, match="manifest.json"):
        ud.Dataset(tmp_path)


@pytest.mark.parametrize(
    "ratio,seed", [(0.8, 0), (0.8, 1), (0.5, 7), (0.3, 12345678901234), (1.0, 2), (0.0, 3)])
def test_split_equals_the_rust_split(uop, farm_dir, tmp_path, ratio, seed):
    uop("dataset", "split", farm_dir, "--ratio", ratio, "--seed", seed, "--out", tmp_path)
    rust = json.loads((tmp_path / "split.json").read_text())
    ds = ud.Dataset(farm_dir)
    mine = ds.make_split(train_ratio=ratio, seed=seed)
    assert mine.to_json() == rust
    assert ud.Split.load(tmp_path).to_json() == rust
    for side in ("train", "validation", "test"):
        assert (tmp_path / f"{side}.txt").read_text().split() == getattr(mine, side)
    # From the manifest's ids alone, without reading a shard.
    assert ud.make_split(ds.manifest.object_ids, ratio, seed).to_json() == rust


def test_split_with_a_held_out_source(uop, farm_dir, tmp_path):
    ds = ud.Dataset(farm_dir)
    source = next(ds.annotations()).source
    uop("dataset", "split", farm_dir, "--seed", "4", "--holdout-source", source, "--out", tmp_path)
    rust = json.loads((tmp_path / "split.json").read_text())
    assert ds.make_split(seed=4, holdout_sources=[source]).to_json() == rust
    assert rust["test"]
    with pytest.raises(ValueError, match="no object has source"):
        ds.make_split(holdout_sources=["no-such-source"])


def test_dataset_split_prefers_split_json(uop, farm_dir, tmp_path):
    d = tmp_path / "copy"
    shutil.copytree(farm_dir, d, ignore=shutil.ignore_patterns("meshes"))
    ds = ud.Dataset(d)
    # Without split.json: the trainer's default, 8:2 with seed 0.
    default = ds.split()
    assert default == ud.make_split(ds.object_ids, 0.8, 0)
    assert sorted(default.train + default.validation) == sorted(ds.object_ids)
    uop("dataset", "split", d, "--ratio", "0.4", "--seed", "9")
    loaded = ud.Dataset(d).split()
    assert loaded.seed == 9 and loaded.train_ratio == 0.4
    assert loaded == ds.make_split(0.4, 9)
    for oid in ds.object_ids:
        assert loaded.side(oid) == ("train" if ud.split_fraction(oid, 9) < 0.4 else "validation")
