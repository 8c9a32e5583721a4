"""The reader's arrays equal, object by object, what `uop dataset export` writes for the same
shard (written by `uop label`)."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

import uop_dataset as ud
from plyio import read_ply


def check_cloud(ply, cloud, with_normals):
    assert np.array_equal(np.stack([ply["x"], ply["y"], ply["z"]], axis=1), cloud.points)
    if with_normals:
        assert np.array_equal(np.stack([ply["nx"], ply["ny"], ply["nz"]], axis=1), cloud.normals)
    assert np.array_equal(ply["instance"], cloud.instance)
    assert np.array_equal(ply["stable"].astype(bool), cloud.stable)
    mask = ply["plane_mask_lo"].astype(np.uint64) | (ply["plane_mask_hi"].astype(np.uint64) << 32)
    assert np.array_equal(mask, cloud.plane_mask)


def test_objects_equal_the_rust_export(label_shard, exports):
    shard = ud.Shard(label_shard)
    assert shard.is_indexed
    objects = list(shard)
    assert [o.object_id for o in objects] == shard.object_ids == list(exports)
    for obj in objects:
        d = exports[obj.object_id]
        ply, _ = read_ply(d / f"{obj.object_id}_surface.ply")
        assert obj.surface.points.dtype == np.float32 and obj.surface.points.shape[1] == 3
        assert len(obj.surface) == obj.annotation.num_surface_points > 0
        check_cloud(ply, obj.surface, with_normals=True)
        assert len(obj.views) == obj.annotation.num_views
        assert len(list(d.glob("*_view*.ply"))) == len(obj.views)
        for v in obj.views:
            ply, comments = read_ply(d / f"{obj.object_id}_view{v.view_index:03}.ply")
            check_cloud(ply, v, with_normals=False)
            cam = next(c for c in comments if c.startswith("camera position"))
            pos, quat = re.match(r"camera position \[(.*)\] orientation xyzw \[(.*)\]",
                                 cam).groups()
            assert np.array_equal(np.array([float(x) for x in pos.split(",")]),
                                  v.camera_pose.position)
            assert np.array_equal(np.array([float(x) for x in quat.split(",")]),
                                  v.camera_pose.orientation)
        check_annotation(json.loads((d / f"{obj.object_id}_annotation.json").read_text()),
                         obj.annotation)


def check_annotation(j, a):
    for k in ("object_id", "source", "source_path", "mesh_sha256", "scale", "mass_kg",
              "volume_m3", "params_sha256", "params_json", "num_views", "num_surface_points",
              "generator_version", "seed"):
        want = j[k]
        got = {"mass_kg": a.mass.mass_kg, "volume_m3": a.mass.volume_m3}.get(k, getattr(a, k, None))
        assert got == want, k
    assert ud.records.MASS_SOURCES[j["mass_source"]] == a.mass.source
    assert a.bbox_center.tolist() == j["bbox_center"]
    assert a.bbox_size.tolist() == j["bbox_size"]
    assert a.mass.center_of_mass.tolist() == j["center_of_mass"]
    assert a.mass.inertia.ravel().tolist() == j["inertia"]
    assert a.drops == j["drops"]
    assert a.mesh_stats == j["mesh_stats"]
    assert a.params == json.loads(j["params_json"])
    assert len(a.planes) == len(j["planes"]) > 0
    for p, q in zip(a.planes, j["planes"]):
        assert p.normal.tolist() == q["normal"]
        assert p.weakest_direction.tolist() == q["weakest_direction"]
        for k in ("drops", "stable", "tilt_margin_deg", "analytic_stable", "support_points",
                  "refined"):
            assert getattr(p, k) == q[k], k
        assert [t.__dict__ for t in p.tilt_trials] == q["tilt_trials"]


def test_labels_follow_the_format_rules(label_shard):
    for obj in ud.Shard(label_shard):
        stable_planes = obj.annotation.stable_planes
        assert stable_planes == [k for k, p in enumerate(obj.annotation.planes) if p.stable]
        for cloud in [obj.surface, *obj.views]:
            # instance = the first stable plane whose support region (mask bit) holds the point.
            expect = np.full(len(cloud), -1, dtype=np.int32)
            for k in reversed(stable_planes):
                expect[cloud.in_support(k)] = k
            assert np.array_equal(cloud.instance, expect)
            assert np.array_equal(cloud.stable, cloud.instance >= 0)
            assert np.all(cloud.plane_mask >> np.uint64(len(obj.annotation.planes)) == 0)


def test_random_access_matches_a_full_read(label_shard):
    shard = ud.Shard(label_shard)
    full = {o.object_id: o for o in shard}
    for oid in reversed(shard.object_ids):
        one = shard[oid]
        assert one.object_id == oid
        assert np.array_equal(one.surface.points, full[oid].surface.points)
        assert [v.view_index for v in one.views] == [v.view_index for v in full[oid].views]
    with pytest.raises(ud.ObjectNotFoundError, match="nope"):
        shard.get("nope")
    assert [a.object_id for a in shard.annotations()] == shard.object_ids


def test_metadata_and_counts(label_shard):
    shard = ud.Shard(label_shard)
    m = shard.metadata
    assert m.format == "uop-sim-shard/1"
    assert m.objects == len(shard) == 4
    objects = list(shard)
    assert m.views == sum(len(o.views) for o in objects)
    assert m.params_sha256 == objects[0].annotation.params_sha256
    counts = shard.message_counts()
    assert counts["/uop/annotation"] == counts["/uop/surface"] == 4
    assert counts["/uop/view"] == m.views
