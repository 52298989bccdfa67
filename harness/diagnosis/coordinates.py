"""Coordinates: the conventions an engine (or its adapter) can read a state in, tried one by one on the
reference until one reproduces the engine: joint columns swapped, the free-flyer's linear velocity in
world axes instead of the base's, the velocity-product terms dropped from the bias."""

from __future__ import annotations

import itertools

import numpy as np

from harness.quantities import QUANTITIES

from .findings import Finding
from .prove import Cause, predict, quantity_errors, within


def _probe(eng: dict, names) -> str | None:
    return next((k for k in names if k in eng), None)


def find_permutation(cause: Cause, states, eng: dict, leaf_links, ref_mass_matrix=None):
    """A swap of two joints' columns that reproduces the engine's kinematics (link positions, else
    Jacobians), or None."""
    name = _probe(eng, ("link_position", "jacobian"))
    model = cause.model
    if name is None or len(model.scalar_v) < 2:
        return None
    errs = quantity_errors(predict(cause, states, [name], leaf_links), eng)
    if within(errs):
        return None
    n = len(model.scalar_v)
    best = None
    for i, j in itertools.combinations(range(n), 2):
        perm = list(range(n)) if cause.perm is None else list(cause.perm)
        perm[i], perm[j] = perm[j], perm[i]
        trial = cause.with_(perm=tuple(perm))
        e = quantity_errors(predict(trial, states, [name], leaf_links), eng)[name]
        if e <= QUANTITIES[name].tolerance and (best is None or e < best[0]):
            best = (e, i, j, trial)
    if best is None:
        return None
    _, i, j, trial = best
    scalar = [jt for jt in model.joints if jt.type != "floating"]
    a, b = scalar[i].name, scalar[j].name
    return Finding("joint_order", f"joints {a!r} and {b!r} are swapped: the engine's column of {a!r} moves "
                   f"{b!r} and the other way round", joint=f"{a}, {b}", parameter="columns",
                   engine_value=[b, a], reference_value=[a, b], apply=lambda c: c.with_(perm=trial.perm))


def find_velocity_frame(cause: Cause, states, eng: dict, leaf_links, ref_mass_matrix=None):
    """The free flyer's linear velocity read in world axes (the engine's own convention, not converted):
    tried when it reproduces the Jacobians (else the mass matrix) better by 1000×, or within tolerance."""
    model = cause.model
    name = _probe(eng, ("jacobian", "mass_matrix"))
    if not model.floating_base or name is None:
        return None
    before = quantity_errors(predict(cause, states, [name], leaf_links), eng)[name]
    if before <= QUANTITIES[name].tolerance:
        return None
    trial = cause.with_(world_velocity=True)
    after = quantity_errors(predict(trial, states, [name], leaf_links), eng)[name]
    if not (after <= QUANTITIES[name].tolerance or after < 1e-3 * before):
        return None
    return Finding("velocity_frame", f"free flyer {model.joints[0].name!r}: linear velocity read in world "
                   "axes (the convention: the base frame); its force returned in world axes",
                   joint=model.joints[0].name, link=model.root_link, parameter="linear velocity frame",
                   engine_value="world", reference_value="base", apply=lambda c: c.with_(world_velocity=True))


def find_missing_velocity_terms(cause: Cause, states, eng: dict, leaf_links, ref_mass_matrix=None):
    """bias - gravity ≈ 0 in the engine while the reference's is not: Coriolis and centrifugal terms
    dropped."""
    if "bias" not in eng:
        return None
    pred = predict(cause, states, ["bias", "gravity"], leaf_links)
    g = np.asarray(eng["gravity"], float) if "gravity" in eng else pred["gravity"]
    c_eng, c_ref = np.asarray(eng["bias"], float) - g, pred["bias"] - pred["gravity"]
    size = np.abs(c_ref).max()
    if size == 0 or np.abs(c_eng).max() > 1e-6 * size:
        return None
    return Finding("missing_velocity_terms", f"the engine's bias has no velocity-product terms: bias - gravity "
                   f"is {np.abs(c_eng).max():.3g} where the reference's is {size:.4g} (Coriolis and centrifugal "
                   "forces dropped)", parameter="coriolis", engine_value=float(np.abs(c_eng).max()),
                   reference_value=float(size), apply=lambda c: c.with_(no_velocity_terms=True))
