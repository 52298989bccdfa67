"""The helpers every adapter shares (harness/engines/base.py) and the one fusion of rigid parts
(reference.spatial.fused_inertia) they use."""

from __future__ import annotations

import os
import warnings

import numpy as np
import pytest

import reference as rd
from harness.engines.base import native_output, one_line, urdf_rigid_bodies
from models.catalog import get
from reference.spatial import fused_inertia


def test_native_output_collects_what_native_code_writes():
    """Writes to file descriptors 1 and 2 (as C code makes them) land in ``lines``, colour codes and
    extra spaces removed, and nowhere else."""
    lines: list[str] = []
    with native_output(lines):
        os.write(1, b"\x1b[31mfrom   C\x1b[0m\n")
        os.write(2, b"to stderr\n")
    assert lines == ["from C", "to stderr"]


def test_one_line_joins_a_multiline_message():
    assert one_line(ValueError("parse error\n  at line 3\n")) == "parse error at line 3"


def test_fused_inertia_of_two_point_masses():
    """1 kg at x = ±1 (one part turned 90° about z, which must not matter for a point): m = 2, c = 0,
    I = diag(0, 2, 2) (Σ m r⊥²)."""
    turn = np.array([[0.0, -1.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0, 0, 0, 1.0]])
    left = np.eye(4)
    left[0, 3] = -1.0
    parts = [(left, 1.0, np.zeros(3), np.zeros((3, 3))), (turn, 1.0, np.array([0.0, -1.0, 0.0]), np.zeros((3, 3)))]
    mass, com, inertia = fused_inertia(parts)
    assert mass == 2.0
    np.testing.assert_allclose(com, 0.0, atol=1e-15)
    np.testing.assert_allclose(inertia, np.diag([0.0, 2.0, 2.0]), atol=1e-15)


@pytest.mark.parametrize("robot", ["panda", "solo12", "anymal_c", "talos_full_v2"])
def test_urdf_rigid_bodies_agree_with_the_reference_reader(robot):
    """Two readers of the same URDF (the adapters' and the reference's) give the same welded groups,
    fixed transforms and fused body inertias, to rounding."""
    r = get(robot)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", rd.URDFWarning)
        model = rd.load_urdf(r.path, floating_base=True)
    frames = urdf_rigid_bodies(r.path, model.root_link)
    assert set(frames) == set(model.links)
    for link, (body, T_body_link) in model.links.items():
        assert frames[link][0] == model.body_names[body], link
        np.testing.assert_allclose(frames[link][1], T_body_link, atol=1e-12, err_msg=link)
    for i, head in enumerate(model.body_names):
        mass, com, inertia = fused_inertia([(T, *part) for h, T, part in frames.values() if h == head])
        assert mass == pytest.approx(model.body_mass[i], rel=1e-12)
        np.testing.assert_allclose(com, model.body_com[i], atol=1e-12)
        np.testing.assert_allclose(inertia, model.body_inertia_com[i], atol=1e-12 * max(1.0, mass))
