"""The MuJoCo adapter against the reference (aligned mode): every quantity on seeded random states,
one robot per test case; plus the as-loaded mode and the errors MuJoCo's refusals become."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

pytest.importorskip("mujoco")

import reference as rd  # noqa: E402
from harness import engines  # noqa: E402
from harness.engines import EngineError  # noqa: E402
from models.catalog import get  # noqa: E402

from .helpers import assert_close  # noqa: E402

# anymal_c: a massless root link welded to its inertia link, and inertias MuJoCo refuses as written
ROBOTS = ["double_pendulum_continuous", "ur5", "panda", "solo12", "hyq_no_sensors", "talos_reduced", "anymal_c"]
N_STATES = 5
N_JACOBIAN_LINKS = 5
# Both sides are O(n) recursions in double precision over the same parameters, so they differ by
# rounding only: ≤ 1e-14 relative is what we see on these robots; 1e-12 leaves 100×.
TOL = 1e-12


def _load(name, path, floating_base, **kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", rd.URDFWarning)
        return engines.load(name, path, floating_base, **kwargs)


@pytest.fixture(scope="module", params=ROBOTS)
def pair(request):
    """``(mujoco, reference, states)`` for one robot; every robot here loads today (anymal_c and hyq
    through the inertia fusion), so a refusal fails the test rather than skipping it."""
    robot = get(request.param)
    mj = _load("mujoco", robot.path, robot.floating_base, robot=robot.name)
    ref = _load("reference", robot.path, robot.floating_base, robot=robot.name)
    rng = np.random.default_rng(20261213)
    states = [(rd.random_configuration(ref.model, rng), *rng.normal(size=(3, ref.nv))) for _ in range(N_STATES)]
    return mj, ref, states


# the robots whose inertias MuJoCo refuses as written, loaded through the inertia fusion
FUSED = {"anymal_c", "hyq_no_sensors"}


def test_the_inertia_fusion_is_what_loads_anymal_c_and_hyq(pair):
    """The fusion path is exercised where it must be and nowhere else: without it these robots would
    not load (the fixture fails then), and a robot that needs it newly is a change to look at."""
    mj, ref, _ = pair
    fused = any(note.startswith("MuJoCo refused the link inertias as written") for note in mj.notes)
    assert fused == (ref.robot in FUSED), mj.notes


def test_dynamics(pair):
    mj, ref, states = pair
    for k, (q, v, a, tau) in enumerate(states):
        at = f"{ref.robot} state {k}"
        M, b = ref.mass_matrix(q), ref.bias(q, v)
        assert_close(mj.mass_matrix(q), M, TOL, f"{at}: mass_matrix")
        assert_close(mj.bias(q, v), b, TOL, f"{at}: bias")
        assert_close(mj.gravity(q), ref.gravity(q), TOL, f"{at}: gravity")
        assert_close(mj.inverse_dynamics(q, v, a), ref.inverse_dynamics(q, v, a), TOL, f"{at}: inverse_dynamics")
        # q̈ = M⁻¹(τ − b) carries M's condition number (up to 3e-13 relative on Talos); the residual
        # M q̈ + b − τ does not, relative to the largest of its terms
        Ma = M @ mj.forward_dynamics(q, v, tau)
        scale = max(1.0, *(np.abs(x).max() for x in (Ma, b, tau)))
        assert_close(Ma + b, tau, TOL, f"{at}: forward_dynamics residual", scale=scale)


def test_kinematics(pair):
    mj, ref, states = pair
    links = ref.link_names
    jacobian_links = links[:: max(1, len(links) // N_JACOBIAN_LINKS)] + links[-1:]
    for k, (q, *_) in enumerate(states):
        at = f"{ref.robot} state {k}"
        poses, expected = mj.link_poses(q), ref.link_poses(q)
        assert sorted(poses) == sorted(expected), f"mismatch: {at}: link names"
        for link in links:
            assert_close(poses[link], expected[link], TOL, f"{at}: link_poses[{link}]")
        for link in jacobian_links:
            for frame in ("world", "local"):
                assert_close(mj.jacobian(q, link, frame), ref.jacobian(q, link, frame),
                             TOL, f"{at}: jacobian({link}, {frame})")


def test_energy_and_com(pair):
    mj, ref, states = pair
    for k, (q, v, *_) in enumerate(states):
        at = f"{ref.robot} state {k}"
        assert_close(mj.kinetic_energy(q, v), ref.kinetic_energy(q, v), TOL, f"{at}: kinetic_energy")
        assert_close(mj.potential_energy(q), ref.potential_energy(q), TOL, f"{at}: potential_energy")
        assert_close(mj.center_of_mass(q), ref.center_of_mass(q), TOL, f"{at}: center_of_mass")


def test_body_parameters(pair):
    mj, ref, _ = pair
    params, expected = mj.body_parameters(), ref.body_parameters()
    assert sorted(params) == sorted(expected), f"mismatch: {ref.robot}: body names"
    for body, p in expected.items():
        for key in ("mass", "com", "inertia"):
            assert_close(params[body][key], p[key], TOL, f"{ref.robot}: body_parameters[{body}][{key}]")


def test_as_loaded_panda_keeps_importer_defaults():
    robot = get("panda")
    mj = _load("mujoco", robot.path, robot.floating_base, mode="as_loaded")
    ref = _load("reference", robot.path, robot.floating_base)
    notes = " ".join(mj.notes)
    assert "fusestatic" in notes and "damping" in notes, notes
    q = rd.random_configuration(ref.model, np.random.default_rng(1))
    poses, expected = mj.link_poses(q), ref.link_poses(q)  # fused links too, by composition
    for link in ref.link_names:
        assert_close(poses[link], expected[link], TOL, f"as_loaded panda: link_poses[{link}]")
    assert_close(mj.mass_matrix(q), ref.mass_matrix(q), TOL, "as_loaded panda: mass_matrix")  # no armature


INERTIAL = '<inertial><mass value="{m}"/><inertia ixx="{i}" iyy="{i}" izz="{z}" ixy="0" ixz="0" iyz="0"/></inertial>'
GOOD = INERTIAL.format(m=1, i=1, z=1)
# HyQ's placeholder: PSD but singular (eigenvalues 3e-6, 0, 0), which MuJoCo refuses
SINGULAR = ('<inertial><mass value="1e-6"/><inertia ixx="1e-6" ixy="1e-6" ixz="1e-6" iyy="1e-6" iyz="1e-6" '
            'izz="1e-6"/></inertial>')


def _two_link_urdf(directory, link_a, link_b="", fixed_b=False):
    """base --(hinge)--> a --(hinge, or fixed)--> b."""
    path = directory / "two_link.urdf"
    path.write_text(f"""<robot name="two_link">
  <link name="base">{GOOD}</link><link name="a">{link_a}</link><link name="b">{link_b}</link>
  <joint name="j1" type="continuous"><parent link="base"/><child link="a"/><axis xyz="0 0 1"/></joint>
  <joint name="j2" type="{'fixed' if fixed_b else 'continuous'}"><parent link="a"/><child link="b"/>
    <origin xyz="1 0 0"/><axis xyz="0 1 0"/></joint>
</robot>""")
    return path


@pytest.mark.parametrize("link_a, reason", [
    ("", "mass and inertia of moving bodies must be larger than mjMINVAL"),  # a massless moving link
    (INERTIAL.format(m=1, i=1, z=3), "inertia must satisfy A + B >= C"),  # no rigid body has it
])
def test_refused_urdf_raises_engine_error_with_mujocos_reason(tmp_path, link_a, reason):
    path = _two_link_urdf(tmp_path, link_a, GOOD)
    with pytest.raises(EngineError, match="cannot load") as info:
        _load("mujoco", path, False)
    assert info.value.engine == "mujoco" and info.value.robot == "two_link" and reason in info.value.reason


def test_singular_link_inertia_welded_to_a_body_is_summed_with_a_note(tmp_path):
    path = _two_link_urdf(tmp_path, GOOD, SINGULAR, fixed_b=True)
    mj, ref = _load("mujoco", path, False), _load("reference", path, False)
    assert any("positive eigenvalues" in note for note in mj.notes), mj.notes
    q = np.array([0.3])
    assert_close(mj.mass_matrix(q), ref.mass_matrix(q), TOL, "fused two_link: mass_matrix")


def test_broken_urdf_raises_naming_the_file(tmp_path):
    path = tmp_path / "broken.urdf"
    path.write_text("<robot name='broken'><link name='a'></robot>")
    with pytest.raises((EngineError, rd.URDFError), match="broken"):
        _load("mujoco", path, False)
