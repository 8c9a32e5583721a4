"""The trainer's resampling and normalisation, in NumPy."""

from __future__ import annotations

import numpy as np
import pytest

import uop_dataset as ud
from uop_dataset.sampling import mix, normalisation


def test_resample_takes_distinct_points_or_all_of_them_plus_repeats():
    rng = np.random.default_rng(1)
    idx = ud.resample(100, 40, rng)
    assert len(idx) == 40 and len(set(idx.tolist())) == 40 and idx.max() < 100
    idx = ud.resample(30, 100, rng)
    assert len(idx) == 100 and set(idx[:30].tolist()) == set(range(30)) and idx.max() < 30
    assert np.array_equal(ud.resample(50, 50, np.random.default_rng(3)),
                          ud.resample(50, 50, np.random.default_rng(3)))
    with pytest.raises(ValueError):
        ud.resample(0, 10, rng)


def test_normalise_centres_and_fits_the_unit_sphere():
    rng = np.random.default_rng(2)
    pts = (rng.normal(size=(500, 3)) * [0.05, 0.02, 0.01] + [0.3, -0.1, 2.0]).astype(np.float32)
    out, c, s = ud.normalise(pts)
    assert out.dtype == np.float32
    assert np.allclose(out.mean(axis=0), 0, atol=1e-6)
    assert np.isclose(np.linalg.norm(out, axis=1).max(), 1.0, atol=1e-6)
    assert np.allclose(out / s + c, pts, atol=1e-6)
    single = np.array([[1.0, 2.0, 3.0]], np.float32)
    c, s = normalisation(single)
    assert s == 1.0 and np.array_equal(c, single[0])


def test_mix_is_a_64_bit_function_of_all_three_inputs():
    seeds = {mix(0, e, i) for e in range(4) for i in range(50)}
    assert len(seeds) == 200 and all(0 <= x < 1 << 64 for x in seeds)
    assert mix(5, 1, 2) == mix(5, 1, 2) != mix(5, 2, 1)
