"""Name the cause of a disagreement: compare what an engine imported with what the URDF says.

For each body (a movable joint's child link, with its fixed-jointed links fused in) the engine's
imported mass, centre of mass and inertia are compared with the reference's reading of the URDF.
The engine's own notes (what its adapter had to change) are causes too.
"""

from __future__ import annotations

import numpy as np

MASS_TOL, COM_TOL, INERTIA_TOL = 1e-9, 1e-9, 1e-9  # parameters are read from text: exact, or wrong
MAX_CAUSES = 4


def _body_causes(ref: dict, eng: dict, engine: str) -> list[str]:
    out = []
    for body, p in ref.items():
        e = eng.get(body)
        if e is None:
            out.append(f"{engine}: body {body!r} is missing from the imported model")
            continue
        m_ref, m_eng = p["mass"], e["mass"]
        if abs(m_eng - m_ref) > MASS_TOL * max(1.0, m_ref):
            hint = " (a link without <inertial> given mass: the URDF says massless)" if m_ref == 0 else ""
            out.append(f"{engine}: body {body!r} mass {m_eng:.6g} kg, URDF {m_ref:.6g} kg{hint}")
            continue
        if m_ref > 0:
            dc = float(np.abs(np.subtract(e["com"], p["com"])).max())
            if dc > COM_TOL:
                out.append(f"{engine}: body {body!r} centre of mass off by {dc:.2g} m")
            I_ref, I_eng = np.asarray(p["inertia"]), np.asarray(e["inertia"])
            # relative to the inertia about the body origin: I_C is recovered from it by subtracting
            # m |c|², which leaves rounding of ε m |c|² (icub's point masses have I_C ~ 1e-18)
            scale = np.abs(I_ref).max() + m_ref * float(np.dot(p["com"], p["com"]))
            dI = float(np.abs(I_eng - I_ref).max() / max(scale, 1e-300))
            if dI > INERTIA_TOL:
                off = np.abs(I_ref - np.diag(np.diag(I_ref))).max() / max(np.abs(I_ref).max(), 1e-12)
                hint = " (the URDF tensor has products of inertia: diagonalized?)" if off > 0 else ""
                out.append(f"{engine}: body {body!r} inertia differs by {dI:.2g} relative{hint}")
    return out


def diagnose(reference, result) -> list[str]:
    """Causes (sentences) for one engine's :class:`~harness.results.TaskResult` against the reference's."""
    engine = result.engine
    if engine == "reference":
        return []
    causes = [f"{engine}: {note}" for note in result.notes]
    ref_p, eng_p = reference.body_parameters, result.body_parameters
    if ref_p and eng_p:
        body = _body_causes(ref_p, eng_p, engine)
        if len(body) > MAX_CAUSES:
            body = body[:MAX_CAUSES] + [f"{engine}: … and {len(body) - MAX_CAUSES} more bodies differ"]
        causes += body
    elif result.body_parameters_error:
        causes.append(f"{engine}: imported parameters unavailable ({result.body_parameters_error})")
    return causes
