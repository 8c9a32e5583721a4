"""The trainer's input pipeline in NumPy (``trainer/src/data``): resampling a cloud to a fixed
point count and centring/scaling it to the unit sphere. No PyTorch needed.

Resampling follows ``trainer/src/infer/mod.rs::resample``: a random permutation of the points,
cut to the wanted count, or, for a cloud that is too small, every point once plus uniformly drawn
repeats. The random stream is NumPy's (PCG64), not Rust's ChaCha8, so the chosen indices differ
from the trainer's for the same seed while following the same rule; per-sample seeds are derived
with the trainer's SplitMix64 mix of (seed, epoch, index).
"""

from __future__ import annotations

from typing import Tuple

import numpy as np

_M64 = (1 << 64) - 1


def mix(a: int, b: int, c: int) -> int:
    """The trainer's SplitMix64 finaliser of three integers (``trainer/src/data/loader.rs``):
    independent seeds from (seed, epoch, item)."""
    z = (a * 0x9E3779B97F4A7C15 + b * 0xBF58476D1CE4E5B9 + c * 0x94D049BB133111EB) & _M64
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & _M64
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & _M64
    return z ^ (z >> 31)


def resample(have: int, want: int, rng: np.random.Generator) -> np.ndarray:
    """Indices of ``want`` points out of ``have``: distinct when ``have >= want``, otherwise every
    point once (shuffled) followed by ``want - have`` uniform repeats."""
    if have <= 0:
        raise ValueError("cannot resample an empty cloud")
    order = rng.permutation(have)
    if have >= want:
        return order[:want]
    return np.concatenate([order, rng.integers(0, have, size=want - have)])


def normalisation(points: np.ndarray) -> Tuple[np.ndarray, np.float32]:
    """Centroid (float32, (3,)) and scale (float32) of ``trainer/src/data/normalise.rs``: the mean
    and the farthest distance from it are taken in float64; the scale maps that distance to 1
    (1 for a single point)."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(p) == 0:
        return np.zeros(3, np.float32), np.float32(1.0)
    c = p.mean(axis=0)
    r = float(np.sqrt(((p - c) ** 2).sum(axis=1)).max())
    return c.astype(np.float32), np.float32(1.0 / r if r > 0.0 else 1.0)


def normalise(points: np.ndarray) -> Tuple[np.ndarray, np.ndarray, np.float32]:
    """Points centred on their centroid and scaled into the unit sphere, as the network sees
    them, computed in float32 like the trainer. Returns ``(points, centroid, scale)``; the original
    is ``points / scale + centroid``."""
    p = np.asarray(points, dtype=np.float32).reshape(-1, 3)
    c, s = normalisation(p)
    return (p - c) * s, c, s
