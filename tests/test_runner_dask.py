"""``--executor dask``: the accuracy tasks on a Dask cluster (a ``distributed.LocalCluster`` here),
each in a subprocess on the worker, with the same results, failures, timeouts and cache as locally."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from harness.runner import RunConfig, run_tasks
from models import synthetic

from .fault_engines import PLUGINS

distributed = pytest.importorskip("distributed")


@pytest.fixture(scope="module")
def cluster():
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False, dashboard_address=None) as c:
        yield c


@pytest.fixture
def tree(tmp_path):
    path = synthetic.write(synthetic.random_tree_urdf(np.random.default_rng(5), 4, p_massless=0.0), tmp_path / "t.urdf")
    return SimpleNamespace(name="tree", path=Path(path), floating_base=False, source="test")


def config(tmp_path, tree, engines, cache, **kw):
    return RunConfig(robots=[tree], engines=engines, modes=["aligned"], samples=3, timing=False,
                     cache_dir=tmp_path / cache, **kw)


def test_cluster_results_equal_local_ones_and_are_cached_for_resume(tmp_path, tree, cluster):
    local = run_tasks(config(tmp_path, tree, ["reference", "pinocchio"], "local"))
    remote_cfg = config(tmp_path, tree, ["reference", "pinocchio"], "dask", executor="dask", scheduler=cluster)
    remote = run_tasks(remote_cfg)
    for a, b in zip(local, remote):
        assert b.failure is None and not b.cached
        assert a.arrays.keys() == b.arrays.keys() and all(np.array_equal(a.arrays[k], b.arrays[k]) for k in a.arrays)
    again = run_tasks(remote_cfg)
    assert all(r.cached for r in again)  # resumed from the results the cluster sent back


def test_a_crash_or_a_hang_on_the_cluster_costs_only_its_row(tmp_path, tree, cluster, monkeypatch):
    monkeypatch.setenv("RBD_HARNESS_ENGINES", PLUGINS)  # the in-process worker's subprocesses inherit it
    results = run_tasks(config(tmp_path, tree, ["crashing", "hanging", "reference"], "c", executor="dask",
                               scheduler=cluster, timeout=5))
    by = {r.engine: r for r in results}
    assert by["crashing"].failure.startswith("the worker process crashed (killed by signal 6)")
    assert by["hanging"].failure == "timed out after 5 s (the engine hung or is too slow)"
    assert by["reference"].failure is None
