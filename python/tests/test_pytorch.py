"""The PyTorch Dataset (skipped where torch is not installed)."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch", reason="torch not installed (optional)")

import uop_dataset as ud  # noqa: E402
from uop_dataset.pytorch import PartialViewDataset  # noqa: E402


def test_items_are_resampled_normalised_views_with_their_labels(farm_dir):
    ds = ud.Dataset(farm_dir)
    train = set(ds.split().train)
    views = {(o.object_id, v.view_index): v for o in ds if o.object_id in train
             for v in o.views if len(v)}
    data = PartialViewDataset(farm_dir, split="train", points=512, seed=3)
    assert len(data) == len(views) > 0
    for i in range(len(data)):
        item = data[i]
        assert item["points"].shape == (512, 3) and item["points"].dtype == torch.float32
        assert item["stable"].shape == item["instance"].shape == (512,)
        assert item["stable"].dtype == item["instance"].dtype == torch.int64
        p = item["points"].numpy()
        assert np.isclose(np.linalg.norm(p, axis=1).max(), 1.0, atol=1e-5)
        v = views[(item["object_id"], item["view_index"])]
        # Every sample point is a point of the view, carrying that point's labels.
        back = p / item["scale"].item() + item["centroid"].numpy()
        d = np.linalg.norm(back[:, None, :] - v.points[None], axis=-1)
        j = d.argmin(axis=1)
        assert d[np.arange(512), j].max() < 1e-6
        assert np.array_equal(item["instance"].numpy(), v.instance[j])
        assert np.array_equal(item["stable"].numpy(), v.stable[j].astype(np.int64))


def test_seeded_per_epoch_and_batched_by_a_dataloader(farm_dir):
    a = PartialViewDataset(farm_dir, split=None, points=256, seed=1)
    b = PartialViewDataset(farm_dir, split=None, points=256, seed=1)
    assert torch.equal(a[0]["points"], b[0]["points"])
    b.set_epoch(1)
    assert not torch.equal(a[0]["points"], b[0]["points"])
    batch = next(iter(torch.utils.data.DataLoader(a, batch_size=4)))
    assert batch["points"].shape == (4, 256, 3) and len(batch["object_id"]) == 4
    with pytest.raises(ValueError):
        PartialViewDataset(farm_dir, split="bogus")
