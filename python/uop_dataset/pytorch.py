"""A PyTorch ``Dataset`` over the partial views of a UOP-Sim dataset, giving what UOP-Net training
needs: points resampled to a fixed count and normalised (centred on the centroid, unit sphere),
per-point stable labels and instance ids. Importing this module imports ``torch``; the rest of the
package does not need it.

The samples are those of the trainer without synthesised views and without augmentation: every
stored view that holds points, one sample each; a view with fewer than ``min_points`` points falls
back to the object's whole surface cloud, as the trainer does.
"""

from __future__ import annotations

import os
from typing import Dict, List, Optional, Sequence, Union

import numpy as np
import torch
from torch.utils.data import Dataset as _TorchDataset

from .dataset import Dataset
from .sampling import mix, normalise, resample

#: The trainer's ``MIN_VIEW_POINTS``.
MIN_VIEW_POINTS = 32


class PartialViewDataset(_TorchDataset):
    """One sample per stored partial view of the chosen objects.

    ``source`` is a dataset directory, manifest or shard (or an open :class:`Dataset`);
    ``split`` is ``"train"``, ``"validation"``, ``"test"`` (of :meth:`Dataset.split`:
    ``split.json`` when present, else the 8:2 split) or ``None`` for every object, or an explicit
    list of ids. Each item is a dict of tensors: ``points`` (n, 3) float32 normalised, ``stable``
    (n,) int64 (1 on a stable plane's support region), ``instance`` (n,) int64 (-1 none),
    ``centroid`` (3,) and ``scale`` () float32 (the original points are
    ``points / scale + centroid``), and ``object_id`` / ``view_index``.

    Resampling is seeded by (``seed``, epoch, item index): the same item gives the same points
    until :meth:`set_epoch` changes the epoch. The data is loaded once, in memory.
    """

    def __init__(
        self,
        source: Union[str, "os.PathLike[str]", Dataset],
        split: Union[str, Sequence[str], None] = "train",
        points: int = 2048,
        seed: int = 0,
        min_points: int = MIN_VIEW_POINTS,
    ):
        ds = source if isinstance(source, Dataset) else Dataset(source)
        if isinstance(split, str):
            if split not in ("train", "validation", "test"):
                raise ValueError(f"split {split!r}: expected train, validation or test")
            wanted: Optional[set] = set(getattr(ds.split(), split))
        else:
            wanted = None if split is None else set(split)
        if points <= 0:
            raise ValueError("points must be positive")
        self.points = points
        self.seed = seed
        self.epoch = 0
        self._clouds: List[tuple] = []  # (object_id, view_index, points, stable, instance)
        for obj in ds:
            if wanted is not None and obj.object_id not in wanted:
                continue
            for v in obj.views:
                if len(v) == 0:
                    continue
                c = v if len(v) >= min_points else obj.surface
                self._clouds.append((obj.object_id, v.view_index, c.points, c.stable,
                                     c.instance))

    def set_epoch(self, epoch: int) -> None:
        """Draws fresh resamplings for every item (call once per epoch)."""
        self.epoch = epoch

    def __len__(self) -> int:
        return len(self._clouds)

    def __getitem__(self, i: int) -> Dict[str, object]:
        if not 0 <= i < len(self._clouds):
            raise IndexError(i)
        oid, view, pts, stable, instance = self._clouds[i]
        rng = np.random.default_rng(mix(self.seed, self.epoch, i))
        idx = resample(len(pts), self.points, rng)
        p, c, s = normalise(pts[idx])
        return {
            "points": torch.from_numpy(np.ascontiguousarray(p)),
            "stable": torch.from_numpy(stable[idx].astype(np.int64)),
            "instance": torch.from_numpy(instance[idx].astype(np.int64)),
            "centroid": torch.from_numpy(c),
            "scale": torch.tensor(float(s), dtype=torch.float32),
            "object_id": oid,
            "view_index": view,
        }
