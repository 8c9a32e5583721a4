#!/usr/bin/env python3
"""Decode every message of a UOP-Sim shard with the PyPI packages `mcap` and
`mcap-protobuf-support` only (no code of this project), using the schemas embedded in the file.

    python3 decode_shard.py SHARD.mcap [EXPECT.json]

Checks the structure any consumer relies on (encodings, per-object completeness, array lengths,
label ranges, the Foxglove topics) and, given EXPECT.json from the Rust test, exact counts, ids
and a few field values. Exits non-zero naming the first failed check.
"""

import json
import math
import sys
from collections import Counter, defaultdict

from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

ANNOTATION = "/uop/annotation"
SURFACE = "/uop/surface"
VIEW = "/uop/view"
FOX_SURFACE = "/foxglove/surface"
FOX_PLANES = "/foxglove/planes"
SCHEMAS = {
    ANNOTATION: "uop.dataset.v1.ObjectAnnotation",
    SURFACE: "uop.dataset.v1.SurfaceCloud",
    VIEW: "uop.dataset.v1.PartialView",
    FOX_SURFACE: "foxglove.PointCloud",
    FOX_PLANES: "foxglove.SceneUpdate",
}


def check(cond, what):
    if not cond:
        raise AssertionError(what)


def check_labels(what, n, instance, stable, plane_mask, planes):
    check(len(instance) == n, f"{what}: {len(instance)} instances for {n} points")
    check(len(stable) == n, f"{what}: {len(stable)} stable flags for {n} points")
    check(len(plane_mask) == n, f"{what}: {len(plane_mask)} masks for {n} points")
    for i in range(n):
        inst = instance[i]
        check(-1 <= inst < len(planes), f"{what}: point {i} instance {inst}")
        check(stable[i] == (inst >= 0), f"{what}: point {i} stable flag")
        check(plane_mask[i] >> len(planes) == 0, f"{what}: point {i} mask bits")
        if inst >= 0:
            check(planes[inst].stable, f"{what}: point {i} on unstable plane")
            check(plane_mask[i] >> inst & 1, f"{what}: point {i} mask lacks its plane")


def main(argv):
    if len(argv) < 2:
        print(__doc__, file=sys.stderr)
        return 2
    expect = None
    if len(argv) > 2:
        with open(argv[2]) as f:
            expect = json.load(f)

    counts = Counter()
    annotations = []
    surfaces = {}
    views = defaultdict(list)
    fox_surfaces = []
    fox_planes = []
    with open(argv[1], "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        check(summary is not None, "no summary section")
        for channel in summary.channels.values():
            schema = summary.schemas[channel.schema_id]
            check(channel.message_encoding == "protobuf", f"{channel.topic} encoding")
            check(schema.encoding == "protobuf", f"{channel.topic} schema encoding")
            check(SCHEMAS.get(channel.topic) == schema.name, f"{channel.topic}: {schema.name}")
        for schema, channel, message, proto in reader.iter_decoded_messages():
            topic = channel.topic
            counts[topic] += 1
            check(message.log_time == message.publish_time, "log and publish time differ")
            if topic == ANNOTATION:
                annotations.append(proto)
            elif topic == SURFACE:
                surfaces[proto.object_id] = proto
            elif topic == VIEW:
                views[proto.object_id].append(proto)
            elif topic == FOX_SURFACE:
                fox_surfaces.append(proto)
            elif topic == FOX_PLANES:
                fox_planes.append(proto)
            else:
                raise AssertionError(f"unexpected topic {topic}")
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}

    check(summary.statistics.message_count == sum(counts.values()), "statistics message count")
    check("uop.shard" in metadata, "no uop.shard metadata")
    meta = metadata["uop.shard"]
    check(int(meta["objects"]) == len(annotations), "metadata object count")
    check(int(meta["views"]) == counts[VIEW], "metadata view count")
    check(json.loads(meta["object_ids"]) == [a.object_id for a in annotations], "metadata ids")

    check(len(fox_surfaces) == len(annotations), "one foxglove cloud per object")
    check(len(fox_planes) == len(annotations), "one scene update per object")
    for a, pc, su in zip(annotations, fox_surfaces, fox_planes):
        s = surfaces.get(a.object_id)
        check(s is not None, f"{a.object_id}: no surface cloud")
        n = len(s.points) // 3
        check(len(s.points) == 3 * n == 3 * a.num_surface_points, f"{a.object_id}: points")
        check(len(s.normals) in (0, 3 * n), f"{a.object_id}: normals")
        check(all(math.isfinite(x) for x in s.points), f"{a.object_id}: finite points")
        check_labels(f"{a.object_id} surface", n, s.instance, s.stable, s.plane_mask, a.planes)
        for k, p in enumerate(a.planes):
            length = math.sqrt(sum(c * c for c in p.normal))
            check(len(p.normal) == 3 and abs(length - 1) < 1e-6, f"{a.object_id}: plane {k}")
        vs = views[a.object_id]
        check(len(vs) == a.num_views, f"{a.object_id}: {len(vs)} of {a.num_views} views")
        for i, v in enumerate(vs):
            check(v.view_index == i, f"{a.object_id}: view order")
            m = len(v.points) // 3
            check(len(v.points) == 3 * m, f"{a.object_id}: view {i} points")
            check_labels(f"{a.object_id} view {i}", m, v.instance, v.stable, v.plane_mask, a.planes)
            check(len(v.camera_pose.orientation) == 4, f"{a.object_id}: view {i} pose")
        check(pc.frame_id == "object", "foxglove frame")
        check(pc.point_stride == 20 and len(pc.data) == 20 * n, f"{a.object_id}: cloud bytes")
        check([fd.name for fd in pc.fields] == ["x", "y", "z", "instance", "stable"], "fields")
        check(su.entities[0].id == a.object_id, f"{a.object_id}: scene entity id")
        check(len(su.entities[0].arrows) == len(a.planes), f"{a.object_id}: one arrow per plane")

    if expect is not None:
        check(dict(counts) == expect["counts"], f"counts {dict(counts)} != {expect['counts']}")
        check([a.object_id for a in annotations] == expect["object_ids"], "object ids")
        a0 = annotations[0]
        e0 = expect["first"]
        check(a0.scale == e0["scale"], f"scale {a0.scale} != {e0['scale']}")
        check(a0.source == e0["source"], "source")
        check(a0.mass_source == e0["mass_source"], "mass_source")
        check(a0.DESCRIPTOR.fields_by_name["mass_source"].enum_type.values_by_number[
            a0.mass_source].name == e0["mass_source_name"], "mass_source name")
        check(len(a0.planes) == e0["planes"], "plane count")
        check(list(a0.planes[0].normal) == e0["plane0_normal"], "plane 0 normal")
        trials = a0.planes[0].tilt_trials
        check([t.HasField("instability") for t in trials] == e0["instability_present"],
              "optional instability presence")
        check(a0.drops.total == e0["drops_total"], "drops.total")
        check(a0.mesh_stats.vertices == e0["mesh_vertices"], "mesh_stats.vertices")
        check(a0.params_json == e0["params_json"], "params_json")
        s0 = surfaces[a0.object_id]
        check(list(s0.points[:3]) == e0["surface_point0"], "first surface point (float32 exact)")
        check(list(s0.instance[:5]) == e0["surface_instance5"], "first instances")
        check([bool(x) for x in s0.stable[:5]] == e0["surface_stable5"], "first stable flags")
        check(list(s0.plane_mask[:5]) == e0["surface_mask5"], "first masks")
        if views[a0.object_id]:
            v0 = views[a0.object_id][0]
            check(v0.intrinsics.fx == e0["view0_fx"], "view 0 fx")
            check(v0.hits == e0["view0_hits"], "view 0 hits")

    print(
        f"decode_shard: OK: {sum(counts.values())} messages, {len(annotations)} objects, "
        f"{counts[VIEW]} views decoded from {argv[1]}"
    )
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main(sys.argv))
    except AssertionError as e:
        print(f"decode_shard: FAILED: {e}", file=sys.stderr)
        sys.exit(1)
