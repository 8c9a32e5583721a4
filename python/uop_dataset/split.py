"""Deterministic train/validation(/test) splits by object id, identical to the Rust
``uop_dataset::split`` (``dataset/src/split.rs``): an object's side depends only on its id and the
seed, so growing a dataset moves nobody."""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass, field
from typing import Iterable, List, Sequence, Tuple

from ._files import read_json
from .errors import ManifestError

#: Name of the file ``uop dataset split`` writes.
SPLIT_FILE = "split.json"


def split_fraction(object_id: str, seed: int = 0) -> float:
    """Where ``object_id`` falls in [0, 1) for ``seed``: the first 8 bytes of
    SHA-256(seed as 8 little-endian bytes || id) as a big-endian integer, top 53 bits over 2^53."""
    if not 0 <= seed < 1 << 64:
        raise ValueError(f"seed {seed} is not a u64")
    d = hashlib.sha256(seed.to_bytes(8, "little") + object_id.encode("utf-8")).digest()
    # 53 bits are exact in a double, so this equals the Rust value bit for bit.
    return (int.from_bytes(d[:8], "big") >> 11) / float(1 << 53)


@dataclass
class Split:
    """Sorted object ids per side, with the configuration that made them."""

    train: List[str]
    validation: List[str]
    #: Objects of the held-out sources.
    test: List[str]
    train_ratio: float = 0.8
    seed: int = 0
    holdout_sources: List[str] = field(default_factory=list)

    def side(self, object_id: str) -> str:
        """``"train"``, ``"validation"``, ``"test"``, or ``""`` for an id not in the split."""
        for name in ("train", "validation", "test"):
            if object_id in getattr(self, name):
                return name
        return ""

    def to_json(self) -> dict:
        """The JSON document ``uop dataset split`` writes."""
        return {
            "config": {
                "train_ratio": self.train_ratio,
                "seed": self.seed,
                "holdout_sources": list(self.holdout_sources),
            },
            "train": list(self.train),
            "validation": list(self.validation),
            "test": list(self.test),
        }

    @classmethod
    def load(cls, path: "os.PathLike[str] | str") -> "Split":
        """Reads a ``split.json`` (or ``DIR/split.json``)."""
        p, doc = read_json(path, SPLIT_FILE)
        try:
            c = doc["config"]
            return cls(
                train=list(doc["train"]),
                validation=list(doc["validation"]),
                test=list(doc["test"]),
                train_ratio=float(c["train_ratio"]),
                seed=int(c["seed"]),
                holdout_sources=list(c["holdout_sources"]),
            )
        except (ValueError, KeyError, TypeError) as e:
            raise ManifestError(p, f"not a split file: {e!r}") from e


def make_split(
    objects: Iterable["Tuple[str, str] | str"],
    train_ratio: float = 0.8,
    seed: int = 0,
    holdout_sources: Sequence[str] = (),
) -> Split:
    """Splits object ids (or ``(id, source)`` pairs) as ``uop dataset split`` does: every object of
    a held-out source goes to ``test``; of the others, ``split_fraction(id, seed) < train_ratio``
    goes to ``train`` and the rest to ``validation``. Duplicates are listed once, ids sorted."""
    if not 0.0 <= train_ratio <= 1.0:
        raise ValueError(f"train ratio {train_ratio} is not within [0, 1]")
    held = set(holdout_sources)
    train, validation, test = set(), set(), set()
    for o in objects:
        oid, source = (o, "") if isinstance(o, str) else o
        if source in held:
            test.add(oid)
        elif split_fraction(oid, seed) < train_ratio:
            train.add(oid)
        else:
            validation.add(oid)
    # Python orders str by code point, which is the byte order of UTF-8, as Rust's String.
    return Split(sorted(train), sorted(validation), sorted(test), float(train_ratio), seed,
                 list(holdout_sources))
