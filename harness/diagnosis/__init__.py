"""Diagnosis: name the engine, the body or joint, the parameter and its value behind a disagreement
with the reference, and prove it by re-running the reference with the cause applied (issue 8).

Data in, data out: :func:`diagnose_engine` takes the sampled states, the reference's and one engine's
results (the worker's arrays) and what the engine says about itself, and returns an
:class:`EngineDiagnosis` whose ``to_json()`` is the per-engine entry of ``summary.json``.

Causes are searched in the order that keeps each step's evidence clean: coordinate conventions (a
swapped joint pair, the free-flyer velocity frame), kinematics (joint origins and axes, root first),
gravity, dropped velocity terms, then the inertial parameters (the engine's imported ones, or
identified from its outputs) and the joint terms (armature, damping, friction). Every cause is a
change to the reference (:class:`~harness.diagnosis.prove.Cause`); all of them applied give the
residual, and each one's size is what it alone changes in the results.

With ``cache_dir`` (the run's task cache), a diagnosis is stored under ``diagnosis/`` there, named by
a hash of everything it is computed from (the URDF, the states, both engines' arrays, the imported
parameters, the notes, the known traits and the code of the diagnosis and the reference), and read
back instead of searched again: a report rerun on cached tasks repeats no search.
"""

from __future__ import annotations

import functools
import hashlib
import json
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from harness.quantities import QUANTITIES, errors
from harness.results import write_atomic

from .coordinates import find_missing_velocity_terms, find_permutation, find_velocity_frame
from .findings import AFFECTS, DYNAMICS, KINDS, EngineDiagnosis, Finding, vector
from .kinematics import localize
from .parameters import (ROWS, compare_bodies, fit_gravity, identify, identify_forward_terms, urdf_joint_dynamics,
                         urdf_links)
from .prove import Cause, predict, quantity_errors, within

__all__ = ["KINDS", "EngineDiagnosis", "Finding", "diagnose_engine"]


def _gravity_finding(model, g) -> Finding:
    g0 = model.gravity
    rel = (np.linalg.norm(g) - np.linalg.norm(g0)) / np.linalg.norm(g0) * 100
    return Finding("gravity", f"gravity {vector(g, 7)} m/s² vs {vector(g0, 7)} "
                   f"({rel:+.3g} % in magnitude)", parameter="gravity", engine_value=np.asarray(g),
                   reference_value=g0, apply=lambda c: c.with_(model=replace(c.model, gravity=np.asarray(g))))


def _fold(cause: Cause, findings) -> Cause:
    for f in findings:
        cause = f.apply(cause)
    return cause


@functools.cache  # read once a process (the code does not change under a run)
def _code() -> bytes:
    here = Path(__file__).parent
    src = [*here.glob("*.py"), here.parent / "quantities.py", *(here.parent.parent / "reference").glob("*.py")]
    return "".join(p.read_text() for p in sorted(src)).encode()


def _digest(h, x) -> None:
    """Feed ``x`` (arrays, dicts, lists, scalars, strings) into the hash ``h``, arrays by their bytes; a
    (nested) list of numbers as the array it makes, whole (element by element, the imported parameters'
    lists were 58k calls, 1.1 s of a default report's 125 diagnoses)."""
    if isinstance(x, dict):
        for k in sorted(x, key=str):
            h.update(str(k).encode())
            _digest(h, x[k])
    elif isinstance(x, (list, tuple)):
        h.update(b"[%d" % len(x))
        numbers = _numeric(x)
        if numbers is not None:
            _digest(h, numbers)
            return
        for v in x:
            _digest(h, v)
    elif isinstance(x, np.ndarray) or isinstance(x, (float, int, np.floating, np.integer)):
        a = np.ascontiguousarray(x)
        h.update(b"%s%r" % (a.dtype.str.encode(), a.shape) + a.tobytes())  # str(a.dtype): 11 µs a number
    else:
        h.update(repr(x).encode())


def _numeric(x: list | tuple) -> np.ndarray | None:
    """The array of a (nested) list of numbers (booleans, integers or floats, rectangular), else None."""
    try:
        a = np.asarray(x)
    except ValueError:  # ragged
        return None
    return a if a.dtype.kind in "biuf" else None


def _cache_path(cache_dir, model, urdf_path, engine, states, ref, eng, body_parameters, notes, known) -> Path:
    h = hashlib.sha1(_code())
    try:
        h.update(Path(urdf_path).read_bytes())
    except OSError:
        h.update(str(urdf_path).encode())
    _digest(h, [engine, model.nq, model.nv, states, ref, eng, body_parameters or {}, list(notes), known])
    return Path(cache_dir) / "diagnosis" / f"{Path(str(urdf_path)).stem}__{engine}__{h.hexdigest()[:16]}.json"


def _from_json(engine: str, data: dict) -> EngineDiagnosis:
    """An :class:`EngineDiagnosis` as :meth:`~EngineDiagnosis.to_json` wrote it (its findings without
    ``apply``: a stored diagnosis is read, never proven again)."""
    fields = ("kind", "message", "link", "joint", "parameter", "engine_value", "reference_value", "size", "explained")
    return EngineDiagnosis(engine, data["verdict"], [Finding(**{k: f[k] for k in fields}) for f in data["findings"]],
                           data["quantities"], data["residual"], data["expected"], data.get("reason"))


def diagnose_engine(model, urdf_path, engine, states, ref, eng, body_parameters=None, notes=(),
                    known_traits=None, status=None, cache_dir=None) -> EngineDiagnosis:
    """One engine against the reference (see the module docstring; arrays in the worker's layout);
    with ``cache_dir``, read from there when it was computed before, else computed and stored there."""
    if status is not None:
        return EngineDiagnosis(engine, status[0], reason=status[1])
    if cache_dir is None:
        return _diagnose(model, urdf_path, engine, states, ref, eng, body_parameters, notes, known_traits)
    path = _cache_path(cache_dir, model, urdf_path, engine, states, ref, eng, body_parameters, notes,
                       dict(known_traits or {}))
    if path.is_file():
        try:
            return _from_json(engine, json.loads(path.read_text()))
        except (ValueError, KeyError, TypeError) as exc:
            print(f"warning: the stored diagnosis {path} is unreadable ({exc}); computing it again", file=sys.stderr)
    found = _diagnose(model, urdf_path, engine, states, ref, eng, body_parameters, notes, known_traits)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(str(path), json.dumps(found.to_json()).encode())
    return found


def _diagnose(model, urdf_path, engine, states, ref, eng, body_parameters, notes, known_traits) -> EngineDiagnosis:
    known = dict(known_traits or {})
    states = {k: np.asarray(states[k], float) for k in ("q", "v", "a", "tau")}
    names = [k for k in QUANTITIES if k in ref and k in eng and np.shape(ref[k]) == np.shape(eng[k])]
    eng = {k: np.asarray(eng[k], float) for k in names}
    M_ref = ref.get("mass_matrix")
    before = {k: float(errors(k, np.asarray(ref[k]), eng[k], M_ref)[1].max()) for k in names}
    tol = {k: QUANTITIES[k].tolerance for k in names}
    if all(before[k] <= tol[k] for k in names):
        quantities = {k: {"error": before[k], "tolerance": tol[k], "verdict": "agree"} for k in names}
        return EngineDiagnosis(engine, "agree", [], quantities, dict(before), expected=True)
    leaf = model.leaf_links
    links = urdf_links(urdf_path)
    findings: list[Finding] = []
    cause = Cause(model)
    leftover: dict[str, float] = {}  # the generalized force forward dynamics has and no finding is, per joint

    def add(f):
        nonlocal cause
        if f is not None:
            findings.append(f)
            cause = f.apply(cause)

    add(find_permutation(cause, states, eng, leaf, M_ref))
    add(find_velocity_frame(cause, states, eng, leaf, M_ref))
    cause, kin = localize(cause, states, eng, leaf)
    findings += kin
    if "gravity" in eng and not within(quantity_errors(predict(cause, states, ["gravity"], leaf), eng)):
        g = fit_gravity(cause, states, eng, leaf)
        if g is not None and np.abs(g - cause.model.gravity).max() > 0:
            add(_gravity_finding(cause.model, g))
    add(find_missing_velocity_terms(cause, states, eng, leaf, M_ref))
    if body_parameters:
        for f in compare_bodies(cause.model, links, body_parameters):
            add(f)
    rows = [k for k in ROWS if k in eng]
    if rows and not within(quantity_errors(predict(cause, states, rows, leaf), eng, M_ref)):
        cause, found = identify(cause, states, {k: eng[k] for k in rows}, links, leaf,
                                bodies=not body_parameters, ref_mass_matrix=M_ref)
        findings += found
    if "forward_dynamics" in eng and not within(quantity_errors(predict(cause, states, ["forward_dynamics"], leaf),
                                                                 eng, M_ref)):
        found, leftover = identify_forward_terms(cause, states, eng, leaf, M_ref, urdf_joint_dynamics(urdf_path))
        for f in found:
            add(f)
    # the proof: every finding applied to the reference, run again; each finding's size is what
    # removing it alone changes
    prefixes = [Cause(model)]  # the first i findings applied, for each i: each "without" starts from one
    for f in findings:
        prefixes.append(f.apply(prefixes[-1]))
    final = predict(prefixes[-1], states, names, leaf)
    residual = quantity_errors(final, eng, M_ref)
    size = lambda k, y: float(errors(k, y, final[k], M_ref)[1].max())  # noqa: E731
    unchanged = functools.cache(lambda k: size(k, final[k]))  # a quantity the finding does not touch: final's own
    for i, f in enumerate(findings):
        without = predict(_fold(prefixes[i], findings[i + 1:]), states, names, leaf, like=(prefixes[-1], final))
        f.size = max(unchanged(k) if without[k] is final[k] else size(k, without[k]) for k in names)
        touched = [k for k in AFFECTS.get(f.kind, DYNAMICS) if k in names]
        f.explained = all(residual[k] <= tol[k] for k in touched)
    said = f" (the adapter's notes: {'; '.join(notes)})" if notes else ""
    where = ("; the engine's generalized force M q̈ - τ + b that no finding accounts for lies on " +
             ", ".join(f"{j} (up to {f:.3g})" for j, f in sorted(leftover.items(), key=lambda t: -t[1])) +
             " alone") if leftover else ""
    for k in names:
        if residual[k] > tol[k]:
            findings.append(Finding("unknown", f"{k}: {residual[k]:.3g} left unexplained (tolerance {tol[k]:g}; "
                                    f"{before[k]:.3g} before the findings)"
                                    f"{where if k == 'forward_dynamics' else ''}{said}", parameter=k,
                                    size=residual[k]))
    findings.sort(key=lambda f: -f.size)  # largest first, what is left unexplained among them
    quantities = {k: {"error": before[k], "tolerance": tol[k],
                      "verdict": "agree" if before[k] <= tol[k] else
                      ("explained" if residual[k] <= tol[k] else "disagree")} for k in names}
    verdict = "disagree" if any(q["verdict"] == "disagree" for q in quantities.values()) else "explained"
    expected = verdict == "explained" and all(f.kind in known for f in findings)
    return EngineDiagnosis(engine, verdict, findings, quantities, residual, expected=expected)
