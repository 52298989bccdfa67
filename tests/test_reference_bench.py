"""``harness bench`` (benchmarks/bench_reference.py) at any batch size, Pinocchio really called."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("pinocchio")

from benchmarks import bench_reference  # noqa: E402


@pytest.mark.parametrize("batch", [1, 4])
def test_bench_times_every_algorithm_at_a_small_batch(batch):
    """A batch smaller than the sparse factorization's threshold (and a single state): every row
    has a Pinocchio time, the reference's times at B = 1 and B = batch, and their ratios."""
    rows = bench_reference.bench_robot("talos_reduced", batch, rounds=1)
    assert [r["algorithm"] for r in rows] == ["crba", "rnea", "forward_dynamics"]
    for r in rows:
        values = [r[k] for k in ("pinocchio_us", "reference_B1_us", "reference_B_us", "ratio_B1", "ratio_B")]
        assert np.all(np.isfinite(values)) and min(values) > 0, r
