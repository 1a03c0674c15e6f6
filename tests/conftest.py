"""Shared fixtures: float64 everywhere, deterministic seeds, small generated shapes, and the
location of the third-party data (tests that need it skip when it is absent)."""

from __future__ import annotations

import functools
import os
from pathlib import Path

import jax
import numpy as np
import pytest

import jaxskel  # noqa: F401  (enables float64 before any test builds arrays)

SHARED = Path(os.environ.get("JAXSKEL_SHARED", Path(__file__).resolve().parents[2] / "shared"))
DATA = SHARED / "data"


def data_file(rel: str) -> Path:
    """Path of a shared data file, or skip the test when the shared data is absent."""
    path = DATA / rel
    if not path.is_file():
        pytest.skip(f"shared data not available: {rel}")
    return path


@functools.cache
def figure(name: str, resolution: int | None = None):
    from jaxskel import shapes

    builder = {"torus": shapes.torus, "cylinder": shapes.cylinder, "y_shape": shapes.y_shape,
               "double_torus": shapes.double_torus, "cross": shapes.cross,
               "quadruped": shapes.quadruped, "hand": shapes.hand}[name]
    return builder() if resolution is None else builder(resolution=resolution)


@functools.cache
def skeleton_of(name: str, resolution: int | None = None):
    f = figure(name, resolution)
    return jaxskel.skeletonize((f.vertices, f.faces))


@pytest.fixture
def rng():
    return np.random.default_rng(0)


@pytest.fixture(autouse=True, scope="module")
def _release_compiled_kernels():
    """Drop JAX's in-memory compiled kernels after each test module. One process runs the whole
    suite, and every executable XLA's CPU backend keeps holds its own memory mappings; the
    suite's thousands of kernels otherwise accumulate to the end of the run."""
    yield
    jax.clear_caches()
