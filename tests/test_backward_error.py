"""Forward dynamics is compared by the normwise backward error (harness.quantities.BackwardError):
closed forms on a 2×2 mass matrix with cond(M) = 1e10, where a backward-stable solve passes it and
fails the error relative to ‖M q̈‖ alone, and a wrong mass fails both."""

from __future__ import annotations

import numpy as np

from harness.errors import BLOCK, max_row_sum, relative_error
from harness.quantities import QUANTITIES

FD = QUANTITIES["forward_dynamics"]
EPS = 1e-10  # M = diag(1, EPS): cond(M) = 1e10, ‖M‖∞ = 1


def _solve(M, b):
    """The exact solution of the 2×2 system ``M x = b`` by Cramer's rule (M symmetric)."""
    det = M[0, 0] * M[1, 1] - M[0, 1] ** 2
    return np.array([M[1, 1] * b[0] - M[0, 1] * b[1], M[0, 0] * b[1] - M[0, 1] * b[0]]) / det


def _errors(M, x_a, x_b):
    """``(normwise backward error, ‖M Δx‖ / ‖M x‖)`` of the two solutions, as the harness measures them."""
    a, b, Ms = x_a[None], x_b[None], M[None]
    new = FD.errors(a, b, {"mass_matrix": Ms})[1][0]
    old = relative_error(Ms[0] @ x_a, Ms[0] @ x_b)
    return new, old


def test_a_backward_stable_solve_along_the_stiff_direction_passes_and_failed_before():
    """x̂ solves (M + E) x̂ = b exactly, E a symmetric perturbation of ‖E‖∞/‖M‖∞ = 1e-16 (below the
    unit roundoff: what a backward-stable solver may make), b = (1, 1) putting x = (1, 1e10) along M's
    stiff direction: ‖M (x̂ - x)‖ = ‖E x̂‖ ≈ 1e-6, a millionth of ‖b‖ but 1e-16 of ‖M‖ ‖x‖ + ‖b‖."""
    M, b, delta = np.diag([1.0, EPS]), np.array([1.0, 1.0]), 1e-16
    E = np.array([[0.0, delta], [delta, 0.0]])
    x, x_hat = _solve(M, b), _solve(M + E, b)
    new, old = _errors(M, x, x_hat)
    eta = np.abs(E).sum(axis=1).max() / max_row_sum(M[None])[0]  # x's backward error 0, x̂'s at most this
    assert new <= eta < FD.tolerance
    assert old > 1e3 * FD.tolerance  # the measure before: x̂'s own rounding read as a disagreement


def test_a_wrong_mass_fails_both_measures():
    """The engine's M with its first mass 1.001 (a 1e-3 modelling difference), at a state b = (1, EPS)
    whose q̈ = (1, 1) is not along the stiff direction: both measures see about the 1e-3."""
    M, b = np.diag([1.0, EPS]), np.array([1.0, EPS])
    new, old = _errors(M, _solve(M, b), _solve(np.diag([1.001, EPS]), b))
    assert new > 1e5 * FD.tolerance and old > 1e5 * FD.tolerance


def test_the_norm_is_taken_in_blocks_equal_to_the_whole():
    """‖M‖∞ of a stack larger than errors.BLOCK (taken rows at a time) is numpy's induced ∞-norm."""
    rng = np.random.default_rng(0)
    M = rng.normal(size=(3, 1 + int(np.sqrt(BLOCK)), 1 + int(np.sqrt(BLOCK))))
    assert M.size > BLOCK
    np.testing.assert_array_equal(max_row_sum(M), np.linalg.norm(M, ord=np.inf, axis=(1, 2)))
