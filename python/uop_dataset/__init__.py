"""Reading UOP-Sim dataset shards (MCAP + protobuf, as written by uop-farm) into NumPy arrays.

>>> import uop_dataset as ud
>>> ds = ud.Dataset("uop-data")                # doctest: +SKIP
>>> obj = ds[ds.split().train[0]]              # doctest: +SKIP
>>> obj.views[0].points.shape                  # doctest: +SKIP
(2048, 3)

``uop_dataset.pytorch`` holds a PyTorch ``Dataset`` (and is the only module that imports torch).
"""

from .dataset import MANIFEST_FILE, Dataset, Manifest, ShardEntry, open_dataset, sha256_file
from .errors import (
    ChecksumError,
    CorruptShardError,
    ManifestError,
    NotAShardError,
    ObjectNotFoundError,
    ShardError,
    TruncatedShardError,
    UopDatasetError,
)
from .records import (
    Annotation,
    CameraIntrinsics,
    CameraPose,
    MassProperties,
    ObjectRecord,
    PartialView,
    Plane,
    SurfaceCloud,
    TiltTrial,
)
from .sampling import normalise, resample
from .shard import Shard, ShardMetadata, open_shard
from .split import SPLIT_FILE, Split, make_split, split_fraction

__version__ = "0.1.0"

__all__ = [
    "Annotation",
    "CameraIntrinsics",
    "CameraPose",
    "ChecksumError",
    "CorruptShardError",
    "Dataset",
    "MANIFEST_FILE",
    "Manifest",
    "ManifestError",
    "MassProperties",
    "NotAShardError",
    "ObjectNotFoundError",
    "ObjectRecord",
    "PartialView",
    "Plane",
    "SPLIT_FILE",
    "Shard",
    "ShardEntry",
    "ShardError",
    "ShardMetadata",
    "Split",
    "SurfaceCloud",
    "TiltTrial",
    "TruncatedShardError",
    "UopDatasetError",
    "make_split",
    "normalise",
    "open_dataset",
    "open_shard",
    "resample",
    "sha256_file",
    "split_fraction",
]
