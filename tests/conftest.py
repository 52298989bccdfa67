"""Shared fixtures: robots from the catalog, synthetic URDFs, seeded generators."""

from __future__ import annotations

import numpy as np
import pytest

import reference as rd
from models import synthetic


@pytest.fixture
def rng():
    return np.random.default_rng(20261213)


@pytest.fixture(scope="session")
def synth_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("synthetic")


def catalog_model(name):
    from models.catalog import get

    robot = get(name)
    return rd.load_urdf(robot.path, floating_base=robot.floating_base)


def random_tree_model(seed, directory, floating_base=None, n_links=9):
    rng = np.random.default_rng(seed)
    path = synthetic.write(synthetic.random_tree_urdf(rng, n_links), directory / f"tree{seed}.urdf")
    return rd.load_urdf(path, floating_base=bool(seed % 2) if floating_base is None else floating_base)
