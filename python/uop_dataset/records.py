"""The records of one object as plain Python objects holding NumPy arrays.

Frames and units (``proto/proto/uop/dataset/v1/annotation.proto``):

* *input frame*: the mesh file's own axes and units;
* *object frame*: the input axes, origin at the centre of the input mesh's axis-aligned bounding
  box, metres at the normalised size: ``p_object = (p_input - bbox_center) * scale``.

Clouds, views and camera poses are in the object frame; ``bbox_center``, ``bbox_size`` and
``center_of_mass`` are in input units. Plane normals are directions, the same in both frames.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional

import numpy as np

#: Names of ``uop.dataset.v1.MassSource`` values, as ``uop label --json`` prints them.
MASS_SOURCES = {0: "unspecified", 1: "volume", 2: "union_voxels", 3: "hull"}


def _vec(values, n: int, what: str) -> np.ndarray:
    a = np.asarray(list(values), dtype=np.float64)
    if a.shape != (n,):
        raise ValueError(f"{what} has {a.size} values, expected {n}")
    return a


def _points(flat, what: str) -> np.ndarray:
    a = np.asarray(flat, dtype=np.float32)
    if a.size % 3:
        raise ValueError(f"{what}: {a.size} coordinates is not a multiple of 3")
    return a.reshape(-1, 3)


def _labels(msg, n: int, what: str):
    instance = np.asarray(msg.instance, dtype=np.int32)
    stable = np.asarray(msg.stable, dtype=bool)
    mask = np.asarray(msg.plane_mask, dtype=np.uint64)
    for name, a in (("instance", instance), ("stable", stable), ("plane_mask", mask)):
        if a.shape != (n,):
            raise ValueError(f"{what}: {a.size} {name} values for {n} points")
    return instance, stable, mask


class _Labelled:
    """What labelled clouds (surface, views) share: ``points`` and ``plane_mask``."""

    points: np.ndarray
    plane_mask: np.ndarray

    def in_support(self, k: int) -> np.ndarray:
        """Per point, bool: whether it lies in plane ``k``'s support region (stable or not)."""
        if not 0 <= k < 64:
            raise ValueError(f"plane {k}: plane masks hold planes 0..63")
        return (self.plane_mask >> np.uint64(k)) & np.uint64(1) == np.uint64(1)

    def __len__(self) -> int:
        return len(self.points)


@dataclass
class TiltTrial:
    """One tilted-table trial of a candidate plane."""

    azimuth_deg: float
    rotation_deg: float
    #: Metres at the normalised scale.
    slide_m: float
    #: ``None`` when the trial stopped early (the object had already turned or slid too far).
    instability: Optional[float]
    stable: bool


@dataclass
class Plane:
    """A candidate placement plane; index k is plane k of instance labels and mask bit k."""

    #: Outward unit normal of the face the object stands on (object -> table), shape (3,).
    normal: np.ndarray
    drops: int
    #: Tilt verdict: held in every tilted trial. Only stable planes get instance labels.
    stable: bool
    #: Single-facet analytic margin atan(d/h), degrees, and its verdict.
    tilt_margin_deg: float
    analytic_stable: bool
    #: Rocking-aware analytic margin (degrees) and verdict: the hull rolled quasi-statically on the
    #: tilted table within the trials' rotation allowance.
    rocking_margin_deg: float
    rocking_stable: bool
    support_points: int
    refined: bool
    #: Weakest tipping direction in the plane, shape (3,).
    weakest_direction: np.ndarray
    tilt_trials: List[TiltTrial]


@dataclass
class MassProperties:
    """Mass properties. Mass, volume and inertia are at the normalised scale; the centre of mass is
    in the input frame and units (see :meth:`Annotation.center_of_mass_object`)."""

    #: How they were computed: ``volume``, ``union_voxels`` or ``hull``.
    source: str
    mass_kg: float
    volume_m3: float
    #: Input frame and units, shape (3,).
    center_of_mass: np.ndarray
    #: About the centre of mass, kg m^2, shape (3, 3).
    inertia: np.ndarray


@dataclass
class Annotation:
    """Everything known about one object except its point clouds."""

    object_id: str
    source: str
    source_path: str
    mesh_sha256: str
    #: Factor from input units to metres at the normalised size.
    scale: float
    #: Centre of the input mesh's bounding box, input units, shape (3,): the object frame's origin.
    bbox_center: np.ndarray
    #: Sides of that bounding box, input units, shape (3,).
    bbox_size: np.ndarray
    mass: MassProperties
    planes: List[Plane]
    #: ``total``, ``settled``, ``unsettled``, ``simulated``, ``mean_steps``.
    drops: Dict[str, float]
    #: Sizes of the mesh and its hull, and what the mass stage found.
    mesh_stats: Dict[str, int]
    params_sha256: str
    params_json: str
    num_views: int
    num_surface_points: int
    generator_version: str
    seed: int
    #: The decoded protobuf message, for fields this class does not surface.
    proto: Any = field(repr=False, compare=False, default=None)

    @property
    def params(self) -> Dict[str, Any]:
        """The labelling parameters, parsed from ``params_json``."""
        return json.loads(self.params_json)

    @property
    def stable_planes(self) -> List[int]:
        """Indices of the stable planes (the instance labels in use)."""
        return [k for k, p in enumerate(self.planes) if p.stable]

    def to_mesh_frame(self, points) -> np.ndarray:
        """Maps object-frame points (metres, normalised) back to the mesh's own units and frame:
        ``p_input = p_object / scale + bbox_center``. Returns float64, shape (N, 3)."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        return p / self.scale + self.bbox_center

    def to_object_frame(self, points) -> np.ndarray:
        """Maps mesh-frame points (input units) into the object frame:
        ``p_object = (p_input - bbox_center) * scale``. Returns float64, shape (N, 3)."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        return (p - self.bbox_center) * self.scale

    @property
    def center_of_mass_object(self) -> np.ndarray:
        """The centre of mass in the object frame (the frame of the clouds), shape (3,)."""
        return self.to_object_frame(self.mass.center_of_mass)[0]

    @classmethod
    def from_proto(cls, m) -> "Annotation":
        """Converts a decoded ``uop.dataset.v1.ObjectAnnotation``."""
        what = f"object {m.object_id}"
        planes = [
            Plane(
                normal=_vec(p.normal, 3, f"{what}: plane {k} normal"),
                drops=p.drops,
                stable=p.stable,
                tilt_margin_deg=p.tilt_margin_deg,
                analytic_stable=p.analytic_stable,
                rocking_margin_deg=p.rocking_margin_deg,
                rocking_stable=p.rocking_stable,
                support_points=p.support_points,
                refined=p.refined,
                weakest_direction=_vec(p.weakest_direction, 3, f"{what}: plane {k} direction"),
                tilt_trials=[
                    TiltTrial(
                        azimuth_deg=t.azimuth_deg,
                        rotation_deg=t.rotation_deg,
                        slide_m=t.slide_m,
                        instability=t.instability if t.HasField("instability") else None,
                        stable=t.stable,
                    )
                    for t in p.tilt_trials
                ],
            )
            for k, p in enumerate(m.planes)
        ]
        d, s = m.drops, m.mesh_stats
        return cls(
            object_id=m.object_id,
            source=m.source,
            source_path=m.source_path,
            mesh_sha256=m.mesh_sha256,
            scale=m.scale,
            bbox_center=_vec(m.bbox_center, 3, f"{what}: bbox_center"),
            bbox_size=_vec(m.bbox_size, 3, f"{what}: bbox_size"),
            mass=MassProperties(
                source=MASS_SOURCES.get(m.mass_source, str(m.mass_source)),
                mass_kg=m.mass_kg,
                volume_m3=m.volume_m3,
                center_of_mass=_vec(m.center_of_mass, 3, f"{what}: center_of_mass"),
                inertia=_vec(m.inertia, 9, f"{what}: inertia").reshape(3, 3),
            ),
            planes=planes,
            drops={k: getattr(d, k) for k in ("total", "settled", "unsettled", "simulated",
                                              "mean_steps")},
            mesh_stats={k: getattr(s, k) for k in ("vertices", "triangles", "parts",
                                                   "hull_vertices", "hull_facets", "shells",
                                                   "closed_shells", "flipped_triangles")},
            params_sha256=m.params_sha256,
            params_json=m.params_json,
            num_views=m.num_views,
            num_surface_points=m.num_surface_points,
            generator_version=m.generator_version,
            seed=m.seed,
            proto=m,
        )


@dataclass
class SurfaceCloud(_Labelled):
    """Area-weighted samples of the whole surface with their labels, object frame."""

    object_id: str
    #: (N, 3) float32, metres.
    points: np.ndarray
    #: (N, 3) float32 outward unit normals, or (0, 3) when the shard has none.
    normals: np.ndarray
    #: (N,) int32: index of the first stable plane whose support region holds the point, -1 none.
    instance: np.ndarray
    #: (N,) bool: ``instance >= 0``.
    stable: np.ndarray
    #: (N,) uint64: bit k set when the point is in plane k's support region, stable or not.
    plane_mask: np.ndarray

    @classmethod
    def from_proto(cls, m) -> "SurfaceCloud":
        """Converts a decoded ``uop.dataset.v1.SurfaceCloud``."""
        what = f"object {m.object_id} surface"
        points = _points(m.points, what)
        normals = _points(m.normals, f"{what} normals")
        if len(normals) not in (0, len(points)):
            raise ValueError(f"{what}: {len(normals)} normals for {len(points)} points")
        instance, stable, mask = _labels(m, len(points), what)
        return cls(m.object_id, points, normals, instance, stable, mask)


@dataclass
class CameraIntrinsics:
    """Pinhole intrinsics of the virtual depth camera, pixels."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    @property
    def matrix(self) -> np.ndarray:
        """The 3x3 camera matrix K."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])


def quaternion_matrix(xyzw) -> np.ndarray:
    """The rotation matrix of a unit quaternion given as x, y, z, w."""
    x, y, z, w = (float(v) for v in xyzw)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


@dataclass
class CameraPose:
    """Camera pose in the object frame, OpenCV convention (x right, y down, z forward):
    ``p_object = R(orientation) p_camera + position``."""

    #: Optical centre, object frame, metres, shape (3,).
    position: np.ndarray
    #: Unit quaternion x, y, z, w, shape (4,).
    orientation: np.ndarray

    @property
    def rotation(self) -> np.ndarray:
        """R, 3x3: camera axes in object coordinates (columns)."""
        return quaternion_matrix(self.orientation)

    @property
    def matrix(self) -> np.ndarray:
        """The 4x4 camera -> object transform."""
        t = np.eye(4)
        t[:3, :3] = self.rotation
        t[:3, 3] = self.position
        return t

    def to_camera(self, points) -> np.ndarray:
        """Object-frame points in camera coordinates (``R^T (p - position)``), float64 (N, 3)."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        return (p - self.position) @ self.rotation


@dataclass
class PartialView(_Labelled):
    """What one depth camera saw of the object, labelled like the surface cloud."""

    object_id: str
    view_index: int
    #: (M, 3) float32, object frame, metres.
    points: np.ndarray
    #: (M,) int32, -1 for none.
    instance: np.ndarray
    #: (M,) bool.
    stable: np.ndarray
    #: (M,) uint64.
    plane_mask: np.ndarray
    intrinsics: Optional[CameraIntrinsics]
    camera_pose: Optional[CameraPose]
    #: Distinct points after voxel downsampling, before resampling to the stored count.
    unique_points: int
    #: Pixels whose ray hit the object; 0 means the view saw nothing and holds no points.
    hits: int
    noise_std_m: float

    @classmethod
    def from_proto(cls, m) -> "PartialView":
        """Converts a decoded ``uop.dataset.v1.PartialView``."""
        what = f"object {m.object_id} view {m.view_index}"
        points = _points(m.points, what)
        instance, stable, mask = _labels(m, len(points), what)
        i = m.intrinsics if m.HasField("intrinsics") else None
        p = m.camera_pose if m.HasField("camera_pose") else None
        return cls(
            object_id=m.object_id,
            view_index=m.view_index,
            points=points,
            instance=instance,
            stable=stable,
            plane_mask=mask,
            intrinsics=None if i is None else CameraIntrinsics(
                i.width, i.height, i.fx, i.fy, i.cx, i.cy),
            camera_pose=None if p is None else CameraPose(
                _vec(p.position, 3, f"{what}: camera position"),
                _vec(p.orientation, 4, f"{what}: camera orientation")),
            unique_points=m.unique_points,
            hits=m.hits,
            noise_std_m=m.noise_std_m,
        )


@dataclass
class ObjectRecord:
    """One object as stored in a shard: annotation, surface cloud and partial views."""

    annotation: Annotation
    surface: SurfaceCloud
    views: List[PartialView]

    @property
    def object_id(self) -> str:
        """The object's id (a hash of its catalogue path)."""
        return self.annotation.object_id
