"""Frames and scale: points map back onto the mesh file in its own units, and the object-frame
centre of mass equals what the Rust writer put in the shard (the tail of the plane arrows)."""

from __future__ import annotations

import numpy as np
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

import uop_dataset as ud


def read_obj(path):
    """Vertices (V, 3) and triangles (T, 3) of an OBJ file (polygons fanned)."""
    verts, faces = [], []
    for line in path.read_text().splitlines():
        w = line.split()
        if not w:
            continue
        if w[0] == "v":
            verts.append([float(x) for x in w[1:4]])
        elif w[0] == "f":
            idx = [int(x.split("/")[0]) for x in w[1:]]
            idx = [i - 1 if i > 0 else len(verts) + i for i in idx]
            faces += [[idx[0], idx[j], idx[j + 1]] for j in range(1, len(idx) - 1)]
    return np.array(verts), np.array(faces)


def distance_to_mesh(points, verts, tris):
    """Distance from each point to the nearest triangle (exact closest-point test)."""
    a, b, c = (verts[tris[:, i]][None] for i in range(3))
    p = points[:, None, :]
    ab, ac = b - a, c - a
    n = np.cross(ab, ac)
    n /= np.linalg.norm(n, axis=-1, keepdims=True) + 1e-300
    # Projection onto the plane, kept when it falls inside the triangle.
    d_plane = np.einsum("ptk,ptk->pt", p - a, np.broadcast_to(n, (len(points),) + n.shape[1:]))
    q = p - d_plane[..., None] * n
    def side(u, v):
        return np.einsum("ptk,ptk->pt", np.cross(v - u, q - u), np.broadcast_to(n, q.shape))
    inside = (side(a, b) >= 0) & (side(b, c) >= 0) & (side(c, a) >= 0)
    def seg(u, v):
        uv = v - u
        t = np.clip(np.einsum("ptk,ptk->pt", p - u, np.broadcast_to(uv, q.shape))
                    / (np.einsum("ptk,ptk->pt", uv, uv) + 1e-300), 0, 1)
        return np.linalg.norm(p - (u + t[..., None] * uv), axis=-1)
    d = np.minimum(np.minimum(seg(a, b), seg(b, c)), seg(c, a))
    d = np.where(inside, np.abs(d_plane), d)
    return d.min(axis=1)


def test_points_map_back_onto_the_mesh_in_its_units(label_run):
    shard, meshes = label_run
    rng = np.random.default_rng(0)
    for obj in ud.Shard(shard):
        a = obj.annotation
        verts, tris = read_obj(meshes / a.source_path)
        lo, hi = verts.min(axis=0), verts.max(axis=0)
        extent = (hi - lo).max()
        # The annotation's frame is the mesh file's bounding box.
        assert np.allclose(a.bbox_center, (lo + hi) / 2, rtol=0, atol=1e-12 * extent)
        assert np.allclose(a.bbox_size, hi - lo, rtol=0, atol=1e-12 * extent)
        assert np.isclose(a.scale, a.params["target_size"] / extent, rtol=1e-12)
        surface = a.to_mesh_frame(obj.surface.points)
        assert np.all(surface >= lo - 1e-6 * extent) and np.all(surface <= hi + 1e-6 * extent)
        # Dense samples of the surface nearly reach every side of the box.
        assert np.allclose(surface.min(axis=0), lo, atol=0.05 * extent)
        assert np.allclose(surface.max(axis=0), hi, atol=0.05 * extent)
        pick = rng.choice(len(surface), size=min(300, len(surface)), replace=False)
        d = distance_to_mesh(surface[pick], verts, tris)
        assert d.max() < 1e-5 * extent, (a.source_path, d.max() / extent)
        for v in obj.views:
            if len(v):
                back = a.to_mesh_frame(v.points)
                assert np.all(back >= lo - 0.02 * extent) and np.all(back <= hi + 0.02 * extent)
        # The two mappings are inverse to each other.
        assert np.allclose(a.to_object_frame(surface), obj.surface.points, atol=1e-7)


def test_center_of_mass_in_the_object_frame_equals_the_writers(label_shard):
    tails = {}
    with open(label_shard, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _s, _c, _m, update in reader.iter_decoded_messages(topics=["/foxglove/planes"]):
            e = update.entities[0]
            p = e.arrows[0].pose.position
            tails[e.id] = [p.x, p.y, p.z]
    annotations = list(ud.Shard(label_shard).annotations())
    assert set(tails) == {a.object_id for a in annotations}
    for a in annotations:
        assert a.center_of_mass_object.tolist() == tails[a.object_id]


def test_camera_pose_looks_at_the_points(label_shard):
    for obj in ud.Shard(label_shard):
        for v in obj.views:
            if not len(v):
                continue
            r = v.camera_pose.rotation
            assert np.allclose(r.T @ r, np.eye(3), atol=1e-9)
            cam = v.camera_pose.to_camera(v.points)
            # In front of an OpenCV camera (z forward), and inside its image.
            assert np.all(cam[:, 2] > 0)
            k = v.intrinsics.matrix
            uv = (cam @ k.T)[:, :2] / cam[:, 2:3]
            margin = 0.05 * v.intrinsics.width
            assert np.all(uv >= -margin) and np.all(uv[:, 0] <= v.intrinsics.width + margin)
            assert np.all(uv[:, 1] <= v.intrinsics.height + margin)
