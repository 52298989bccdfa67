"""What a diagnosis reports: findings (one cause each) and the per-engine verdict (issue 8, part 5)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

KINDS = ("mass", "com", "inertia", "armature", "damping", "friction", "gravity", "joint_axis", "joint_origin",
         "joint_order", "velocity_frame", "missing_velocity_terms", "lost_link", "default_inertia",
         "inertia_from_geometry", "inertia_without_geometry", "inertia_replaced", "inertia_zeroed",
         "inertia_diagonalized", "ignored_force", "mimic_constraint", "friction_constraint", "unknown")
VERDICTS = ("agree", "explained", "disagree", "failed", "refused")

# the quantities each kind of cause can change (a finding is explained when all of them are reproduced)
DYNAMICS = ("mass_matrix", "bias", "gravity", "inverse_dynamics", "forward_dynamics", "kinetic_energy",
            "potential_energy", "center_of_mass")
KINEMATICS = ("link_position", "link_orientation", "jacobian")
AFFECTS = {
    "armature": ("mass_matrix", "inverse_dynamics", "forward_dynamics"),
    "damping": ("bias", "inverse_dynamics", "forward_dynamics"),
    "friction": ("bias", "inverse_dynamics", "forward_dynamics"),
    "ignored_force": ("forward_dynamics",), "mimic_constraint": ("forward_dynamics",),
    "friction_constraint": ("forward_dynamics",),
    "gravity": ("gravity", "bias", "inverse_dynamics", "forward_dynamics", "potential_energy"),
    "missing_velocity_terms": ("bias", "inverse_dynamics", "forward_dynamics"),
    "velocity_frame": ("mass_matrix", "bias", "inverse_dynamics", "forward_dynamics", "jacobian"),
    "joint_axis": KINEMATICS + DYNAMICS, "joint_origin": KINEMATICS + DYNAMICS, "joint_order": KINEMATICS + DYNAMICS,
}


def _plain(x):
    """JSON-ready: arrays as (nested) lists of floats."""
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    return x


@dataclass
class Finding:
    """One cause: what differs (``kind``, ``link`` or ``joint``, ``parameter``), the engine's and the
    reference's value, ``size`` (the largest relative error it alone makes in any compared quantity,
    measured by removing it from the proven explanation), and ``explained``: applying it (with the
    other findings) to the reference reproduces the engine within tolerance."""

    kind: str
    message: str
    link: str | None = None
    joint: str | None = None
    parameter: str | None = None
    engine_value: object = None
    reference_value: object = None
    size: float = 0.0
    explained: bool = False
    apply: Callable | None = field(default=None, repr=False, compare=False)  # Cause -> Cause

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"unknown finding kind {self.kind!r}; valid: {', '.join(KINDS)}")

    def to_json(self) -> dict:
        return {"kind": self.kind, "link": self.link, "joint": self.joint, "parameter": self.parameter,
                "engine_value": _plain(self.engine_value), "reference_value": _plain(self.reference_value),
                "size": float(self.size), "explained": bool(self.explained), "message": self.message}


@dataclass
class EngineDiagnosis:
    """One engine against the reference on one robot and mode."""

    engine: str
    verdict: str
    findings: list[Finding] = field(default_factory=list)
    quantities: dict[str, dict] = field(default_factory=dict)  # name -> {"error", "tolerance", "verdict"}
    residual: dict[str, float] = field(default_factory=dict)  # name -> error with every finding applied
    expected: bool = False
    reason: str | None = None  # why a failed or refused engine produced nothing

    def __post_init__(self):
        if self.verdict not in VERDICTS:
            raise ValueError(f"unknown verdict {self.verdict!r}; valid: {', '.join(VERDICTS)}")

    def to_json(self) -> dict:
        out = {"verdict": self.verdict, "expected": self.expected,
               "findings": [f.to_json() for f in self.findings],
               "quantities": {k: {"error": float(v["error"]), "tolerance": float(v["tolerance"]),
                                  "verdict": v["verdict"]} for k, v in self.quantities.items()},
               "residual": {k: float(v) for k, v in self.residual.items()}}
        if self.reason is not None:
            out["reason"] = self.reason
        return out


def relative(e, r) -> str:
    """``(+1.00 %)``: the relative change of ``e`` from ``r`` (three significant digits below 0.01 %)."""
    if r == 0:
        return "(URDF: 0)" if e != 0 else ""
    pct = (e - r) / abs(r) * 100
    return f"({pct:+.2f} %)" if abs(pct) >= 0.01 else f"({pct:+.3g} %)"


def digits(e, r) -> int:
    """Significant digits that show the difference of two numbers: 6, or more for a smaller change."""
    d = abs(e - r) / max(abs(e), abs(r), 1e-300)
    return 6 if d == 0 or d >= 1e-4 else min(17, int(np.ceil(-np.log10(d))) + 3)


def vector(x, d: int = 6) -> str:
    """``(a, b, c)`` to ``d`` significant digits; components below 1e-9 of the largest shown as 0."""
    x = np.asarray(x, float).ravel()
    x = np.where(np.abs(x) <= 1e-9 * np.abs(x).max(initial=0.0), 0.0, x)
    return "(" + ", ".join(f"{v:.{d}g}" for v in x) + ")"
