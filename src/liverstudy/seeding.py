"""Deterministic random streams: one seed in the config, independent streams per purpose."""
from __future__ import annotations

import zlib

import numpy as np


def rng(seed: int, *purpose: str | int) -> np.random.Generator:
    """A Generator determined by ``seed`` and a purpose label (e.g. ``rng(1, 'terminals', 'supply')``).

    Different purposes give statistically independent streams, so adding a new
    random draw in one place never changes the numbers drawn elsewhere.
    """
    words = [zlib.crc32(str(p).encode()) for p in purpose]
    return np.random.default_rng(np.random.SeedSequence([int(seed), *words]))


def stream_seed(seed: int, *purpose: str | int) -> int:
    """An integer seed (< 2^31) drawn from ``rng(seed, *purpose)``, for compiled kernels that seed themselves."""
    return int(rng(seed, *purpose).integers(2**31 - 1))
