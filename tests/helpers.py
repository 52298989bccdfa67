"""The one comparison helper of the tests: what mismatched, where, and by how much."""

from __future__ import annotations

import numpy as np

from harness.errors import relative_error


def assert_close(actual, expected, tol: float, what: str, scale: float | None = None):
    """``max |actual - expected| / scale <= tol``; ``scale`` defaults to the larger magnitude of the two
    (:func:`harness.errors.relative_error`). The message names ``what``, the error, the tolerance and the
    worst entry with both values."""
    actual, expected = np.asarray(actual, float), np.asarray(expected, float)
    assert actual.shape == expected.shape, f"{what}: shape {actual.shape} != expected {expected.shape}"
    diff = np.abs(actual - expected)
    err = float(relative_error(actual, expected)) if scale is None else float(diff.max(initial=0.0)) / scale
    if not err <= tol:  # NaN fails too
        if actual.ndim == 0:
            raise AssertionError(f"{what}: {float(actual):.3e} vs expected {float(expected):.3e}: "
                                 f"error {err:.2e} > tolerance {tol:g}")
        where = np.unravel_index(int(np.nanargmax(diff)), diff.shape)
        raise AssertionError(f"{what}: error {err:.2e} > tolerance {tol:g}; worst at {tuple(int(i) for i in where)}: "
                             f"{float(actual[where]):.6e} vs expected {float(expected[where]):.6e}")


# quantity -> f(engine, q, v, a): the same call on an engine adapter and on the reference's
ENGINE_CALLS = {
    "mass_matrix": lambda e, q, v, a: e.mass_matrix(q),
    "bias": lambda e, q, v, a: e.bias(q, v),
    "gravity": lambda e, q, v, a: e.gravity(q),
    "inverse_dynamics": lambda e, q, v, a: e.inverse_dynamics(q, v, a),
    "link_poses": lambda e, q, v, a: np.array([e.link_poses(q)[link] for link in e.link_names]),
    "jacobian_world": lambda e, q, v, a: np.array([e.jacobian(q, link, "world") for link in e.link_names]),
    "jacobian_local": lambda e, q, v, a: np.array([e.jacobian(q, link, "local") for link in e.link_names]),
    "kinetic_energy": lambda e, q, v, a: e.kinetic_energy(q, v),
    "potential_energy": lambda e, q, v, a: e.potential_energy(q),
    "center_of_mass": lambda e, q, v, a: e.center_of_mass(q),
}
