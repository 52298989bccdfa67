"""Cross-check of the reference against Pinocchio on every catalog robot the reference can read."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

pytest.importorskip("pinocchio")

import reference as rd  # noqa: E402
from reference import dynamics  # noqa: E402
from reference.kinematics import body_frames, motion_subspaces  # noqa: E402
from reference.spatial import parallel_axis  # noqa: E402
from harness import engines  # noqa: E402
from models.catalog import catalog  # noqa: E402

# both are exact O(n) recursions in double precision: the difference is rounding, which grows with
# the size of the numbers (talos: |τ| ~ 1e3) — relative 1e-11 leaves a 100× margin over what we see
REL = 1e-11


# the catalog's URDFs the reader refuses, each for a defect of the file it names (one line, exit 2
# from the CLI): a robot added to or dropped from this set is a change of the reader or the catalog
REFUSED = {
    "alex_psyonic_hands": "mimics joint 'index_q1', which is not defined",
    "romeo_laas_small": "inertia is not positive semi-definite",
    "tiago": "inertia is not positive semi-definite",
    "tiago_dual": "inertia is not positive semi-definite",
    "tiago_no_hand": "inertia is not positive semi-definite",
    "ur3": "required attribute 'name' is missing",
}


def _refusal(robot) -> str | None:
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            rd.load_urdf(robot.path, robot.floating_base)
    except rd.URDFError as exc:
        return str(exc)
    return None


def test_the_reader_refuses_exactly_the_known_defective_urdfs():
    refused = {name: _refusal(robot) for name, robot in catalog().items()}
    refused = {name: reason for name, reason in refused.items() if reason is not None}
    assert set(refused) == set(REFUSED)
    for name, reason in refused.items():
        assert REFUSED[name] in reason, f"{name}: {reason}"


@pytest.mark.parametrize("name", [name for name in catalog() if name not in REFUSED])
def test_catalog_robot_agrees_with_pinocchio(name):
    robot = catalog()[name]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ref = engines.load("reference", robot.path, robot.floating_base, robot=name)
        pin = engines.load("pinocchio", robot.path, robot.floating_base, robot=name)
    rng = np.random.default_rng(3)
    for _ in range(2):
        q = rd.random_configuration(ref.model, rng)
        v, a = rng.normal(size=(2, ref.nv))
        for what, x, y in [("M", ref.mass_matrix(q), pin.mass_matrix(q)),
                           ("rnea", ref.inverse_dynamics(q, v, a), pin.inverse_dynamics(q, v, a))]:
            assert np.abs(x - y).max() <= REL * max(1.0, np.abs(y).max()), f"{name}: {what}"
        P, Pp = ref.link_poses(q), pin.link_poses(q)
        assert max(np.abs(P[k] - Pp[k]).max() for k in P) < 1e-12, f"{name}: link poses"


def _world(R, p, angular, linear):
    """A body-frame motion vector (about the body origin) in world axes about the world origin:
    ``[R ω; R v + p × R ω]`` (the velocity of the body point at the world origin)."""
    return R @ angular, R @ linear + np.cross(p, R @ angular)


@pytest.mark.parametrize("name", ["panda", "solo12"])
def test_each_rnea_pass_agrees_with_pinocchio(name):
    """Velocities, accelerations (with ẍ_0 = -g) and subtree forces of every body, pass by pass,
    against Pinocchio's ``data.v``, ``data.a_gf`` and ``data.f`` after ``rnea`` (body frames there)."""
    import pinocchio

    robot = catalog()[name]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        pin = engines.load("pinocchio", robot.path, robot.floating_base, robot=name)
    model = pin.model
    rng = np.random.default_rng(5)
    q = rd.random_configuration(model, rng)
    v, a = rng.normal(size=(2, model.nv))
    pinocchio.rnea(pin.pm, pin.pd, pin._q(q), pin._v(v), pin._v(a))
    R, p = body_frames(model, q[None])
    s = motion_subspaces(model, R, p)
    xd = dynamics.spatial_velocities(model, s, v[:, None])
    xdd = dynamics.spatial_accelerations(model, s, xd, v[:, None], a[:, None], model.gravity)
    f = dynamics.newton_euler(dynamics.body_inertias(model, R, p), xd, xdd)
    tau = dynamics.joint_forces(model, s, f)  # f: now each body's subtree force
    np.testing.assert_allclose(tau[:, 0], rd.rnea(model, q, v, a), rtol=0, atol=1e-12)
    for i, joint in enumerate(model.joints):
        jid = 1 if joint.type == "floating" else pin.pm.getJointId(joint.name)
        Ri, pi = R[i, ..., 0], p[i, :, 0]
        for what, ours, theirs in [("velocity", xd, pin.pd.v[jid]), ("acceleration", xdd, pin.pd.a_gf[jid])]:
            w, lin = _world(Ri, pi, theirs.angular, theirs.linear)
            scale = max(1.0, np.abs(theirs.vector).max())
            assert np.abs(ours[i, :, 0] - np.concatenate([w, lin])).max() <= REL * scale, f"{name}: {joint.name}: {what}"
        force = pin.pd.f[jid]
        f_w = Ri @ force.linear
        n_O = Ri @ force.angular + np.cross(pi, f_w)
        scale = max(1.0, np.abs(force.vector).max() * max(1.0, np.abs(pi).max()))
        assert np.abs(f[i, :, 0] - np.concatenate([n_O, f_w])).max() <= REL * scale, f"{name}: {joint.name}: force"


@pytest.mark.parametrize("name", ["panda", "solo12"])
def test_composite_inertias_agree_with_pinocchio(name):
    """CRBA's first pass: each body's composite inertia (mass, h = m c, I_O in world) against
    Pinocchio's ``data.Ycrb`` after ``crba`` (body frame, about the body's centre of mass)."""
    import pinocchio

    robot = catalog()[name]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        pin = engines.load("pinocchio", robot.path, robot.floating_base, robot=name)
    model = pin.model
    q = rd.random_configuration(model, np.random.default_rng(6))
    pinocchio.crba(pin.pm, pin.pd, pin._q(q))
    R, p = body_frames(model, q[None])
    D_comp = dynamics.composite_inertias(model, dynamics.body_inertias(model, R, p))
    for i, joint in enumerate(model.joints):
        Y = pin.pd.Ycrb[1 if joint.type == "floating" else pin.pm.getJointId(joint.name)]
        Ri, pi = R[i, ..., 0], p[i, :, 0]
        c = pi + Ri @ Y.lever
        I_O = Ri @ Y.inertia @ Ri.T + parallel_axis(Y.mass, c)
        scale = max(1.0, Y.mass * max(1.0, np.abs(c).max()) ** 2)
        assert abs(D_comp.mass[i] - Y.mass) <= REL * scale, f"{name}: {joint.name}: mass"
        assert np.abs(D_comp.h[i, :, 0] - Y.mass * c).max() <= REL * scale, f"{name}: {joint.name}: h"
        assert np.abs(D_comp.I_O[i, ..., 0] - I_O).max() <= REL * scale, f"{name}: {joint.name}: I_O"
