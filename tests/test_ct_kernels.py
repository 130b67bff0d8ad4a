"""CT's kernels compiled ahead of time (scripts/build_kernels.py) give the JIT's bits, and load only when they match."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

import tracker.ct as ct
from tracker import ct_kernels
from tracker.ct import CompressiveTracker, CTParams, disk_offsets
from tracker.types import BoxXYWH

pytestmark = pytest.mark.slow  # compiles the kernels (~15-30 s)

ROOT = Path(__file__).resolve().parents[1]
NAMES = ("_features", "_features_grid", "_log_likelihoods", "_neg_gaps", "_add_soft", "_sum_ratios")


@pytest.fixture(scope="module")
def both(tmp_path_factory):
    """(ahead-of-time kernels built into a temp folder, numba's JIT of the same functions), as ct's names."""
    import numba

    sys.path.insert(0, str(ROOT / "scripts"))
    try:
        from build_kernels import build
    finally:
        sys.path.remove(str(ROOT / "scripts"))
    path = build(tmp_path_factory.mktemp("aot"))
    assert path.name.startswith(f"_ct_aot_{ct._kernel_digest()}.")
    spec = importlib.util.spec_from_file_location(path.name.split(".")[0], path)
    assert spec is not None and spec.loader is not None
    aot = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(aot)
    assert "numba" not in repr(type(aot.features))  # a plain extension function, no dispatcher
    jit = numba.njit(cache=True, nogil=True)
    kernels = list(ct_kernels.SIGNATURES)
    return ({n: getattr(aot, k) for n, k in zip(NAMES, kernels, strict=True)},
            {n: jit(getattr(ct_kernels, k)) for n, k in zip(NAMES, kernels, strict=True)})


def _run(monkeypatch, kernels, grey_frames, box):
    for name, fn in kernels.items():
        monkeypatch.setattr(ct, name, fn)
    core = CompressiveTracker(CTParams(), seed=4)
    core.init(grey_frames[0], box)
    out = []
    for grey in grey_frames[1:]:
        xy = np.array([int(box.x), int(box.y)]) + disk_offsets(25.0)
        f = core.features_at(grey, xy)  # the grid kernel (a full disk)
        g = core.features_at(grey, xy[::7])  # the gather kernel (a sparse set)
        out.append((f, g, core.scores_of(f), core.scores_of(g)))
        core.update(grey, box)
    return out, (core.mu_pos, core.sigma_pos, core.mu_neg, core.sigma_neg)


def test_ahead_of_time_kernels_give_the_jits_bits(both, monkeypatch):
    aot, jit = both
    rng = np.random.default_rng(11)
    base = rng.integers(0, 256, (240, 320), dtype=np.uint8)
    frames = [np.roll(base, (k, 2 * k), axis=(0, 1)) for k in range(6)]
    box = BoxXYWH(120.0, 90.0, 48.0, 40.0)
    got_aot, model_aot = _run(monkeypatch, aot, frames, box)
    got_jit, model_jit = _run(monkeypatch, jit, frames, box)
    for a, j in zip(got_aot, got_jit, strict=True):
        for x, y in zip(a, j, strict=True):
            np.testing.assert_array_equal(x, y)
    for x, y in zip(model_aot, model_jit, strict=True):
        np.testing.assert_array_equal(x, y)
    assert np.ptp(got_aot[-1][2]) > 0  # the scores vary: the comparison compared something


def test_kernels_of_another_digest_are_not_loaded(monkeypatch):
    before = ct._kernel_digest()
    monkeypatch.setattr(ct_kernels, "SOFT_GAP", 41.0)
    soft_gap = ct._kernel_digest()  # a constant a kernel reads
    int32_idx = {**ct_kernels.SIGNATURES, "neg_gaps": "f8[::1](f8[::1], i4[::1], f8)"}
    monkeypatch.setattr(ct_kernels, "SIGNATURES", int32_idx)
    signature = ct._kernel_digest()
    monkeypatch.undo()
    assert len({before, soft_gap, signature}) == 3 and ct._kernel_digest() == before
    monkeypatch.setattr(ct, "_kernel_digest", lambda: "0" * 16)  # no module of that name: the JIT
    aot, kernels = ct._load_kernels()
    assert aot is None and all(hasattr(k, "py_func") for k in kernels)  # numba's dispatchers
