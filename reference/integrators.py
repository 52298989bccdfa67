"""Time integrators for ``M(q) v̇ + b(q, v) = τ`` on the configuration manifold (CONVENTIONS.md).

Every configuration update goes through :func:`reference.integrate` (``q ⊕ v dt``), so a free
joint's quaternion stays a unit quaternion and its v stays the body-frame velocity. The methods,
``h`` the time step, ``a(q, v)`` the forward dynamics:

- ``explicit_euler``: ``q₁ = q₀ ⊕ h v₀``, ``v₁ = v₀ + h a(q₀, v₀)``. First order; not symplectic
  (its energy grows without bound). The baseline.
- ``semi_implicit_euler``: ``v₁ = v₀ + h a(q₀, v₀)``, ``q₁ = q₀ ⊕ h v₁`` (MuJoCo's "Euler",
  Bullet's and DART's step). First order. It is the symplectic Euler method only when M is
  constant (a separable Hamiltonian); with a configuration-dependent M it is not symplectic in
  (q, p) and its energy drifts, though more slowly than the explicit one's (the seed's arm over
  20 s at 20 ms: from 6e-2 to 1.4e-1 of the largest kinetic energy; explicit Euler 0.2 to 0.96).
- ``rk4``: the classical Runge–Kutta method in the chart ``ξ ↦ q₀ ⊕ ξ`` of each step, whose
  rate is ``ξ̇ = A(ξ)⁻¹ v`` (:func:`chart_rate`; the Runge–Kutta–Munthe-Kaas construction), so
  the free joint loses no order. Fourth order; not symplectic.
- ``stormer_verlet``: the variational integrator of the trapezoidal discrete Lagrangian
  ``L_d(q₀, q₁) = h/2 [L(q₀, V₀) + L(q₁, V₁)]`` with ``V₀ = (q₁ ⊖ q₀)/h`` and
  ``V₁ = -(q₀ ⊖ q₁)/h`` (the secant velocity read at either end), in position-momentum form
  ``p₀ = -D₁L_d(q₀, q₁) - h/2 τ``, ``p₁ = D₂L_d(q₀, q₁) + h/2 τ`` (discrete Lagrange–d'Alembert
  forcing), ``p = M v``. With a constant M this is the Störmer–Verlet (leapfrog) method; with
  M(q) its variational generalization (not the Lobatto IIIA–IIIB form, which averages M⁻¹ where
  this averages M), symmetric (L_d is its own adjoint), second order. **Why it is symplectic**:
  the step is the map whose type-1 generating function is L_d (p₀ = -∂L_d/∂q₀, p₁ = ∂L_d/∂q₁),
  and such a map preserves the canonical symplectic form of T*Q whatever the (smooth) L_d:
  Marsden & West, "Discrete mechanics and variational integrators", Acta Numerica 10 (2001),
  part 1 (the discrete flow is symplectic) and part 2 (Störmer–Verlet from the trapezoidal L_d);
  Hairer, Lubich & Wanner, *Geometric Numerical Integration*, 2nd ed., §VI.5 (generating
  functions) and §VI.6 (variational integrators). D₁, D₂ are derivatives along ``q ⊕ δ`` (right-trivialized: the convention's
  tangent), so on a free base the step is a Lie-group variational integrator, symplectic for the
  same reason (Bou-Rabee & Marsden, "Hamilton–Pontryagin integrators on Lie groups", Found.
  Comput. Math. 9, 2009). It needs M(q) and ``∂L/∂q`` at fixed v (:func:`lagrangian_gradient`),
  not only the accelerations; its implicit equation is solved to 1e-12 (:func:`stormer_verlet`).

:func:`dop853_solution` is the high-accuracy solution the methods are measured against.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import partial

import numpy as np
import scipy.linalg
from numba import njit

from .dynamics import crba_passes, forward_dynamics, rnea_passes, spatial_velocities, tree_state
from .kinematics import difference, integrate
from .model import Model
from .spatial import cross_motion_bl, quat_exp3, quat_multiply, quat_to_matrix, quat_to_matrix3, skew

# Störmer–Verlet's implicit equation is solved until the update is below this fraction of the step's
# ξ: its rounding floor is 1e-14 to 5e-14 (measured on double_pendulum, panda, solo12)
SOLVE_RTOL = 1e-12
SOLVE_MAX_ITER = 50

Mechanics = Callable[[np.ndarray], tuple[np.ndarray, Callable[[np.ndarray], np.ndarray]]]


@dataclass(frozen=True)
class System:
    """One robot's dynamics as the integrators see them.

    ``model`` gives the manifold (``integrate``, ``difference``, the free joints; None: q is a vector
    space, for :func:`rk4` only); ``forward_dynamics``
    is any engine's ``(q, v, tau) -> v̇``; ``tau`` the constant generalized force. ``mechanics``,
    needed by ``stormer_verlet`` only, maps q to ``(M(q), v ↦ ∂L/∂q(q, v))``.
    """

    model: Model | None
    forward_dynamics: Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]
    tau: np.ndarray
    mechanics: Mechanics | None = None

    def acceleration(self, q, v) -> np.ndarray:
        return np.asarray(self.forward_dynamics(q, v, self.tau), float)


# ------------------------------------------------------------------ the free joint's SO(3) charts


@njit(cache=True, error_model="numpy")
def _so3_chart(w0, w1, w2):
    """``(Exp(w), J_r⁻¹(w))`` of the rotation vector ``w``, 3 × 3 each: the rotation (of
    :func:`~reference.spatial.quat_exp`'s quaternion) and
    ``J_r⁻¹(w) = 1 + w~/2 + (1/θ² - (1 + cos θ)/(2θ sin θ)) w~²``, so ``ẇ = J_r⁻¹(w) ω`` for
    ``R = R₀ Exp(w)`` with body angular velocity ω (Taylor series of the coefficient below θ = 0.01).
    Compiled: their numpy forms took ~60 µs a call, and RK4's chart rate and Störmer–Verlet's
    Jacobians call them at every stage on a free base."""
    u, w = quat_exp3((w0, w1, w2))
    rows = quat_to_matrix3((u[0], u[1], u[2], w))
    theta = np.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
    if theta < 1e-2:
        k = 1 / 12 + theta**2 / 720 + theta**4 / 30240
    else:
        k = 1 / theta**2 - (1 + np.cos(theta)) / (2 * theta * np.sin(theta))
    W = ((0.0, -w2, w1), (w2, 0.0, -w0), (-w1, w0, 0.0))
    R, J_inv = np.empty((3, 3)), np.empty((3, 3))
    for r in range(3):
        for c in range(3):
            R[r, c] = rows[r][c]
            WW = W[r][0] * W[0][c] + W[r][1] * W[1][c] + W[r][2] * W[2][c]
            J_inv[r, c] = (1.0 if r == c else 0.0) + 0.5 * W[r][c] + k * WW
    return R, J_inv


def chart_rate(model: Model, xi: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``ξ̇`` of the chart ``q(ξ) = q₀ ⊕ ξ`` when the robot moves with velocity v at q(ξ).

    One-coordinate joints: ``ξ̇ = v``. A free joint (``p = p₀ + R₀ ξ_p``, ``R = R₀ Exp(ξ_ω)``):
    ``ξ̇_p = Exp(ξ_ω) v_lin`` and ``ξ̇_ω = J_r⁻¹(ξ_ω) ω``.
    """
    rate = np.array(v, float)
    for _, c in model.free_joints:
        R, J_inv = _so3_chart(xi[c + 3], xi[c + 4], xi[c + 5])
        rate[c:c + 3] = R @ v[c:c + 3]
        rate[c + 3:c + 6] = J_inv @ v[c + 3:c + 6]
    return rate


def difference_jacobians(model: Model, a: np.ndarray, b: np.ndarray, xi: np.ndarray | None = None
                         ) -> tuple[np.ndarray, np.ndarray]:
    """``(∂(b ⊖ a)/∂a, ∂(b ⊖ a)/∂b)``, each nv × nv, derivatives along ``a ⊕ δ`` and ``b ⊕ δ``.

    One-coordinate joints: ``-1`` and ``1``. A free joint, with ``ξ = b ⊖ a`` (``xi``, where the
    caller has it, else computed here):
    ``∂/∂a = [[-1, ξ_p~], [0, -J_r⁻¹(ξ_ω)ᵀ]]`` and ``∂/∂b = [[Exp(ξ_ω), 0], [0, J_r⁻¹(ξ_ω)]]``.
    """
    Ja, Jb = -np.eye(model.nv), np.eye(model.nv)
    free = model.free_joints
    if free and xi is None:
        xi = difference(model, a, b)
    for _, c in free:
        lin, ang = slice(c, c + 3), slice(c + 3, c + 6)
        R, J_inv = _so3_chart(xi[c + 3], xi[c + 4], xi[c + 5])
        Ja[lin, ang], Ja[ang, ang] = skew(xi[lin]), -J_inv.T
        Jb[lin, lin], Jb[ang, ang] = R, J_inv
    return Ja, Jb


# ------------------------------------------------------------------ the reference's mechanics


def lagrangian_gradient(model: Model, s: np.ndarray, D, v: np.ndarray) -> np.ndarray:
    """``∂L/∂q`` at fixed v (along ``q ⊕ δ``), ``L = T - P``, from the tree state ``(s, D)`` of one q.

    ``∂T/∂q_c = h_cᶜ · (v_λ(c) × s_c)``: moving coordinate c turns the subtree it carries about
    ``s_c``, and with it the subtree's motion subspaces and inertias; what survives is the subtree's
    momentum ``h_cᶜ = Σ D_i v_i`` against ``v_λ × s_c``, ``v_λ`` the velocity of the body the joint
    hangs from (the world for a root joint: a free base's ``∂T/∂q`` is zero, T is invariant under
    moving the whole robot). ``∂P/∂q`` is the convention's gravity vector.
    """
    qd = np.asarray(v, float)[:, None]  # (nv, B = 1)
    body_velocity = spatial_velocities(model, s, qd)  # (n, 6, 1)
    subtree_momentum = model.tree.sum_over_subtrees(D.times(body_velocity))
    body = model.tree.dof_body
    parents = model.parents[body]
    carrier = np.where((parents >= 0)[:, None, None], body_velocity[np.maximum(parents, 0)], 0.0)
    dT = np.einsum("cxb,cxb->c", subtree_momentum[body], cross_motion_bl(carrier, s))
    zero = np.zeros((1, model.nv))
    return dT - rnea_passes(model, s, D, zero, zero, model.gravity)[0]


def reference_mechanics(model: Model) -> Mechanics:
    """``q ↦ (M(q), v ↦ ∂L/∂q(q, v))`` from the reference, one tree state shared by both."""

    def mechanics(q):
        s, D = tree_state(model, np.asarray(q, float)[None])
        return crba_passes(model, s, D)[0], lambda v: lagrangian_gradient(model, s, D, v)

    return mechanics


def reference_system(model: Model, tau=None) -> System:
    """The reference's own dynamics (forward dynamics by CRBA + RNEA + Cholesky) as a :class:`System`."""
    tau = np.zeros(model.nv) if tau is None else np.asarray(tau, float)
    return System(model, partial(forward_dynamics, model), tau, reference_mechanics(model))


# ------------------------------------------------------------------ the methods: one step each


def explicit_euler(system: System, q, v, h):
    return integrate(system.model, q, h * v), v + h * system.acceleration(q, v)


def semi_implicit_euler(system: System, q, v, h):
    v1 = v + h * system.acceleration(q, v)
    return integrate(system.model, q, h * v1), v1


def rk4(system: System, q, v, h):
    """Classical RK4 on ``(ξ, v)`` with ``ξ(0) = 0``, ``q = q₀ ⊕ ξ`` (:func:`chart_rate`); the one
    RK4 of the project (with ``system.model`` None, q is a vector space and ``q₀ ⊕ ξ = q₀ + ξ``).
    One state or, on a fixed base, a batch of them."""
    model = system.model

    def rate(xi, w):
        if model is None:
            return w, system.acceleration(q + xi, w)
        return chart_rate(model, xi, w), system.acceleration(integrate(model, q, xi), w)

    k1 = rate(np.zeros_like(v), v)
    k2 = rate(h / 2 * k1[0], v + h / 2 * k1[1])
    k3 = rate(h / 2 * k2[0], v + h / 2 * k2[1])
    k4 = rate(h * k3[0], v + h * k3[1])
    xi, dv = ((a + 2 * b + 2 * c + d) * (h / 6) for a, b, c, d in zip(k1, k2, k3, k4))
    return (q + xi if model is None else integrate(model, q, xi)), v + dv


def stormer_verlet(system: System, q, v, h):
    """One step of the variational Störmer–Verlet scheme (module docstring), in and out in (q, v):
    ``p = M(q) v`` (the Legendre transform) before, ``v = M(q)⁻¹ p`` after.

    The implicit equation ``p₀ = -D₁L_d(q₀, q₀ ⊕ ξ) - h/2 τ`` is solved for ξ by the fixed-point
    iteration ``ξ ← ξ + h [½(M₀ + M₁)]⁻¹ (p₀ - p₀(ξ))`` from ``ξ = h v + h²/2 a`` (an O(h³) guess);
    it contracts by O(h ‖Ṁ‖/‖M‖) per iteration (1e-3 at 1 ms on panda) and stops once the update
    is below ``SOLVE_RTOL`` of ξ, keeping the ξ its last residual was evaluated at.
    """
    if system.mechanics is None:
        raise ValueError("stormer_verlet needs the system's mechanics (M and ∂L/∂q), not only its accelerations")
    model, tau = system.model, system.tau
    M0, grad0 = system.mechanics(q)
    p0 = M0 @ v
    xi = h * v + h * h / 2 * system.acceleration(q, v)
    for _ in range(SOLVE_MAX_ITER):
        q1 = integrate(model, q, xi)
        back = difference(model, q1, q)  # q₀ ⊖ q₁: V₁, and the Jacobians at q₁
        V0, V1 = xi / h, -back / h
        M1, grad1 = system.mechanics(q1)
        (Ja0, Jb0), (Ja1, Jb1) = difference_jacobians(model, q, q1), difference_jacobians(model, q1, q, back)
        mu0, mu1 = M0 @ V0, M1 @ V1
        residual = p0 + 0.5 * (Ja0.T @ mu0 - Jb1.T @ mu1) + h / 2 * (grad0(V0) + tau)
        step = h * scipy.linalg.solve(0.5 * (M0 + M1), residual, assume_a="pos")
        if np.abs(step).max(initial=0.0) <= SOLVE_RTOL * np.abs(xi).max(initial=0.0):  # nv = 0: at once
            break
        xi = xi + step
    else:
        raise RuntimeError(f"stormer_verlet: the implicit step did not converge in {SOLVE_MAX_ITER} "
                           f"iterations at dt = {h:g} s (the step is too large for this motion)")
    p1 = 0.5 * (Jb0.T @ mu0 - Ja1.T @ mu1) + h / 2 * (grad1(V1) + tau)
    return q1, scipy.linalg.solve(M1, p1, assume_a="pos")


INTEGRATORS = {"explicit_euler": explicit_euler, "semi_implicit_euler": semi_implicit_euler, "rk4": rk4,
               "stormer_verlet": stormer_verlet}
ORDERS = {"explicit_euler": 1, "semi_implicit_euler": 1, "rk4": 4, "stormer_verlet": 2}


def simulate(system: System, q0, v0, dt: float, steps: int, integrator: str):
    """``(qs (steps+1, nq), vs (steps+1, nv))`` from ``(q0, v0)`` by ``steps`` steps of ``integrator``."""
    if integrator not in INTEGRATORS:
        raise ValueError(f"unknown integrator {integrator!r}; valid: {', '.join(INTEGRATORS)}")
    step = INTEGRATORS[integrator]
    return record(q0, v0, steps, lambda q, v: step(system, q, v, dt))


def record(q0, v0, steps: int, advance):
    """``(qs (steps+1, nq), vs (steps+1, nv))``: the initial state, then ``steps`` calls of
    ``advance(q, v) -> (q, v)`` on the last state (an engine that keeps its own state ignores it)."""
    qs, vs = np.empty((steps + 1, len(q0))), np.empty((steps + 1, len(v0)))
    qs[0], vs[0] = q0, v0
    for k in range(steps):
        qs[k + 1], vs[k + 1] = advance(qs[k], vs[k])
    return qs, vs


# ------------------------------------------------------------------ the high-accuracy solution


def configuration_rate(model: Model, q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``q̇`` of the coordinates themselves: v for one-coordinate joints; a free joint's
    ``ṗ = R v_lin`` and ``quaṫ = ½ quat ⊗ (ω, 0)``."""
    rate = np.zeros(model.nq)
    qi = [j.q_index for j in model.joints if j.type != "floating"]
    vi = [j.v_index for j in model.joints if j.type != "floating"]
    rate[qi] = v[vi]
    for i, c in model.free_joints:
        quat = q[i + 3:i + 7]
        rate[i:i + 3] = quat_to_matrix(quat) @ v[c:c + 3]
        rate[i + 3:i + 7] = 0.5 * quat_multiply(quat, np.append(v[c + 3:c + 6], 0.0))
    return rate


def normalize_quaternions(model: Model, q: np.ndarray) -> np.ndarray:
    """q (or a batch) with every free joint's quaternion scaled to unit norm."""
    q = np.array(q, float)
    for i, _ in model.free_joints:
        q[..., i + 3:i + 7] /= np.linalg.norm(q[..., i + 3:i + 7], axis=-1, keepdims=True)
    return q


def dop853_solution(system: System, q0, v0, times, rtol: float = 1e-12, atol: float = 1e-12):
    """``(qs, vs)`` at ``times`` (from 0) by scipy's DOP853 on ``(q, v)`` with q's own rate.

    A free joint's quaternion is integrated as 4 numbers (``quaṫ = ½ quat ⊗ ω``), which keeps its
    norm exactly in the exact flow: DOP853 lets it drift at the tolerance (~1e-12), and the
    quaternion is renormalized wherever it is used (the dynamics, the output). No chart to re-centre:
    this holds for any rotation, where a chart ``q₀ ⊕ ξ`` is singular at |ξ_ω| = π.
    """
    model, nq = system.model, system.model.nq

    def rhs(_, y):
        q = normalize_quaternions(model, y[:nq])
        return np.concatenate([configuration_rate(model, q, y[nq:]), system.acceleration(q, y[nq:])])

    # imported here: every engine's worker imports this module (its schemes), and scipy.integrate adds
    # 0.3 s of CPU to each process's start while only simulate's ground truth calls it
    from scipy.integrate import solve_ivp

    times = np.asarray(times, float)
    sol = solve_ivp(rhs, (0.0, times[-1]), np.concatenate([q0, v0]), method="DOP853", t_eval=times,
                    rtol=rtol, atol=atol)
    if not sol.success:
        raise RuntimeError(f"DOP853 failed: {sol.message}")
    return normalize_quaternions(model, sol.y[:nq].T), sol.y[nq:].T
