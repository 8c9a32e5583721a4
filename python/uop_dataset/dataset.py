"""A dataset: a directory of shards with its ``manifest.json`` (and ``split.json``), as
``uop farm local`` and ``uop dataset manifest`` write it; or a single shard."""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Dict, Iterator, List, Optional, Sequence

from ._files import read_json
from .errors import ChecksumError, ManifestError, ObjectNotFoundError
from .records import Annotation, ObjectRecord
from .shard import Shard
from .split import SPLIT_FILE, Split, make_split

MANIFEST_FILE = "manifest.json"
MANIFEST_FORMAT = "uop-sim-manifest/1"


@dataclass
class ShardEntry:
    """One shard as the manifest lists it."""

    #: File name, relative to the manifest's directory.
    file: str
    sha256: str
    bytes: int
    objects: int
    views: int
    object_ids: List[str]
    shard_index: int
    params_sha256: str
    generator_version: str


@dataclass
class Manifest:
    """``manifest.json``: every shard of a directory with its checksum and counts."""

    path: Path
    shards: List[ShardEntry]
    generator_version: Optional[str]
    params_sha256: Optional[str]
    total_objects: int
    total_views: int
    total_bytes: int

    @classmethod
    def load(cls, path: "os.PathLike[str] | str") -> "Manifest":
        """Reads ``path``, or ``path/manifest.json`` for a directory."""
        p, doc = read_json(path, MANIFEST_FILE)
        if not isinstance(doc, dict) or doc.get("format") != MANIFEST_FORMAT:
            got = doc.get("format") if isinstance(doc, dict) else None
            raise ManifestError(p, f"unknown manifest format {got!r}")
        try:
            shards = [ShardEntry(**{k: s[k] for k in ShardEntry.__dataclass_fields__})
                      for s in doc["shards"]]
            return cls(p, shards, doc.get("generator_version"), doc.get("params_sha256"),
                       int(doc["total_objects"]), int(doc["total_views"]),
                       int(doc["total_bytes"]))
        except (KeyError, TypeError, ValueError) as e:
            raise ManifestError(p, f"malformed manifest: {e!r}") from e

    @property
    def directory(self) -> Path:
        """The directory the shard file names are relative to."""
        return self.path.parent

    def object_locations(self) -> Dict[str, str]:
        """Object id -> shard file name. An id in several shards keeps the first, as in Rust."""
        out: Dict[str, str] = {}
        for s in self.shards:
            for oid in s.object_ids:
                out.setdefault(oid, s.file)
        return out

    @property
    def object_ids(self) -> List[str]:
        """Every object id, in shard order (duplicates kept once)."""
        return list(self.object_locations())


def sha256_file(path: "os.PathLike[str] | str") -> str:
    """SHA-256 (hex) of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def shard_paths(directory: "os.PathLike[str] | str") -> List[Path]:
    """The ``*.mcap`` files of a directory, sorted by name (writers' ``*.mcap.tmp-*`` are not
    shards and are left out)."""
    d = Path(directory)
    return sorted((p for p in d.iterdir() if p.suffix == ".mcap" and p.is_file()),
                  key=lambda p: p.name)


class Dataset:
    """Shards of a directory (through its manifest when there is one), a manifest file, or one
    shard. Iterating yields every object; ``dataset[object_id]`` reads just that object.

    >>> ds = Dataset("uop-data")                 # doctest: +SKIP
    >>> ds.verify_checksums()                    # doctest: +SKIP
    >>> train = ds.split().train                 # doctest: +SKIP
    >>> obj = ds[train[0]]                       # doctest: +SKIP
    """

    def __init__(self, path: "os.PathLike[str] | str"):
        p = Path(path)
        self.path = p
        self.manifest: Optional[Manifest] = None
        if p.is_file() and p.suffix == ".mcap":
            self.directory = p.parent
            self._paths = [p]
        elif p.is_file():
            self.manifest = Manifest.load(p)
            self.directory = self.manifest.directory
            self._paths = [self.directory / s.file for s in self.manifest.shards]
        elif p.is_dir():
            self.directory = p
            if (p / MANIFEST_FILE).exists():
                self.manifest = Manifest.load(p)
                self._paths = [p / s.file for s in self.manifest.shards]
            else:
                self._paths = shard_paths(p)
            if not self._paths:
                raise ManifestError(p, "no shards (*.mcap)")
        else:
            raise ManifestError(p, "no such file or directory")
        self._shards: Dict[Path, Shard] = {}
        self._locations: Optional[Dict[str, Path]] = None

    def __repr__(self) -> str:
        return f"Dataset({str(self.path)!r}, shards={len(self._paths)})"

    @property
    def shard_paths(self) -> List[Path]:
        """The shard files, in manifest (file name) order."""
        return list(self._paths)

    def shard(self, path: "os.PathLike[str] | str") -> Shard:
        """The (cached) :class:`Shard` of one file."""
        p = Path(path)
        s = self._shards.get(p)
        if s is None:
            s = self._shards[p] = Shard(p)
        return s

    @property
    def shards(self) -> List[Shard]:
        """Every shard, opened."""
        return [self.shard(p) for p in self._paths]

    def _object_locations(self) -> Dict[str, Path]:
        if self._locations is None:
            if self.manifest is not None:
                self._locations = {oid: self.directory / f
                                   for oid, f in self.manifest.object_locations().items()}
            else:
                self._locations = {}
                for p in self._paths:
                    for oid in self.shard(p).object_ids:
                        self._locations.setdefault(oid, p)
        return self._locations

    @property
    def object_ids(self) -> List[str]:
        """Every object id (from the manifest, else from each shard's metadata or a scan)."""
        return list(self._object_locations())

    def __len__(self) -> int:
        return len(self._object_locations())

    def __contains__(self, object_id: str) -> bool:
        return object_id in self._object_locations()

    def get(self, object_id: str) -> ObjectRecord:
        """One object, read from its shard only."""
        p = self._object_locations().get(object_id)
        if p is None:
            raise ObjectNotFoundError(self.path, object_id)
        return self.shard(p).get(object_id)

    def __getitem__(self, object_id: str) -> ObjectRecord:
        return self.get(object_id)

    def __iter__(self) -> Iterator[ObjectRecord]:
        """Every object of every shard; a damaged shard raises after its whole objects."""
        for p in self._paths:
            yield from self.shard(p)

    def annotations(self) -> Iterator[Annotation]:
        """Every annotation, reading only the annotation chunks."""
        for p in self._paths:
            yield from self.shard(p).annotations()

    def split(self) -> Split:
        """The split the trainer uses: ``split.json`` next to the shards when present (written by
        ``uop dataset split``), otherwise the default 8:2 split (seed 0) of every object id."""
        f = self.directory / SPLIT_FILE
        if f.exists():
            return Split.load(f)
        return make_split(self.object_ids)

    def make_split(self, train_ratio: float = 0.8, seed: int = 0,
                   holdout_sources: Sequence[str] = ()) -> Split:
        """A split computed as ``uop dataset split DIR --ratio R --seed S --holdout-source ...``
        does (sources are read from the annotations when objects are held out)."""
        if holdout_sources:
            pairs = [(a.object_id, a.source) for a in self.annotations()]
            missing = [h for h in holdout_sources if not any(s == h for _, s in pairs)]
            if missing:
                raise ValueError(f"no object has source {missing[0]!r}")
            return make_split(pairs, train_ratio, seed, holdout_sources)
        return make_split(self.object_ids, train_ratio, seed)

    def checksum_problems(self) -> List[str]:
        """Disagreements between the manifest and the shards on disk, one line each naming its
        file: listed but missing, present but not listed, other size, other SHA-256."""
        if self.manifest is None:
            raise ManifestError(self.directory / MANIFEST_FILE,
                                "missing (write it with `uop dataset manifest`)")
        problems = []
        listed = {s.file for s in self.manifest.shards}
        for p in shard_paths(self.directory):
            if p.name not in listed:
                problems.append(f"{p}: present but not listed in the manifest")
        for s in self.manifest.shards:
            p = self.directory / s.file
            if not p.is_file():
                problems.append(f"{p}: listed in the manifest but missing")
                continue
            size = p.stat().st_size
            if size != s.bytes:
                problems.append(f"{p}: {size} bytes, manifest says {s.bytes}")
                continue
            sha = sha256_file(p)
            if sha != s.sha256:
                problems.append(f"{p}: sha256 {sha}, manifest says {s.sha256}")
        return problems

    def verify_checksums(self) -> None:
        """Raises :class:`ChecksumError` listing every shard that disagrees with the manifest."""
        problems = self.checksum_problems()
        if problems:
            raise ChecksumError(self.manifest.path, problems)


def open_dataset(path: "os.PathLike[str] | str") -> Dataset:
    """Opens a dataset directory, a ``manifest.json`` or one ``.mcap`` shard."""
    return Dataset(path)
