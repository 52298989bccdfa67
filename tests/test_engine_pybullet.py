"""The PyBullet adapter against the reference, one quantity at a time, in the project's convention.

Errors are max-abs, relative to ``max(1, max |reference|)``. Two comparisons per robot: with the URDF's
parameters (aligned mode: what the report shows) and with the reference rebuilt on PyBullet's own
imported body parameters, which separates the importer's changes from the algorithms.
"""

from __future__ import annotations

import dataclasses
from functools import lru_cache

import numpy as np
import pytest

pytest.importorskip("pybullet")

import reference as rd  # noqa: E402
from harness import engines  # noqa: E402
from harness.engines import EngineError, Unsupported  # noqa: E402
from models.catalog import get  # noqa: E402
from reference.spatial import spatial_inertia  # noqa: E402

from .helpers import assert_close  # noqa: E402

ROBOTS = ["double_pendulum_continuous", "ur5", "panda", "solo12", "hyq_no_sensors", "talos_reduced"]
N_STATES = 5

# Kinematics (link poses, Jacobians, centre of mass) only round doubles along chains of ≤ 20 joints
# once the adapter composes link frames itself (measured ≤ 6e-15; getLinkState's own float32 link
# frames would be off by ~1e-7).
KINEMATICS_TOL = 1e-13
# PyBullet's importer diagonalizes each full inertia tensor by Jacobi rotations that stop once the
# off-diagonal terms are below 1e-6 × trace, dropping the rest: panda_link1 keeps 4e-9 × trace, M is
# off by 1.1e-10 (measured; 1e-11 on talos), forward dynamics by 7e-11 after dividing by M.
DYNAMICS_TOL = 1e-9
# ... and that Jacobi stopping rule bounds each body's inertia error by 1e-6 × its trace; masses and
# centres of mass are read in double (measured ≤ 3e-17).
JACOBI_TOL = 1e-6
PARAMETER_TOL = 1e-12
# PyBullet zeroes an inertia that breaks the triangle inequality. hyq states a singular 1e-6 kg·m²
# tensor (eigenvalues 0, 0, 3e-6) for base_link and the feet: their bodies lose entries of 1e-6, M, b, τ
# differ by 9e-8 and forward dynamics, through M's condition number (6e3), by 5e-5 (measured).
ZEROED = {"hyq_no_sensors": {"links": ["base_link", "lf_foot", "rf_foot", "lh_foot", "rh_foot"],
                             "inertia": 1.1e-6, "dynamics": 3e-7, "forward_dynamics": 2e-4}}
# On PyBullet's own parameters only the algorithms' rounding differs (measured ≤ 2.4e-15; forward
# dynamics 4e-13 after M's condition number, up to 8e4 on talos).
ALGORITHM_TOL = {"dynamics": 1e-13, "forward_dynamics": 1e-11}


@lru_cache(maxsize=None)
def engines_for(name: str):
    r = get(name)
    return engines.load("pybullet", r.path, r.floating_base), engines.load("reference", r.path, r.floating_base)


@lru_cache(maxsize=None)
def reference_on_imported_parameters(name: str):
    """The reference engine with PyBullet's imported body parameters instead of the URDF's."""
    pb, _ = engines_for(name)
    ref = engines.load("reference", get(name).path, get(name).floating_base)
    params = pb.body_parameters()
    inertia = np.array([spatial_inertia(params[b]["mass"], params[b]["com"], params[b]["inertia"])
                        for b in ref.model.body_names])
    ref.model = dataclasses.replace(ref.model, body_inertia=inertia)
    return ref


def states(model):
    rng = np.random.default_rng(0)
    for _ in range(N_STATES):
        yield (rd.random_configuration(model, rng), rd.random_velocity(model, rng),
               rd.random_velocity(model, rng), rd.random_velocity(model, rng))


DYNAMICS = {
    "mass_matrix": lambda e, q, v, a, tau: e.mass_matrix(q),
    "bias": lambda e, q, v, a, tau: e.bias(q, v),
    "gravity": lambda e, q, v, a, tau: e.gravity(q),
    "inverse_dynamics": lambda e, q, v, a, tau: e.inverse_dynamics(q, v, a),
    "forward_dynamics": lambda e, q, v, a, tau: e.forward_dynamics(q, v, tau),
}


def kind(quantity):
    """Forward dynamics divides by M, so it has its own tolerance."""
    return "forward_dynamics" if quantity == "forward_dynamics" else "dynamics"


@pytest.mark.parametrize("name", ROBOTS)
def test_dynamics_match_reference(name):
    pb, ref = engines_for(name)
    for i, state in enumerate(states(ref.model)):
        for quantity, fn in DYNAMICS.items():
            tol = ZEROED.get(name, {}).get(kind(quantity), DYNAMICS_TOL)
            assert_close(fn(pb, *state), fn(ref, *state), tol, f"{name} {quantity} state {i}")


@pytest.mark.parametrize("name", ROBOTS)
def test_dynamics_match_reference_on_imported_parameters(name):
    pb, _ = engines_for(name)
    ref = reference_on_imported_parameters(name)
    for i, state in enumerate(states(ref.model)):
        for quantity, fn in DYNAMICS.items():
            assert_close(fn(pb, *state), fn(ref, *state), ALGORITHM_TOL[kind(quantity)], f"{name} {quantity} state {i}")


@pytest.mark.parametrize("name", ROBOTS)
def test_kinematics_match_reference(name):
    pb, ref = engines_for(name)
    for i, (q, *_) in enumerate(states(ref.model)):
        poses, expected = pb.link_poses(q), ref.link_poses(q)
        assert poses.keys() == expected.keys()
        for link in expected:
            assert_close(poses[link], expected[link], KINEMATICS_TOL, f"{name} pose of {link} state {i}")
            for frame in ("world", "local"):
                assert_close(pb.jacobian(q, link, frame), ref.jacobian(q, link, frame), KINEMATICS_TOL,
                             f"{name} {frame} Jacobian of {link} state {i}")
        assert_close(pb.center_of_mass(q), ref.center_of_mass(q), KINEMATICS_TOL, f"{name} com state {i}")


@pytest.mark.parametrize("name", ROBOTS)
def test_body_parameters_match_urdf(name):
    """PyBullet's imported bodies are the URDF's, up to its diagonalization and the inertias it zeroed."""
    pb, ref = engines_for(name)
    zeroed = ZEROED.get(name, {}).get("links", [])
    for link in zeroed:
        assert any(link in note for note in pb.notes), f"{name}: {link}'s zeroed inertia is not in the notes"
    zeroed_bodies = {ref.model.body_names[ref.model.links[link][0]] for link in zeroed}
    imported, expected = pb.body_parameters(), ref.body_parameters()
    assert imported.keys() == expected.keys()
    for body, e in expected.items():
        got = imported[body]
        assert_close(got["mass"], e["mass"], PARAMETER_TOL, f"{name} mass of {body}")
        assert_close(got["com"], e["com"], PARAMETER_TOL, f"{name} com of {body}")
        tol = ZEROED[name]["inertia"] if body in zeroed_bodies else JACOBI_TOL * np.trace(e["inertia"])
        np.testing.assert_allclose(got["inertia"], e["inertia"], rtol=0, atol=tol, err_msg=f"{name} inertia of {body}")


def test_getlinkstate_link_frame_is_float32():
    """Why link_poses composes frames itself: getLinkState's URDF link frame is rounded to float32."""
    import pybullet as p

    pb, ref = engines_for("panda")
    q = rd.neutral_configuration(ref.model)
    pb.link_poses(q)  # sets the state
    state = p.getLinkState(pb.body, pb.link_index["panda_link1"], computeForwardKinematics=1,
                           physicsClientId=pb.client)
    z = ref.link_poses(q)["panda_link1"][2, 3]  # 0.333 in the URDF
    assert state[4][2] == float(np.float32(z)) != z  # off by 4e-9
    assert abs(pb.link_poses(q)["panda_link1"][2, 3] - z) < 1e-15


def test_energies_are_unsupported():
    pb, ref = engines_for("double_pendulum_continuous")
    q = rd.neutral_configuration(ref.model)
    with pytest.raises(Unsupported):
        pb.kinetic_energy(q, np.zeros(pb.nv))
    with pytest.raises(Unsupported):
        pb.potential_energy(q)


def test_as_loaded_panda_uses_collision_inertias():
    r = get("panda")
    pb = engines.load("pybullet", r.path, r.floating_base, mode="as_loaded")
    _, ref = engines_for("panda")
    q = rd.neutral_configuration(ref.model)
    M = pb.mass_matrix(q)
    assert M.shape == (pb.nv, pb.nv) and np.allclose(M, M.T)
    assert np.abs(M - ref.mass_matrix(q)).max() > 1e-3  # bounding-box inertias, not the URDF's
    assert pb.notes


def test_as_loaded_visual_meshes_do_not_enter_the_dynamics():
    """As loaded, the adapter skips the visual meshes (``URDF_IGNORE_VISUAL_SHAPES``: most of the load's
    time): z1's mass matrix and every link's mass, friction and local inertial frame are the same, bit
    for bit, as with PyBullet's plain default flags (its meshes: .dae/.stl visual and collision)."""
    from harness.engines.pybullet import AS_LOADED_FLAGS, p
    from harness.urdf_prep import prepare_urdf

    path = prepare_urdf(get("z1").path, strip_geometry=False, strip_joint_dynamics=False, strip_mimic=False)
    seen = []
    for flags in (0, AS_LOADED_FLAGS):
        client = p.connect(p.DIRECT)
        try:
            body = p.loadURDF(str(path), useFixedBase=True, flags=flags, physicsClientId=client)
            n = p.getNumJoints(body, physicsClientId=client)
            q = list(np.linspace(0.1, 0.6, sum(p.getJointInfo(body, j, physicsClientId=client)[2] != p.JOINT_FIXED
                                               for j in range(n))))
            seen.append((np.array(p.calculateMassMatrix(body, q, physicsClientId=client)),
                         [p.getDynamicsInfo(body, j, physicsClientId=client)[:5] for j in range(-1, n)]))
        finally:
            p.disconnect(client)
    assert AS_LOADED_FLAGS == p.URDF_IGNORE_VISUAL_SHAPES
    assert np.array_equal(seen[0][0], seen[1][0]) and seen[0][1] == seen[1][1]


WELDED_BASE = """<?xml version="1.0"?>
<robot name="welded_base">
  <link name="root">{root}</link>
  <link name="trunk"><inertial><origin xyz="0.1 0 0.05" rpy="0.3 0 0"/><mass value="2"/>
    <inertia ixx="0.02" ixy="0.001" ixz="0" iyy="0.03" iyz="0.002" izz="0.04"/></inertial></link>
  <link name="arm"><inertial><origin xyz="0 0 0.2"/><mass value="0.5"/>
    <inertia ixx="0.004" ixy="0" ixz="0" iyy="0.004" iyz="0" izz="0.001"/></inertial></link>
  <joint name="weld" type="fixed"><parent link="root"/><child link="trunk"/><origin xyz="0 0 0.1"/></joint>
  <joint name="shoulder" type="revolute"><parent link="trunk"/><child link="arm"/><origin xyz="0.2 0 0"/>
    <axis xyz="0 1 0"/><limit lower="-2" upper="2" effort="10" velocity="5"/></joint>
</robot>
"""


def welded_base_urdf(tmp_path, name, root=""):
    """A floating robot whose root link (``root``: its contents) is welded to a massive trunk."""
    path = tmp_path / f"{name}.urdf"
    path.write_text(WELDED_BASE.format(root=root))
    return path


def test_massless_floating_root_carries_its_welded_links(tmp_path):
    """PyBullet fixes a massless base to the world; aligned mode moves the base body's inertia onto the
    root link (the same rigid body, so the same dynamics)."""
    path = welded_base_urdf(tmp_path, "massless_root")
    pb = engines.load("pybullet", path, floating_base=True)
    ref = engines.load("reference", path, floating_base=True)
    assert any("massless" in note for note in pb.notes)
    for i, state in enumerate(states(ref.model)):
        for quantity, fn in DYNAMICS.items():
            assert_close(fn(pb, *state), fn(ref, *state), DYNAMICS_TOL, f"massless root {quantity} state {i}")


def test_as_loaded_refuses_a_zero_mass_floating_root(tmp_path):
    """As loaded, a root without <inertial> gets 1 kg; one stated massless would be fixed: refused."""
    zero = '<inertial><mass value="0"/><inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial>'
    path = welded_base_urdf(tmp_path, "zero_mass_root", zero)
    with pytest.raises(EngineError, match="massless"):
        engines.load("pybullet", path, floating_base=True, mode="as_loaded")


def test_nonexistent_urdf_names_the_file(tmp_path):
    with pytest.raises((EngineError, rd.URDFError), match="missing"):
        engines.load("pybullet", tmp_path / "missing.urdf")


def test_malformed_urdf_names_the_file(tmp_path):
    path = tmp_path / "broken.urdf"
    path.write_text("<robot name='broken'><link name='a'>")
    with pytest.raises((EngineError, rd.URDFError), match="broken"):
        engines.load("pybullet", path)


def test_urdf_pybullet_refuses_names_the_file(tmp_path):
    """An <inertial> without <inertia> is fine for the reference (zero inertia), fatal for PyBullet."""
    path = welded_base_urdf(tmp_path, "no_inertia", '<inertial><mass value="1"/></inertial>')
    with pytest.raises(EngineError, match="no_inertia"):
        engines.load("pybullet", path, floating_base=True)
