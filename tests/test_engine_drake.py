"""The Drake adapter against the reference (aligned mode) on seeded random states, and what Drake's
URDF parser does as loaded: the sphere it substitutes for an invalid inertia, the 1 kg it gives a
zero-mass link, the link named ``world``, its mimic refusals, the damping it keeps."""

from __future__ import annotations

import re
import warnings
from functools import lru_cache

import numpy as np
import pytest
from lxml import etree

pytest.importorskip("pydrake")

import reference as rd  # noqa: E402
from harness import engines, simulate  # noqa: E402
from harness.engines import EngineError  # noqa: E402
from harness.engines.base import Unsupported  # noqa: E402
from harness.sampling import sample_states  # noqa: E402
from harness.worker import TIMED  # noqa: E402
from models.catalog import get  # noqa: E402
from tests.helpers import ENGINE_CALLS, assert_close  # noqa: E402

# fixed-base arms (ur5's root link is named "world"), floating-base legged robots (bolt's feet: zero
# mass, non-zero inertia; anymal_c: a massless root link and inertias Drake's parser replaces)
ROBOTS = ["ur5", "panda", "solo12", "bolt", "anymal_c"]
N_STATES = 4
# Both sides are exact recursions in double precision over the same parameters: ≤ 4e-15 of the
# quantity's largest entry is what we see; 1e-12 leaves room for other BLAS/CPU paths, not for a bug.
RTOL = 1e-12
# Forward dynamics is compared by its backward error M (a_drake - a_ref), free of M's conditioning.
FD_RTOL = 1e-12


@lru_cache(maxsize=None)
def pair(robot: str, mode: str = "aligned"):
    r = get(robot)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", rd.URDFWarning)
        return (engines.load("drake", r.path, r.floating_base, mode=mode, robot=robot),
                engines.load("reference", r.path, r.floating_base, robot=robot))


def states(model, seed=0):
    rng = np.random.default_rng(seed)
    for _ in range(N_STATES):
        yield rd.random_configuration(model, rng), rng.normal(size=model.nv), rng.normal(size=model.nv)


QUANTITIES = ENGINE_CALLS


@pytest.mark.parametrize("quantity", QUANTITIES)
@pytest.mark.parametrize("robot", ROBOTS)
def test_matches_reference(robot, quantity):
    drake, ref = pair(robot)
    f = QUANTITIES[quantity]
    for k, (q, v, a) in enumerate(states(ref.model)):
        assert_close(f(drake, q, v, a), f(ref, q, v, a), RTOL, f"{robot} {quantity} state {k}")


@pytest.mark.parametrize("robot", ROBOTS)
def test_forward_dynamics_backward_error(robot):
    drake, ref = pair(robot)
    for k, (q, v, tau) in enumerate(states(ref.model, seed=1)):
        M = ref.mass_matrix(q)
        assert_close(M @ drake.forward_dynamics(q, v, tau), M @ ref.forward_dynamics(q, v, tau), FD_RTOL,
                     f"{robot} M·forward_dynamics state {k}")


@pytest.mark.parametrize("robot", ROBOTS)
def test_aligned_body_parameters_are_the_urdfs(robot):
    drake, ref = pair(robot)
    got, want = drake.body_parameters(), ref.body_parameters()
    assert list(got) == list(want)
    for body in want:
        for key in ("mass", "com", "inertia"):
            assert_close(got[body][key], want[body][key], RTOL, f"{robot} {body} {key}", scale=1.0)


def test_link_named_world_is_the_world_body():
    """ur5's root link is "world": Drake's world body itself, not a body welded to it, so the arm's
    base_link hangs off the world by the URDF's own fixed joint and "world" stays at the identity."""
    drake, ref = pair("ur5")
    plant = drake.plant
    assert plant.GetBodyByName("world").index() == plant.world_body().index()
    assert plant.num_bodies() == len(ref.link_names)  # no extra body: the world is the URDF's link
    q = next(states(ref.model))[0]
    np.testing.assert_array_equal(drake.link_poses(q)["world"], np.eye(4))
    np.testing.assert_array_equal(drake.jacobian(q, "world"), np.zeros((6, ref.nv)))


def test_floating_world_link_is_refused():
    """A root link named "world" is Drake's world body, which cannot be given a free joint."""
    with pytest.raises(EngineError, match="named 'world'.*cannot float"):
        engines.load("drake", get("ur5").path, floating_base=True)


def sphere_inertia(mass):
    """A solid sphere of ``mass`` at 1000 kg/m³: I = 2/5 m r², r = (3 m / (4π · 1000))^(1/3)."""
    return 0.4 * mass * np.cbrt(3 * mass / (4 * np.pi * 1000.0)) ** 2


def imported_central(drake, link):
    M = drake.plant.GetBodyByName(link).CalcSpatialInertiaInBodyFrame(drake.context)
    return M.get_mass(), M.Shift(M.get_com()).CalcRotationalInertia().CopyToFullMatrix3()


def urdf_link(robot, link):
    return next(el for el in etree.parse(str(get(robot).path)).getroot().iter("link") if el.get("name") == link)


def test_invalid_inertia_becomes_a_sphere_as_loaded():
    """allegro's link_3.0 has a rotational inertia whose principal moments break the triangle
    inequality: as loaded, Drake keeps the URDF mass and puts a solid sphere's inertia in its place
    (M then differs), the note names the link and the sphere; aligned mode puts the URDF's back."""
    loaded, ref = pair("allegro_right_hand", "as_loaded")
    aligned, _ = pair("allegro_right_hand")
    mass = float(urdf_link("allegro_right_hand", "link_3.0").find("inertial/mass").get("value"))
    m, I = imported_central(loaded, "link_3.0")
    assert m == pytest.approx(mass, rel=1e-12)
    np.testing.assert_allclose(I, sphere_inertia(mass) * np.eye(3), rtol=1e-12, atol=0)
    note = next(n for n in loaded.notes if "'link_3.0'" in n)
    assert "triangle inequality" in note and "solid sphere" in note, note
    q = next(states(ref.model))[0]
    M_ref = ref.mass_matrix(q)
    assert np.abs(loaded.mass_matrix(q) - M_ref).max() > 1e-3 * np.abs(M_ref).max()
    assert_close(aligned.mass_matrix(q), M_ref, RTOL, "aligned allegro mass_matrix")


def test_zero_mass_link_gets_one_kg_as_loaded():
    """bolt's feet have zero mass and a non-zero rotational inertia: Drake gives each 1 kg (and the
    sphere of that mass), the note names the foot; aligned keeps the URDF's parameters."""
    loaded, ref = pair("bolt", "as_loaded")
    assert float(urdf_link("bolt", "FL_FOOT").find("inertial/mass").get("value")) == 0.0
    m, I = imported_central(loaded, "FL_FOOT")
    assert m == pytest.approx(1.0, rel=1e-12)  # the sphere of 1000 kg/m³ whose volume is 1e-3 m³
    np.testing.assert_allclose(I, sphere_inertia(m) * np.eye(3), rtol=1e-12, atol=0)
    assert any("'FL_FOOT'" in n and "mass 1 kg" in n for n in loaded.notes), loaded.notes
    lower_leg = loaded.body_parameters()["FL_LOWER_LEG"]["mass"]
    assert lower_leg == pytest.approx(ref.body_parameters()["FL_LOWER_LEG"]["mass"] + 1.0, rel=1e-12)


def test_mimic_refusals_carry_drakes_message():
    """talos's gripper has a fixed joint mimicking a revolute one: Drake refuses it as loaded, with
    its own words; aligned (mimic removed) loads it. (alex_psyonic_hands, whose mimic names a joint
    that does not exist, is refused by the project's reader before any engine sees it.)"""
    for robot, words in [("talos_reduced", "which has 0 DOF cannot mimic")]:
        path = re.escape(str(get(robot).path))
        with pytest.raises(EngineError, match=f"drake: {robot}: cannot load: {path}:.*{words}"):
            pair(robot, "as_loaded")
        drake, ref = pair(robot)
        assert drake.joint_names == ref.joint_names


def test_damping_kept_as_loaded():
    """z1's joints have <dynamics damping>: as loaded, Drake's inverse dynamics and bias add D v (D from
    the URDF: M q̈ + b = τ with the plant's forces), the mass matrix is the URDF's, and the notes list
    the damped joints."""
    loaded, ref = pair("z1", "as_loaded")
    robot = etree.parse(str(get("z1").path)).getroot()
    damping = {j.get("name"): float(j.find("dynamics").get("damping", 0)) for j in robot.iter("joint")
               if j.find("dynamics") is not None}
    D = np.array([damping.get(name, 0.0) for name in ref.joint_names])
    assert D.any()
    q, v, a = next(states(ref.model))
    assert_close(loaded.inverse_dynamics(q, v, a) - ref.inverse_dynamics(q, v, a), D * v, RTOL, "z1 damping")
    assert_close(loaded.bias(q, v) - ref.bias(q, v), D * v, RTOL, "z1 bias")
    assert_close(loaded.mass_matrix(q), ref.mass_matrix(q), RTOL, "z1 mass matrix")
    assert any("damping" in n and "joint1" in n for n in loaded.notes), loaded.notes


def test_native_calls_compute_each_quantity_at_their_own_state():
    """Each native closure makes Drake's calls at its own state: the same result again after another
    state's closures ran, a different one from the other state's."""
    drake, ref = pair("solo12")
    first, second = (drake.native_calls(s.q, s.v, s.a, s.tau) for s in sample_states(ref.model, 2, 3))
    assert set(first) == set(TIMED)

    def arrays(out):
        if isinstance(out, list):  # RigidTransforms
            return [np.array([X.GetAsMatrix4() for X in out])]
        if isinstance(out, tuple):
            return [np.array(x) for x in out]
        if hasattr(out, "get_generalized_velocity"):  # the time derivatives
            return [out.get_generalized_velocity().CopyToVector()]
        return [np.array(out)]

    for name in TIMED:
        out = arrays(first[name]())
        other = arrays(second[name]())
        again = arrays(first[name]())
        assert all(np.array_equal(x, y) for x, y in zip(out, again)), name
        assert not all(np.array_equal(x, y) for x, y in zip(out, other)), name


@pytest.mark.parametrize("integrator", ["semi_implicit_euler", "explicit_euler"])
def test_time_stepping_is_the_named_scheme_on_a_fixed_base(integrator):
    """Drake's semi_explicit_euler and explicit_euler are the reference's semi-implicit and explicit
    Euler: 100 steps of 1 ms on double_pendulum under a constant torque give the same trajectory (on
    a free base they differ: Drake integrates the quaternion's four coordinates, not on the manifold)."""
    drake, ref = pair("double_pendulum")
    q0, v0 = simulate.initial_state(ref.model)
    tau = simulate.constant_torque(ref.model, 0.1)
    for got, want in zip(drake.simulate(q0, v0, tau, 1e-3, 100, integrator),
                         ref.simulate(q0, v0, tau, 1e-3, 100, integrator)):
        assert_close(got, want, RTOL, f"double_pendulum {integrator}")


def test_version():
    assert engines.available()["drake"] == engines.engine_class("drake").version()


def test_forward_dynamics_with_a_coupler_constraint_is_unsupported_with_drakes_words():
    """panda's finger <mimic> becomes a coupler constraint as loaded; Drake's continuous-time plant
    computes no forward dynamics with it: reported as not available (Drake's reason), not a failure;
    the other quantities are computed."""
    loaded, ref = pair("panda", "as_loaded")
    q, v, a = next(states(ref.model))
    with pytest.raises(Unsupported, match="coupler constraint.*Continuous time does not support constraints"):
        loaded.forward_dynamics(q, v, a)
    assert loaded.mass_matrix(q).shape == (ref.model.nv, ref.model.nv)
