"""No shared physics between the reference and the adapters (issue 14): gravity, frames and inertias
reach each engine from the URDF or from ``harness.engines.base.GRAVITY``, never from the reference's
computed model, so a mistake in the reference makes every engine disagree with it."""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest

import reference as rd
import reference.model
from harness import engines, urdf_prep
from models.catalog import get

ENGINES = [e for e, v in engines.available().items() if v and e != "reference"]
# solo12 floats (gravity acts on the base's coordinates too); panda is a fixed-base arm
ROBOTS = ("solo12", "panda")


def load(engine, robot):
    r = get(robot)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return engines.load(engine, r.path, r.floating_base, robot=robot)


def state(eng, seed=3):
    return rd.random_configuration(eng.model, np.random.default_rng(seed))


def test_every_engine_is_installed():
    """The checks below run on every engine of the harness; none may drop out unnoticed."""
    assert set(ENGINES) == set(engines.ENGINES) - {"reference"}


@pytest.mark.parametrize("robot", ROBOTS)
@pytest.mark.parametrize("engine", ENGINES)
def test_a_flipped_reference_gravity_makes_every_engine_disagree(engine, robot, monkeypatch):
    """With the reference's gravity flipped (+9.81, which only the reference's model reads), its
    gravity vector is the negative of the true one; every engine, built afterwards, keeps the true one."""
    q = state(load("reference", robot))
    true = load("reference", robot).gravity(q)
    monkeypatch.setattr(reference.model, "GRAVITY", -reference.model.GRAVITY)
    flipped = load("reference", robot).gravity(q)
    np.testing.assert_allclose(flipped, -true, rtol=1e-12, atol=1e-12)  # the mutation took
    eng = load(engine, robot)
    scale = np.abs(true).max()
    assert np.abs(eng.gravity(q) - flipped).max() > 0.5 * scale  # disagrees with the flipped reference
    np.testing.assert_allclose(eng.gravity(q), true, atol=1e-6 * scale)  # and holds the URDF's gravity


# solo12 floats; hyq_no_sensors' inertias are fused in MuJoCo's aligned mode (its 1e-6 placeholders);
# a1's root link is massless, so PyBullet's aligned mode moves the base body's inertia onto it
@pytest.mark.parametrize("robot", ("solo12", "hyq_no_sensors", "a1"))
@pytest.mark.parametrize("engine", ENGINES)
def test_an_adapter_reads_inertias_from_the_urdf_not_the_reference(engine, robot, monkeypatch, tmp_path):
    """An adapter built while the reference's model has its base body's inertia scaled ×1.01 returns
    the same mass matrix as one built from the plain URDF, while the reference's changes. Each build
    gets its own cache of prepared URDFs, so that a copy written from the plain model cannot serve."""
    monkeypatch.setattr(urdf_prep, "CACHE", tmp_path / "plain")
    q = state(load("reference", robot))
    plain, plain_reference = load(engine, robot).mass_matrix(q), load("reference", robot).mass_matrix(q)
    load_urdf = rd.load_urdf

    def scaled(path, floating_base=False):
        model = load_urdf(path, floating_base)
        factor = np.ones(model.n_bodies)
        factor[0] = 1.01
        return dataclasses.replace(model, body_inertia=model.body_inertia * factor[:, None, None])

    monkeypatch.setattr(rd, "load_urdf", scaled)
    monkeypatch.setattr(urdf_prep, "CACHE", tmp_path / "mutated")
    mutated = load("reference", robot).mass_matrix(q)
    assert np.abs(mutated - plain_reference).max() > 1e-3 * np.abs(plain_reference).max()  # the mutation took
    np.testing.assert_allclose(load(engine, robot).mass_matrix(q), plain, rtol=0, atol=1e-12 * np.abs(plain).max())
