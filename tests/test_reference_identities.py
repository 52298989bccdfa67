"""Identities every correct rigid-body algorithm satisfies, on catalog robots and seeded random
trees; each formulation of the reference against the others (seed slides 7-16)."""

from __future__ import annotations

import dataclasses
import time
import tracemalloc
from xml.etree import ElementTree

import numpy as np
import pytest
import scipy.linalg
from scipy.spatial.transform import Rotation

import reference as rd
from reference import dynamics, explicit, integrators, lagrangian
from reference.spatial import matrix_to_quat, quat_log, spatial_inertia

from .conftest import catalog_model, random_tree_model

ROBOTS = ["double_pendulum", "ur5", "panda", "solo12", "hyq_no_sensors", "talos_reduced"]
TREES = [0, 1, 2, 3, 4, 5]
ROUNDING = 1e-10  # two exact formulations of the same O(1)-scaled numbers: rounding only
# central differences with step h = 1e-5: truncation ~h²‖∂³‖ ≈ 1e-10, rounding ~ε‖f‖/h ≈ 1e-11;
# on deep trees with light links the third derivatives are large, hence the margin
FD = 1e-6


@pytest.fixture(scope="module", params=ROBOTS + [f"tree{s}" for s in TREES])
def model(request, tmp_path_factory):
    name = request.param
    if name.startswith("tree"):
        return random_tree_model(int(name[4:]), tmp_path_factory.mktemp("trees"))
    return catalog_model(name)


def states(model, rng, n=3):
    for _ in range(n):
        yield rd.random_configuration(model, rng), rng.normal(size=model.nv), rng.normal(size=model.nv)


def rel(a, b):
    return np.abs(np.asarray(a) - np.asarray(b)).max() / max(1.0, np.abs(b).max())


def _urdf_inertials(path):
    """``(link, mass, com, inertia about the com)`` of every URDF link with an ``<inertial>``, in the
    link's axes, read from the file with ElementTree: none of the reference's reader, fusion or
    inertia algebra."""
    def floats(element, attribute, default):
        return np.array([float(x) for x in (element.get(attribute, default) if element is not None else default).split()])

    out = []
    for link in ElementTree.parse(path).getroot().findall("link"):
        inertial = link.find("inertial")
        if inertial is None:
            continue
        origin, i = inertial.find("origin"), inertial.find("inertia")
        I = np.array([[float(i.get(a, 0)) for a in row] for row in
                      (("ixx", "ixy", "ixz"), ("ixy", "iyy", "iyz"), ("ixz", "iyz", "izz"))])
        R = Rotation.from_euler("xyz", floats(origin, "rpy", "0 0 0")).as_matrix()  # URDF: Rz(y) Ry(p) Rx(r)
        out.append((link.get("name"), float(inertial.find("mass").get("value")), floats(origin, "xyz", "0 0 0"),
                    R @ I @ R.T))
    return out


def _skew(r):
    return np.array([[0, -r[2], r[1]], [r[2], 0, -r[0]], [-r[1], r[0], 0]])


def _body_velocity_maps(model, q):
    """Per URDF link with mass: ``(m, J_com, J_ω, I_world)``, ``J_com`` mapping q̇ to the velocity of
    the link's centre of mass (``v_o + ω × r``), from the reference's link Jacobian and pose (both
    checked elsewhere: finite differences of the poses, poses against Pinocchio)."""
    poses = rd.link_poses(model, q)
    for name, m, c, I in _urdf_inertials(model.path):
        R, J = poses[name][:3, :3], rd.jacobian(model, q, name)
        yield m, J[3:] - _skew(R @ c) @ J[:3], J[:3], R @ I @ R.T


def mass_matrix_from_bodies(model, q):
    """``Σ_links m J_comᵀ J_com + J_ωᵀ I J_ω``: M from the URDF's inertials, not built symmetric."""
    return sum((m * Jc.T) @ Jc + (Jw.T @ I) @ Jw for m, Jc, Jw, I in _body_velocity_maps(model, q))


def test_mass_matrix_symmetric_positive_definite(model, rng):
    """The body sum is symmetric only if every inertia is (rounding), positive definite, and is CRBA's M."""
    for q, _, _ in states(model, rng):
        M = mass_matrix_from_bodies(model, q)
        assert rel(M, M.T) < ROUNDING, "Σ JᵀDJ not symmetric"
        assert np.linalg.eigvalsh(0.5 * (M + M.T)).min() > model.nv * 1e-15 * np.abs(M).max(), "M not positive definite"
        assert rel(rd.crba(model, q), M) < ROUNDING, "CRBA differs from the URDF's body sum"


def test_explicit_sum_over_bodies_equals_the_recursions(model, rng):
    """``ΣJᵢᵀDᵢJᵢ`` and the Newton-Euler bias without recursion equal CRBA and RNEA. Both sides share the
    reference's kinematics (body frames) and its body inertias, so this checks the recursions only;
    the inertias and frames are checked by the URDF body sums above and against Pinocchio."""
    for q, v, _ in states(model, rng):
        assert rel(explicit.mass_matrix_explicit(model, q), rd.crba(model, q)) < ROUNDING
        assert rel(explicit.bias_explicit(model, q, v), rd.bias(model, q, v)) < ROUNDING


def test_kinetic_energy_is_the_sum_over_bodies(model, rng):
    """``KE = Σ ½ m |v_com|² + ½ ωᵀ I ω`` over the URDF's links, from their Jacobians."""
    for q, v, _ in states(model, rng):
        expected = sum(0.5 * m * (Jc @ v) @ (Jc @ v) + 0.5 * (Jw @ v) @ I @ (Jw @ v)
                       for m, Jc, Jw, I in _body_velocity_maps(model, q))
        assert rd.kinetic_energy(model, q, v) == pytest.approx(expected, rel=ROUNDING, abs=ROUNDING)


def test_forward_dynamics_against_an_independent_bias(model, rng):
    """``M FD(τ) + b = τ`` with b from Christoffel symbols of M and ∂P/∂q (no RNEA), so an error in the
    bias cannot cancel between FD and ID; then ID(FD(τ)) = τ."""
    for q, v, tau in states(model, rng, 2):
        a = rd.forward_dynamics(model, q, v, tau)
        b = lagrangian.coriolis_from_christoffel(model, q, v) + lagrangian.gravity_from_potential(model, q)
        M = rd.crba(model, q)
        assert np.abs(M @ a + b - tau).max() < FD * max(1.0, np.abs(b).max(), np.abs(tau).max())
        assert rel(rd.rnea(model, q, v, a), tau) < ROUNDING


def test_christoffel_bias_and_potential_gradient(model, rng):
    for q, v, _ in states(model, rng, 2):
        c = rd.coriolis(model, q, v)
        assert rel(lagrangian.coriolis_from_christoffel(model, q, v), c) < FD
        # central differences of P: rounding ~ε|P|/h, truncation ~h²|∂³P|
        P_scale = max(1.0, abs(rd.potential_energy(model, q)))
        err = np.abs(lagrangian.gravity_from_potential(model, q) - rd.gravity(model, q)).max()
        assert err < FD * P_scale


def test_mdot_minus_2c_is_skew(model, rng):
    """``Ṁ = C + Cᵀ`` with Ṁ by finite differences of CRBA's M and C from RNEA's Coriolis vector alone:
    c is quadratic in q̇, so ``C[:, j] = (c(q̇ + e_j) - c(q̇ - e_j)) / 4`` exactly (on a floating base
    in the chart ``q ⊕ ξ`` at ξ = 0, as :func:`reference.lagrangian.coriolis_from_christoffel`)."""
    for q, v, _ in states(model, rng, 2):
        M = rd.crba(model, q)

        def c_chart(w):
            return rd.coriolis(model, q, w) + M @ lagrangian._chart_drift(model, w)

        C = np.array([c_chart(v + e) - c_chart(v - e) for e in np.eye(model.nv)]).T / 4
        Mdot = lagrangian.mass_matrix_rate(model, q, v)
        assert np.abs(Mdot - C - C.T).max() < FD * max(1.0, np.abs(Mdot).max())


def test_hamilton_equations(model, rng):
    for q, v, tau in states(model, rng, 2):
        M = rd.crba(model, q)
        qd, pd = lagrangian.hamilton_equations(model, q, M @ v, tau)
        assert rel(qd, v) < ROUNDING
        H = rd.kinetic_energy(model, q, v) + rd.potential_energy(model, q)  # H = K + P (slide 13)
        assert lagrangian.hamiltonian(model, q, M @ v) == pytest.approx(H, rel=ROUNDING, abs=ROUNDING)
        # ṗ = d/dt (M_ξ ξ̇) in the chart = Ṁ_ξ v + M (a - Ṫv) (fixed base: Ṁv + Ma)
        a = rd.forward_dynamics(model, q, v, tau)
        expected = lagrangian.mass_matrix_rate(model, q, v) @ v + M @ (a - lagrangian._chart_drift(model, v))
        assert rel(pd, expected) < FD


def test_power_balance(model, rng):
    """dH/dt = q̇ᵀτ (slide 13): energy change over 0.05 s equals the work of a constant τ. The tolerance
    scales with the kinetic energy and the work, never with P (which depends on where z = 0 is)."""
    q, v, tau = next(states(model, rng, 1))
    v *= 0.3
    dt, steps = 1e-3, 50
    system = integrators.reference_system(model, tau)
    K0, P0 = rd.kinetic_energy(model, q, v), rd.potential_energy(model, q)
    work = 0.0
    for _ in range(steps):
        p0 = v @ tau
        q, v = integrators.rk4(system, q, v, dt)
        work += 0.5 * dt * (p0 + v @ tau)  # trapezoid: O(dt²) of the power's curvature
    K1, P1 = rd.kinetic_energy(model, q, v), rd.potential_energy(model, q)
    assert abs((K1 - K0) + (P1 - P0) - work) < 1e-3 * max(1e-3, abs(work), K0, K1)


def test_batch_equals_single(model, rng):
    B = 4
    q = rd.random_configuration(model, rng, B)
    v, a = rng.normal(size=(2, B, model.nv))
    for i in range(B):
        np.testing.assert_allclose(rd.crba(model, q)[i], rd.crba(model, q[i]), atol=1e-12)
        np.testing.assert_allclose(rd.rnea(model, q, v, a)[i], rd.rnea(model, q[i], v[i], a[i]), atol=1e-12)
        np.testing.assert_allclose(rd.forward_dynamics(model, q, v, a)[i], rd.forward_dynamics(model, q[i], v[i], a[i]),
                                   atol=1e-9)
    poses = rd.link_poses(model, q)
    assert all(P.shape == (B, 4, 4) for P in poses.values())


def test_jacobians_against_finite_differences_on_the_manifold(model, rng):
    """Column c of J is d/dh of the link pose along q ⊕ h e_c: position difference for the linear
    rows, log(R(+h) R(-h)ᵀ) for the angular rows (world axes); local = rotated into link axes."""
    q = rd.random_configuration(model, rng)
    h = 1e-6
    E = np.eye(model.nv) * h
    qp = rd.integrate(model, np.broadcast_to(q, (model.nv, model.nq)), E)
    qm = rd.integrate(model, np.broadcast_to(q, (model.nv, model.nq)), -E)
    Pp, Pm, P0 = rd.link_poses(model, qp), rd.link_poses(model, qm), rd.link_poses(model, q)
    for link in model.link_names[:: max(1, len(model.link_names) // 6)]:
        dp = (Pp[link][:, :3, 3] - Pm[link][:, :3, 3]) / (2 * h)
        dR = Pp[link][:, :3, :3] @ np.swapaxes(Pm[link][:, :3, :3], -1, -2)
        dw = quat_log(matrix_to_quat(dR)) / (2 * h)
        J = rd.jacobian(model, q, link)
        assert np.abs(J[:3] - dw.T).max() < 1e-6
        assert np.abs(J[3:] - dp.T).max() < 1e-6
        R = P0[link][:3, :3]
        Jl = rd.jacobian(model, q, link, frame="local")
        np.testing.assert_allclose(Jl, np.vstack([R.T @ J[:3], R.T @ J[3:]]), atol=1e-12)


def test_quaternion_sign_is_irrelevant(rng):
    model = catalog_model("solo12")
    q = rd.random_configuration(model, rng)
    q_neg = q.copy()
    q_neg[3:7] *= -1
    np.testing.assert_allclose(rd.crba(model, q_neg), rd.crba(model, q), atol=1e-12)
    P, Pn = rd.link_poses(model, q), rd.link_poses(model, q_neg)
    assert max(np.abs(P[k] - Pn[k]).max() for k in P) < 1e-12
    # and the quaternion is unit in every sample
    qs = rd.random_configuration(model, rng, 100)
    np.testing.assert_allclose(np.linalg.norm(qs[:, 3:7], axis=1), 1, atol=1e-12)


def test_integrate_difference_roundtrip(model, rng):
    q0 = rd.random_configuration(model, rng)
    dv = 0.3 * rng.normal(size=model.nv)
    np.testing.assert_allclose(rd.difference(model, q0, rd.integrate(model, q0, dv)), dv, atol=1e-10)


# ------------------------------------------------------------------ trees of every shape

NO_MOVING_JOINTS = {
    "one_link": '<robot name="one"><link name="base"><inertial><mass value="2"/>'
                '<inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/></inertial></link></robot>',
    "all_fixed": '<robot name="fixed"><link name="base"/><link name="tool"><inertial><mass value="1"/>'
                 '<inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/></inertial></link>'
                 '<joint name="weld" type="fixed"><parent link="base"/><child link="tool"/>'
                 '<origin xyz="0 0 1" rpy="0 0 1.5"/></joint></robot>',
}


@pytest.mark.parametrize("case", NO_MOVING_JOINTS)
def test_no_moving_joints_gives_empty_dynamics_and_every_link_pose(case, tmp_path, rng):
    """nv = 0: M (0, 0), τ (0,), every link's fixed pose, no moving mass (P = 0, com at the origin)."""
    path = tmp_path / f"{case}.urdf"
    path.write_text(NO_MOVING_JOINTS[case])
    model = rd.load_urdf(path)
    assert (model.nq, model.nv, model.n_bodies) == (0, 0, 0)
    for q, v, lead in [(np.zeros(0), np.zeros(0), ()), (np.zeros((3, 0)), np.zeros((3, 0)), (3,))]:
        assert rd.crba(model, q).shape == lead + (0, 0)
        for tau in (rd.rnea(model, q, v, v), rd.bias(model, q, v), rd.gravity(model, q), rd.coriolis(model, q, v),
                    rd.forward_dynamics(model, q, v, v), explicit.bias_explicit(model, q, v)):
            assert tau.shape == lead + (0,)
        assert rd.jacobian(model, q, model.link_names[-1]).shape == lead + (6, 0)
        np.testing.assert_array_equal(rd.potential_energy(model, q), np.zeros(lead))
        np.testing.assert_array_equal(rd.kinetic_energy(model, q, v), np.zeros(lead))
        np.testing.assert_array_equal(rd.center_of_mass(model, q), np.zeros(lead + (3,)))
        poses = rd.link_poses(model, q)
        assert set(poses) == set(model.link_names)
        for link, (body, T_bl) in model.links.items():
            assert body == -1
            np.testing.assert_array_equal(poses[link], np.broadcast_to(T_bl, lead + (4, 4)))
    system = integrators.reference_system(model)
    for method in integrators.INTEGRATORS:
        qs, vs = integrators.simulate(system, np.zeros(0), np.zeros(0), 1e-3, 2, method)
        assert qs.shape == vs.shape == (3, 0)


def _serial_chain(n: int) -> rd.Model:
    """A chain of n revolute joints (axes cycling x, y, z), each link 10 cm long, 1 kg at its middle."""
    axes = np.eye(3)
    T = np.eye(4)
    T[2, 3] = 0.1
    joints = [rd.Joint(f"j{i}", "revolute", "revolute", i - 1, f"l{i}", T, axes[i % 3], i, i) for i in range(n)]
    inertia = spatial_inertia(1.0, np.array([0.0, 0.0, 0.05]), np.diag([1e-3, 1e-3, 5e-4]))
    links = {"l_base": (-1, np.eye(4))} | {f"l{i}": (i, np.eye(4)) for i in range(n)}
    return rd.Model("chain", "", False, "l_base", joints, np.broadcast_to(inertia, (n, 6, 6)).copy(), links)


def test_a_5000_link_chain_takes_under_a_minute_and_a_gigabyte(rng):
    """Deep trees: recursions over ``parent``, no n × n table but M itself (issue 9, part 4)."""
    start = time.perf_counter()
    tracemalloc.start()
    try:
        model = _serial_chain(5000)
        q, v, a = rng.uniform(-1, 1, size=(3, model.nv))
        M, b, tau, poses = rd.crba(model, q), rd.bias(model, q, v), rd.rnea(model, q, v, a), rd.link_poses(model, q)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    seconds = time.perf_counter() - start
    assert seconds < 60 and peak < 1e9, f"{seconds:.1f} s, {peak / 1e6:.0f} MB"
    np.testing.assert_allclose(tau, M @ a + b, rtol=0, atol=1e-9 * np.abs(tau).max())  # RNEA = M q̈ + b
    assert len(poses) == 5001
    # stretched out (q = 0) the tip is 5000 links of 10 cm above the base
    np.testing.assert_allclose(rd.link_poses(model, np.zeros(model.nq))["l4999"][:3, 3], [0, 0, 500.0], atol=1e-9)


def test_forward_dynamics_names_the_joint_that_moves_no_inertia(rng):
    """M singular: the sparse Cholesky factorization stops at the pivot of the joint that carries nothing."""
    model = _serial_chain(4)
    model = dataclasses.replace(model, body_inertia=np.concatenate([model.body_inertia[:3], np.zeros((1, 6, 6))]))
    for B in (1, 64):  # one state and a batch
        q, v = rng.uniform(-1, 1, size=(2, B, model.nv))
        with pytest.raises(np.linalg.LinAlgError, match="joint 'j3'"):
            rd.forward_dynamics(model, q, v, v)


def test_sparse_cholesky_agrees_with_lapacks_dense_one(rng):
    """Forward dynamics by the tree's sparse M = LᵀL against LAPACK's dense L Lᵀ on CRBA's full M."""
    model = catalog_model("talos_reduced")
    B = 16
    q = rd.random_configuration(model, rng, B)
    v, tau = rng.normal(size=(2, B, model.nv))
    M, b = rd.crba(model, q), rd.bias(model, q, v)
    dense = np.array([scipy.linalg.cho_solve(scipy.linalg.cho_factor(Mi), yi) for Mi, yi in zip(M, tau - b)])
    sparse = rd.forward_dynamics(model, q, v, tau)
    assert np.abs(sparse - dense).max() <= ROUNDING * max(1.0, np.abs(dense).max())


def test_packed_mass_matrix_is_the_pattern_of_m_and_its_factor_gives_m_back(model, rng):
    """``tree.packed`` lists M's entries on or above the diagonal that a tree lets be nonzero, once
    each (M is zero elsewhere, for any q), and the packed LTL factorization forward dynamics runs on gives
    ``Lᵀ L = M``, L lower triangular on that pattern (*RBDA* Table 6.3: no fill-in)."""
    B = 8
    q = rd.random_configuration(model, rng, B)
    M = rd.crba(model, q)
    start, row, col = model.tree.packed
    assert np.all(row <= col) and len(set(zip(row.tolist(), col.tolist()))) == row.size
    pattern = np.zeros((model.nv, model.nv), bool)
    pattern[row, col] = pattern[col, row] = True
    assert np.all(M[:, ~pattern] == 0)
    s, D = dynamics.tree_state(model, q)
    P = dynamics.mass_matrix_packed(model, s, dynamics.composite_inertias(model, D))
    np.testing.assert_array_equal(P, np.moveaxis(M, 0, -1)[row, col])
    L = np.zeros((model.nv, model.nv, B))
    L[col, row] = dynamics.ltl_factorization(model, P)  # column k's entries are row k of L
    LtL = np.einsum("kib,kjb->bij", L, L)
    assert np.abs(LtL - M).max() <= ROUNDING * max(1.0, np.abs(M).max())
