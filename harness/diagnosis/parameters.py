"""Inertial and joint parameters: the engine's (read from its importer, or identified from its outputs)
against the URDF's, each difference classified and turned into a cause that can be applied.

Identification uses that the dynamics are linear in each body's ten standard parameters
``π = (m, h = m c, I_O)`` (Atkeson, An, Hollerbach 1986: ``τ = Y(q, q̇, q̈) π``) and in the joint terms
(armature ``M + diag(a)``, damping ``b + D q̇``, friction ``b + F sign(q̇)``). The columns of ``Y`` are
differences of two reference runs whose parameters differ by a unit step (exact, by linearity).
A greedy least-squares pursuit picks, one at a time, the body or joint parameter group that best
explains what is left of the engine's difference; inside a group only the combinations the data
identifies are fitted (least squares by SVD, minimum norm).
"""

from __future__ import annotations

import functools
import itertools
from dataclasses import replace

import numpy as np
from lxml import etree

from harness.quantities import QUANTITIES, rotation_angle
from reference.spatial import axis_angle_matrix, inertia_parts, motion_transform, skew, spatial_inertia

from .findings import Finding, digits, relative, vector
from .prove import Cause, predict, quantity_errors, v_permutation, within

ROWS = ("mass_matrix", "gravity", "bias", "inverse_dynamics")
DENSITY = 1000.0  # kg/m³: the solid sphere Drake replaces an inertia with
# m: the cube whose inertia PyBullet (default flags) gives a link without collision geometry: an empty
# btCompoundShape's bounding box is its 1 mm collision margin on each side (BulletUrdfImporter.cpp's
# gUrdfDefaultCollisionMargin; btCompoundShape::getAabb, calculateLocalInertia)
EMPTY_SHAPE_SIDE = 0.002


# ------------------------------------------------------------------------------------- the URDF's links

def rpy_to_matrix(rpy) -> np.ndarray:
    """URDF ``rpy``: ``R = R_z(yaw) R_y(pitch) R_x(roll)``."""
    e = np.eye(3)
    return axis_angle_matrix(e[2], rpy[2]) @ axis_angle_matrix(e[1], rpy[1]) @ axis_angle_matrix(e[0], rpy[0])


def urdf_links(urdf_path) -> dict[str, dict]:
    """Per link: ``inertial`` (has the element), ``mass``, ``origin`` (4×4 inertial frame),
    ``inertia`` (3×3 in the inertial frame), ``collision`` (has collision geometry)."""
    out = {}
    for link in etree.parse(str(urdf_path)).getroot().iter("link"):
        el = link.find("inertial")
        info = {"inertial": el is not None, "mass": 0.0, "origin": np.eye(4), "inertia": np.zeros((3, 3)),
                "collision": link.find("collision") is not None}
        if el is not None:
            m = el.find("mass")
            info["mass"] = float(m.get("value", 0)) if m is not None else 0.0
            o = el.find("origin")
            if o is not None:
                info["origin"][:3, :3] = rpy_to_matrix(np.array(o.get("rpy", "0 0 0").split(), float))
                info["origin"][:3, 3] = np.array(o.get("xyz", "0 0 0").split(), float)
            i = el.find("inertia")
            if i is not None:
                g = {k: float(i.get(k, 0)) for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")}
                info["inertia"] = np.array([[g["ixx"], g["ixy"], g["ixz"]], [g["ixy"], g["iyy"], g["iyz"]],
                                            [g["ixz"], g["iyz"], g["izz"]]])
        out[link.get("name")] = info
    return out


def urdf_joint_dynamics(urdf_path) -> dict[str, dict]:
    """Per joint with a ``<dynamics>`` element: its ``damping`` and ``friction`` (0 where unset)."""
    return {j.get("name"): {k: float(d.get(k, 0)) for k in ("damping", "friction")}
            for j in etree.parse(str(urdf_path)).getroot().iter("joint") if (d := j.find("dynamics")) is not None}


def fused_links(model, body: int) -> list[str]:
    """The links welded to ``body`` by fixed joints (not its own link), in URDF order."""
    own = model.joints[body].child_link
    return [name for name, (b, _) in model.links.items() if b == body and name != own]


def link_inertia_in_body(model, link: str, info: dict) -> np.ndarray:
    """The 6×6 spatial inertia of one URDF link about its body's origin, body axes (read-only: it is
    kept, by the bytes of what it is computed from, for the next call that asks it, see :func:`_link_inertia`)."""
    return _link_inertia(_bytes(model.links[link][1]), float(info["mass"]), _bytes(info["origin"]),
                         _bytes(info["inertia"]))


def _bytes(x) -> bytes:
    return np.ascontiguousarray(x, dtype=float).tobytes()


@functools.lru_cache(maxsize=4096)
def _link_inertia(T_bl: bytes, mass: float, origin: bytes, inertia: bytes) -> np.ndarray:
    """:func:`link_inertia_in_body` from its inputs' bytes (the 4×4 link pose in its body, the mass, the
    4×4 inertial frame and the 3×3 tensor), computed once: a default report's diagnosis asked 16172
    of them, mostly the same few links' again (the other links of a body, each time one is set)."""
    T_bl, origin, inertia = (np.frombuffer(x).reshape(n, n) for x, n in ((T_bl, 4), (origin, 4), (inertia, 3)))
    R, c = origin[:3, :3], origin[:3, 3]
    I_link = spatial_inertia(mass, c, R @ inertia @ R.T)
    X = motion_transform(T_bl[:3, :3], T_bl[:3, 3])
    out = X.T @ I_link @ X
    out.setflags(write=False)  # shared by every caller
    return out


# ------------------------------------------------------------------------ bodies as (m, c, I_C) and π

def body_parts(model, b: int):
    return float(model.body_mass[b]), model.body_com[b].copy(), model.body_inertia_com[b].copy()


def set_body_inertia(cause: Cause, b: int, spatial: np.ndarray) -> Cause:
    inertias = cause.model.body_inertia.copy()
    inertias[b] = spatial
    return cause.with_(model=cause.model.with_body_inertia(inertias))


SYM = [(0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2)]


def unit_inertia(k: int) -> np.ndarray:
    """The 6×6 spatial inertia of the k-th standard parameter (m, h_x, h_y, h_z, I_xx, …, I_yz) at 1."""
    E = np.zeros((6, 6))
    if k == 0:
        E[3:, 3:] = np.eye(3)
    elif k <= 3:
        h = np.eye(3)[k - 1]
        E[:3, 3:], E[3:, :3] = skew(h), skew(h).T
    else:
        i, j = SYM[k - 4]
        E[i, j] = E[j, i] = 1.0
    return E


def directions(m: float, c: np.ndarray) -> dict[str, np.ndarray]:
    """dπ (10 × k) of a mass change (c, I_C kept), of a com shift (m, I_C kept), of an I_C change."""
    d_mass = np.zeros((10, 1))
    d_mass[0, 0], d_mass[1:4, 0] = 1.0, c
    P = np.dot(c, c) * np.eye(3) - np.outer(c, c)
    d_com, d_I = np.zeros((10, 3)), np.zeros((10, 6))
    for i in range(3):
        e = np.eye(3)[i]
        d_com[1 + i, i] = m
        dP = m * (2 * c[i] * np.eye(3) - np.outer(e, c) - np.outer(c, e))
        d_com[4:, i] = [dP[a, b] for a, b in SYM]
    for k in range(6):
        d_I[4 + k, k] = 1.0
    for k, (a, b) in enumerate(SYM):
        d_mass[4 + k, 0] = P[a, b]
    return {"mass": d_mass, "com": d_com, "inertia": d_I}


# ----------------------------------------------------------------------- classifying one body's change

def sphere(mass: float) -> tuple[float, float]:
    """``(radius, moment)`` of a solid sphere of ``mass`` at :data:`DENSITY`: ``2/5 m r²`` about any axis."""
    r = (3 * mass / (4 * np.pi * DENSITY)) ** (1 / 3)
    return r, 0.4 * mass * r * r


def _eig(I):
    w, V = np.linalg.eigh(I)
    return w, V


def _axes_angle(Va, Vb) -> float:
    """The angle (rad) of the rotation taking the principal axes ``Vb`` (columns, by moment) to ``Va``."""
    dots = np.sum(Va * Vb, axis=0)
    Va = Va * np.where(dots < 0, -1.0, 1.0)
    if np.linalg.det(Va) * np.linalg.det(Vb) < 0:  # keep both right-handed: flip the least aligned axis
        Va[:, np.argmin(np.abs(dots))] *= -1
    return float(rotation_angle(Va[None], Vb[None])[0])


def _rest(model, links, b, link) -> np.ndarray:
    """The URDF's spatial inertia (body frame) of body ``b``'s links other than ``link``."""
    others = [k for k in [model.joints[b].child_link] + fused_links(model, b) if k != link and k in links]
    return sum((link_inertia_in_body(model, k, links[k]) for k in others), np.zeros((6, 6)))


def level_parts(model, links, b, link, S) -> tuple:
    """``(mass, com, inertia)`` within the body spatial inertia ``S``: of the whole body (``link`` None:
    com in the body frame, inertia about it in body axes) or of one of its links, the others taken as the
    URDF has them (com in the link frame, inertia in the link's inertial frame); com and inertia
    read-only (kept for the next call with the same inputs, see :func:`_parts`)."""
    if link is None:
        return _parts(_bytes(S), None, None)
    return _parts(_bytes(S - _rest(model, links, b, link)), _bytes(model.links[link][1]), _bytes(links[link]["origin"]))


@functools.lru_cache(maxsize=4096)
def _parts(S: bytes, T_bl: bytes | None, origin: bytes | None) -> tuple:
    """:func:`level_parts` from the bytes of the spatial inertia it splits (the link's share: the body's
    less the other links'), the link's 4×4 pose in the body and its 4×4 inertial frame (None, None: the
    body's own), computed once: the default report's diagnosis asked 6914, a finding's cause applied in
    each proof that keeps it (and the URDF's bodies, one robot's for every engine) the same again."""
    S = np.frombuffer(S).reshape(6, 6)
    if T_bl is None:
        m, c, I = inertia_parts(S)
    else:
        T_lb = np.linalg.inv(np.frombuffer(T_bl).reshape(4, 4))
        X = motion_transform(T_lb[:3, :3], T_lb[:3, 3])  # body -> link coordinates
        m, c, I = inertia_parts(X.T @ S @ X)
        R = np.frombuffer(origin).reshape(4, 4)[:3, :3]
        I = R.T @ I @ R
    for x in (c, I):
        x.setflags(write=False)  # shared by every caller
    return float(m), c, I


def set_part(cause: Cause, links, b, link, mass=None, com=None, inertia=None) -> Cause:
    """``cause`` with the mass, com or inertia of body ``b`` (``link`` None) or of one of its links set."""
    model = cause.model
    m, c, I = level_parts(model, links, b, link, model.body_inertia[b])
    m, c, I = (m if mass is None else mass), (c if com is None else np.asarray(com, float)), \
        (I if inertia is None else np.asarray(inertia, float))
    if link is None:
        return set_body_inertia(cause, b, spatial_inertia(m, c, I))
    origin = links[link]["origin"].copy()
    origin[:3, 3] = c
    mine = link_inertia_in_body(model, link, {"mass": m, "origin": origin, "inertia": I})
    return set_body_inertia(cause, b, _rest(model, links, b, link) + mine)


def _differences(ref: tuple, eng: tuple, mass_scale: float, precision: float) -> dict:
    """The relative size of each parameter's change above ``precision`` (how exactly they are known)."""
    (m_r, c_r, I_r), (m_e, c_e, I_e) = ref, eng
    out = {}
    if abs(m_e - m_r) > precision * mass_scale:
        out["mass"] = abs(m_e - m_r) / mass_scale
    if max(m_r, m_e) > 0 and np.abs(c_e - c_r).max() > precision * max(1.0, np.abs(c_r).max()):
        out["com"] = float(np.abs(c_e - c_r).max())
    scale = np.abs(I_r).max() + m_r * float(np.dot(c_r, c_r))
    if scale == 0:  # the URDF states no rotational inertia here (talos' massless sensor frames): the engine's
        # own is the scale, not 1e-300 ("differs by 4.33e+295 relative" on talos_reduced's wrist_left_ft_link)
        scale = np.abs(I_e).max() + m_e * float(np.dot(c_e, c_e))
    dI = float(np.abs(I_e - I_r).max() / max(scale, 1e-300))
    if max(m_r, m_e) > 0 and dI > max(precision, 1e-11):
        out["inertia"] = dI
    return out


def classify_body(model, links: dict, b: int, eng: tuple, total_mass: float, note: str = "",
                  precision: float = 1e-12, zeroed_search: bool = True, parts: dict | None = None) -> list[Finding]:
    """Findings for body ``b`` whose engine parameters are ``eng = (mass, com, inertia about com)``.

    Every check is made (mass, centre of mass, inertia), one finding per parameter that differs, each
    applicable on its own; links without ``<inertial>`` given 1 kg and a fused link's mass lost are
    named as such (the URDF says which links the body is made of). In a body of several links, the
    change is put on the link that explains it with the fewest parameters; or, given the engine's own
    links (``parts``: ``link_names``, ``link_mass``, ``link_com``, ``link_inertia``, an engine that keeps
    welded links apart), a tensor change is named link by link (:func:`_link_inertias`)."""
    name = model.joints[b].child_link
    m_r, c_r, _ = body_parts(model, b)
    m_e, c_e, I_e = float(eng[0]), np.asarray(eng[1], float), np.asarray(eng[2], float)
    S_r, S_e = model.body_inertia[b], spatial_inertia(m_e, c_e, I_e)
    whole = lambda cause: set_body_inertia(cause, b, S_e)  # noqa: E731
    dm = m_e - m_r
    given = _defaulted(model, b, links, m_e, c_e, m_r, c_r)
    if given:
        return [Finding("default_inertia", f"body {name!r}: massless link(s) {', '.join(given)} given 1 kg and a "
                        f"unit inertia each: mass {m_e:#.6g} kg vs URDF {m_r:#.6g} kg (the URDF says massless){note}",
                        link=given[0] if len(given) == 1 else name, parameter="mass", engine_value=m_e,
                        reference_value=m_r, apply=whole)]
    for child in fused_links(model, b):
        mc = links.get(child, {}).get("mass", 0.0)
        if mc > 0 and abs(dm + mc) < 1e-9 * max(1.0, m_r):
            return [Finding("lost_link", f"body {name!r}: the fixed-joint child link {child!r} ({mc:#.6g} kg) is "
                            f"lost: mass {m_e:#.6g} kg vs URDF {m_r:#.6g} kg{note}", link=child, parameter="mass",
                            engine_value=m_e, reference_value=m_r, apply=whole)]
    massive = [k for k in [name] + fused_links(model, b) if links.get(k, {}).get("mass", 0.0) > 0]
    levels = massive + [None]  # a link's share (com in its frame, tensor in its inertial frame), or the body
    atol = 1e-12 * np.abs(S_r[:3, :3]).max()  # what extracting a link's share from its body rounds to
    options = []
    for rank, level in enumerate(levels):
        ref, mine = level_parts(model, links, b, level, S_r), level_parts(model, links, b, level, S_e)
        if mine[0] < -1e-12 * max(m_r, 1e-300):
            continue
        diff = _differences(ref, mine, max(ref[0], 1e-6 * total_mass, 1e-300), precision)
        where = f"body {name!r}" if level is None or level == name else f"link {level!r} (body {name!r})"
        label = name if level is None else level
        inertia = None
        if "inertia" in diff:
            info = links.get(label, {}) if level is not None else {}
            inertia = _inertia_finding(where, label, info, mine[2], ref[2], diff["inertia"], mine[0], note, atol,
                                       lambda cause, level=level, I=mine[2]: set_part(cause, links, b, level, inertia=I))
        # the fewest parameters changed, a link before the body, the smallest change, the body's own link
        options.append(((len(diff), level is None, diff.get("inertia", 0.0), rank),
                        level, diff, ref, mine, where, label, inertia))
    _, level, diff, (m0, c0, I0), (m1, c1, I1), where, label, inertia = min(options, key=lambda o: o[0])
    if parts is not None and len(parts["link_names"]) > 1 and set(diff) == {"inertia"}:
        found = _link_inertias(model, links, b, parts, note, precision)
        if found:
            return found
    if zeroed_search and inertia is not None and inertia.kind in ("inertia", "inertia_diagonalized") \
            and set(diff) == {"inertia"} and len(massive) > 1:
        replaced = _replaced_links(model, links, b, massive, S_e, total_mass, note, precision)
        # a recognized tensor (diagonalized) gives way only to replacements that leave nothing else
        if replaced and (inertia.kind == "inertia" or all(f.kind in REPLACED for f in replaced)):
            return replaced
    out: list[Finding] = []
    if "mass" in diff:
        d = digits(m1, m0)
        out.append(Finding("mass", f"{where} mass {m1:#.{d}g} kg vs URDF {m0:#.{d}g} kg {relative(m1, m0)}{note}",
                           link=label, parameter="mass", engine_value=m1, reference_value=m0,
                           apply=lambda cause: set_part(cause, links, b, level, mass=m1)))
    if "com" in diff:
        dc = c1 - c0
        out.append(Finding("com", f"{where} centre of mass {vector(c1, 6)} m vs URDF {vector(c0, 6)} m: off by "
                           f"{vector(dc, 3)} m ({np.linalg.norm(dc) * 1e3:.3g} mm, link axes){note}", link=label,
                           parameter="com", engine_value=c1, reference_value=c0,
                           apply=lambda cause: set_part(cause, links, b, level, com=c1)))
    if inertia is not None:
        out.append(inertia)
    return out


REPLACED = ("inertia_replaced", "inertia_zeroed")


def _link_inertias(model, links, b, parts: dict, note, precision) -> list[Finding]:
    """Body ``b``'s tensor change link by link, from the engine's own links (``parts``, see
    :func:`classify_body`): one finding per link whose tensor (in the URDF's inertial frame) differs, each
    applied as its own change of the body (a massless link's tensor too: PyBullet computes none, so
    bolt's feet, 0 kg with 5.7e-7 kg m² in the URDF, have zero); [] unless every massive link has the
    URDF's mass and centre of mass. Taking the other links as the URDF has them instead puts their
    changes on one link (PyBullet as loaded on panda_link7 with panda_hand, both tensors from their
    collision geometry: principal moments (-0.000342, 0.0034, 0.0036) kg m², a negative one)."""
    name = model.joints[b].child_link
    out = []
    for k, m_e, c_e, I_e in zip(parts["link_names"], parts["link_mass"], parts["link_com"], parts["link_inertia"]):
        info = links.get(k)
        if info is None:
            return []
        m_e, m_r, I_r = float(m_e), info["mass"], info["inertia"]
        R, c_r = info["origin"][:3, :3], info["origin"][:3, 3]
        local = R.T @ np.asarray(I_e, float) @ R
        diff = _differences((m_r, c_r, I_r), (m_e, np.asarray(c_e, float), local), max(m_r, 1e-300), precision)
        if set(diff) - {"inertia"}:
            return []
        gap = np.abs(local - I_r).max()
        if max(m_e, m_r) == 0 and gap > precision * np.abs(I_r).max():  # a massless link's tensor (bolt's feet)
            diff = {"inertia": float(gap / max(np.abs(I_r).max(), 1e-300))}
        if diff:
            mine = dict(info, inertia=local)
            delta = link_inertia_in_body(model, k, mine) - link_inertia_in_body(model, k, info)
            where = f"body {name!r}" if k == name else f"link {k!r} (body {name!r})"
            out.append(_inertia_finding(where, k, info, local, info["inertia"], diff["inertia"], m_e, note, 0.0,
                                        lambda c, delta=delta: set_body_inertia(c, b, c.model.body_inertia[b] + delta)))
    return out


def _replaced_links(model, links, b, massive, S_e, total_mass, note, precision) -> list[Finding]:
    """Some of a body's links with their tensors replaced, each by a solid sphere of the link's mass
    (:data:`DENSITY`: Drake, for a tensor it finds invalid) or by zero (PyBullet, for one breaking the
    triangle inequality), and what is left a recognizable change of another link (or nothing); []
    otherwise. Tried first: every link whose URDF tensor no rigid body has (the triangle inequality
    broken), all replaced alike; then the links one at a time, the replacement that brings the body's
    tensor closest to the engine's first (searching every subset instead grows as n!)."""
    name = model.joints[b].child_link
    gap = lambda cause: np.linalg.norm(S_e - cause.model.body_inertia[b])  # noqa: E731
    candidates = {"inertia_replaced": lambda link: sphere(links[link]["mass"])[1] * np.eye(3),
                  "inertia_zeroed": lambda link: np.zeros((3, 3))}

    def replaced(chosen):  # (cause, links as the engine has them, [(link, kind, I, delta)])
        cause, current, out = Cause(model), dict(links), []
        for link, kind in chosen:
            I = candidates[kind](link)
            delta = link_inertia_in_body(model, link, dict(links[link], inertia=I)) - link_inertia_in_body(model, link, links[link])
            cause = set_body_inertia(cause, b, cause.model.body_inertia[b] + delta)
            current[link] = dict(current[link], inertia=I)
            out.append((link, kind, I, delta))
        return cause, current, out

    def explained(chosen):
        cause, current, parts = replaced(chosen)
        rest = classify_body(cause.model, current, b, inertia_parts(S_e), total_mass, note, precision,
                             zeroed_search=False)
        if any(f.kind in ("inertia", "mass", "com") for f in rest):
            return []
        return [_replaced_finding(name, link, kind, I, links[link], note,
                                  lambda c, delta=delta: set_body_inertia(c, b, c.model.body_inertia[b] + delta))
                for link, kind, I, delta in parts] + rest

    invalid = [k for k in massive if _breaks_triangle(links[k]["inertia"])]
    if invalid:  # a light link's sphere can be as near zero as the data tell: the closer of the two
        alike = [(gap(replaced(chosen)[0]), found) for chosen in ([(link, kind) for link in invalid] for kind in candidates)
                 if (found := explained(chosen))]
        if alike:
            return min(alike, key=lambda t: t[0])[1]
    chosen: list = []
    current_gap = gap(Cause(model))
    while True:
        done = {link for link, _ in chosen}
        options = [(gap(replaced(chosen + [(link, kind)])[0]), link, kind) for link in massive
                   if link not in done and np.any(links[link]["inertia"]) for kind in candidates]
        if not options:
            return []
        g, link, kind = min(options)
        if g >= current_gap * (1 - 1e-9):
            return []
        chosen.append((link, kind))
        current_gap = g
        found = explained(chosen)
        if found:
            return found


def _breaks_triangle(I) -> bool:
    """The principal moments of ``I`` break the triangle inequality (no rigid body has them)."""
    w = np.linalg.eigvalsh(np.asarray(I, float))
    return bool(w[2] > 0 and w[0] + w[1] < w[2] * (1 - 1e-9))


def _replaced_finding(body, link, kind, I, info, note, apply) -> Finding:
    w = vector(np.linalg.eigvalsh(info["inertia"]), 4)
    if kind == "inertia_zeroed":
        what = "the engine's tensor is zero"
    else:
        r, moment = sphere(info["mass"])
        what = f"replaced by a solid sphere's {moment:.6g} kg m² (radius {r:.4g} m at {DENSITY:.0f} kg/m³)"
    return Finding(kind, f"link {link!r} (body {body!r}) inertia: {what} (URDF principal moments {w} kg m²){note}",
                   link=link, parameter="inertia", engine_value=I, reference_value=info["inertia"], apply=apply)


def _defaulted(model, b, links, m_e, c_e, m_r, c_r) -> list[str]:
    """The massless links of body ``b`` (no ``<inertial>``, or mass 0) whose being given 1 kg at their
    origin accounts for the engine's extra mass and first moment; [] when none do."""
    own = [model.joints[b].child_link] + fused_links(model, b)
    bare = [k for k in own if links.get(k, {}).get("mass", 0.0) == 0.0]
    k = round(m_e - m_r)
    if not bare or k < 1 or k > len(bare) or abs(m_e - m_r - k) > 1e-9 * max(1.0, m_e):
        return []
    dh = m_e * c_e - m_r * c_r
    for chosen in itertools.combinations(bare, k):
        if np.abs(sum(model.links[n][1][:3, 3] for n in chosen) - dh).max() <= 1e-6 * max(1.0, np.abs(dh).max()):
            return list(chosen)
    return []


def default_link_inertia(model, link: str) -> np.ndarray:
    """The 6×6 inertia (body frame) of 1 kg and a unit tensor at ``link``'s origin: what PyBullet and DART
    give a link without mass."""
    return link_inertia_in_body(model, link, {"mass": 1.0, "origin": np.eye(4), "inertia": np.eye(3)})


def _inertia_finding(where, name, info, I_e, I_r, dI, m_e, note, atol, apply) -> Finding:
    """One link's (or body's) rotational inertia change, sub-classified by what the tensors show
    (``I_e``, ``I_r``: the engine's and the URDF's, in the link's inertial frame, a body's about its com
    in its axes; ``atol``: the rounding of the engine's tensor)."""
    w_e, V_e = _eig(I_e)
    w_r, V_r = _eig(I_r)
    tr = max(np.abs(w_r).sum(), np.abs(w_e).sum(), 1e-300)
    base = dict(link=name, parameter="inertia", engine_value=I_e, reference_value=I_r, apply=apply)
    text = f"{where} inertia differs by {dI:.3g} relative"
    if np.abs(I_e).max() <= max(1e-12 * tr, atol):
        return Finding("inertia_zeroed", f"{text}: the engine's tensor is zero{' (a massless link)' if m_e == 0 else ''} "
                       f"(URDF principal moments {vector(w_r, 4)} kg m²){note}", **base)
    if np.abs(w_e - w_r).max() <= 1e-6 * tr:
        # the same tensor in other axes: diagonalized when the engine's is diagonal in the inertial
        # axes and the URDF's is not, or when its principal axes moved by a diagonalization's rounding
        # (Jacobi rotations stopped early); rotated otherwise (another inertial-frame orientation)
        off = lambda I: np.abs(I - np.diag(np.diag(I))).max() <= 1e-12 * tr  # noqa: E731
        angle = _axes_angle(V_e, V_r)
        moments = f"same principal moments {vector(w_r, 6)} kg m²"
        if off(I_e) and not off(I_r):
            return Finding("inertia_diagonalized", f"{text}: {moments}, put on the inertial axes (the URDF's "
                           f"tensor has products of inertia: diagonalized){note}", **base)
        if dI <= 1e-6 or angle <= 1e-4:
            return Finding("inertia_diagonalized", f"{text}: {moments}, principal axes turned by {angle:.3g} rad "
                           f"(a diagonalization's rounding){note}", **base)
        return Finding("inertia", f"{text}: {moments}, principal axes rotated by {angle:.3g} rad (the inertial "
                       f"frame's orientation differs){note}", **base)
    r, moment = sphere(m_e)
    if m_e > 0 and np.abs(I_e - moment * np.eye(3)).max() <= 1e-6 * moment:
        return Finding("inertia_replaced", f"{text}: replaced by a solid sphere's {moment:.6g} kg m² "
                       f"(radius {r:.4g} m at {DENSITY:.0f} kg/m³){note}", **base)
    cube = m_e * EMPTY_SHAPE_SIDE ** 2 / 6  # about each axis: m (s² + s²) / 12
    if m_e > 0 and info.get("collision") is False and np.abs(I_e - cube * np.eye(3)).max() <= 1e-9 * cube:
        return Finding("inertia_without_geometry", f"{text}: no collision geometry, a {EMPTY_SHAPE_SIDE * 1e3:g} mm "
                       f"cube's m s²/6 = {cube:.6g} kg m² about each axis (an empty compound shape's bounding box: "
                       f"its collision margin on each side) vs URDF principal moments {vector(w_r, 4)} kg m²{note}",
                       **base)
    # I_e is in the inertial frame already (turning it by that frame's rotation once more, as before,
    # left alex_sake_hands' finger, inertial frame at yaw 3.142 rad, with products 1e-8 kg m²: generic)
    if info.get("collision") and np.abs(I_e - np.diag(np.diag(I_e))).max() <= 1e-7 * tr:
        return Finding("inertia_from_geometry", f"{text}: diagonal in the inertial frame, principal moments "
                       f"{vector(w_e, 4)} vs URDF {vector(w_r, 4)} kg m² (from the collision geometry){note}",
                       **base)
    return Finding("inertia", f"{text}: principal moments {vector(w_e, 6)} vs URDF {vector(w_r, 6)} kg m²{note}",
                   **base)


def compare_bodies(model, links, body_parameters: dict) -> list[Finding]:
    """Findings from the engine's imported parameters (``{link: {"mass", "com", "inertia"}}``)."""
    out = []
    for b, j in enumerate(model.joints):
        p = body_parameters.get(j.child_link)
        if p is not None:
            parts = p if "link_names" in p else None
            out += classify_body(model, links, b, (p["mass"], p["com"], p["inertia"]), model.mass, parts=parts)
    return out


# --------------------------------------------------------------------------------- identification

def _rows(pred: dict, names, scale: dict) -> np.ndarray:
    return np.concatenate([np.asarray(pred[k]).ravel() / scale[k] for k in names])


def _joint_finding(model, kind: str, k: int, value: float, note="", apply=None) -> Finding:
    joint = next(j.name for j in model.joints if j.v_index <= k < j.v_index + j.nv)
    unit = {"armature": "kg m²", "damping": "N m s/rad", "friction": "N m"}[kind]
    return Finding(kind, f"joint {joint!r}: {kind} {value:.6g} {unit} (the URDF's rigid body has none){note}",
                   joint=joint, parameter=kind, engine_value=value, reference_value=0.0,
                   apply=apply or (lambda cause: cause.joint_term(kind, k, value)))


def identify(cause: Cause, states, eng: dict, links: dict, leaf_links, bodies: bool = True,
             ref_mass_matrix=None, max_steps: int = 40):
    """``(cause, findings)``: the body parameters (when ``bodies``) and joint terms that best explain the
    engine's ``mass_matrix``/``gravity``/``bias``/``inverse_dynamics``, by greedy least squares."""
    model0 = cause.model
    names = [k for k in ROWS if k in eng]
    if not names:
        return cause, []
    y_eng = {k: np.asarray(eng[k], float) for k in names}
    scale = {k: max(np.abs(y_eng[k]).max(), 1e-300) for k in names}
    target = _rows(y_eng, names, scale)
    run = lambda c: _rows(predict(c, states, names, leaf_links), names, scale)  # noqa: E731
    base = run(cause)
    # columns of Y: body b's ten standard parameters, by linearity (a unit mass and inertia keep it valid)
    Y = {}
    if bodies:
        for b in range(model0.n_bodies):
            offset = set_body_inertia(cause, b, model0.body_inertia[b] + unit_inertia(0) + sum(unit_inertia(k) for k in (4, 5, 6)))
            y0 = run(offset)
            Y[b] = np.stack([run(set_body_inertia(offset, b, offset.model.body_inertia[b] + unit_inertia(k))) - y0
                             for k in range(10)], axis=1)
    joints = {}
    for kind in ("armature", "damping", "friction"):
        for k in model0.scalar_v:
            joints[(kind, int(k))] = (run(cause.joint_term(kind, int(k), 1.0)) - base)[:, None]
    lost = {}
    if bodies:
        for b in range(model0.n_bodies):
            for child in fused_links(model0, b):
                if links.get(child, {}).get("mass", 0.0) > 0:
                    I_child = link_inertia_in_body(model0, child, links[child])
                    lost[(b, child)] = (run(set_body_inertia(cause, b, model0.body_inertia[b] - I_child)) - base)[:, None]
            for link in [model0.joints[b].child_link] + fused_links(model0, b):
                if links.get(link, {}).get("mass", 0.0) == 0.0:
                    I_def = default_link_inertia(model0, link)
                    lost[(b, link)] = (run(set_body_inertia(cause, b, model0.body_inertia[b] + I_def)) - base)[:, None]
    current, fitted_joint, tensors = cause, {}, set()  # tensors: the bodies whose inertia was fitted
    svds: dict = {}  # each candidate's SVD, once: the greedy steps ask the same columns again and again
    r = target - base
    for _ in range(max_steps):
        if within(quantity_errors(predict(current, states, names, leaf_links), eng, ref_mass_matrix)):
            break
        rr = float(r @ r)
        options = []  # (residual, n params, key, x)
        for b, Yb in Y.items():
            for level in _levels(model0, links, b):  # a link's mass or com (the body's, for one link)
                m, c = _level_com(current.model, links, b, level)
                for fam, D in directions(m, c).items():
                    if fam == "inertia" and level != _levels(model0, links, b)[0] or fam == "com" and m <= 0:
                        continue
                    x, res = _fit(svds, (b, fam, level, D.tobytes()), lambda: Yb @ D, r)
                    options.append((res, D.shape[1], ("body", b, fam, level), x))
        for key, A in list(joints.items()) + list(lost.items()):
            x, res = _fit(svds, key, lambda: A, r)
            options.append((res, 1, key, x))
        if not options:
            break
        best = min(o[0] for o in options)
        if rr - best < 1e-6 * rr:
            break
        res, _, key, x = min((o for o in options if o[0] <= max(10 * best, 1e-28 * rr)), key=lambda o: (o[1], o[0]))
        if key[0] == "body":
            _, b, fam, level = key
            m, c, I = level_parts(current.model, links, b, level, current.model.body_inertia[b])
            if fam == "mass":
                current = set_part(current, links, b, level, mass=m + x[0])
            elif fam == "com":
                R = np.eye(3) if level is None else model0.links[level][1][:3, :3]
                current = set_part(current, links, b, level, com=c + R.T @ x)
            else:  # a change of the rotational inertia is the body's, whichever link has it
                dI = np.zeros((3, 3))
                for v, (i, j) in zip(x, SYM):
                    dI[i, j] = dI[j, i] = v
                m, c, I = level_parts(current.model, links, b, None, current.model.body_inertia[b])
                current = set_part(current, links, b, None, inertia=I + dI)
                tensors.add(b)
        elif key[0] in ("armature", "damping", "friction"):
            fitted_joint[key] = fitted_joint.get(key, 0.0) + float(x[0])
            current = current.joint_term(key[0], key[1], fitted_joint[key])
        else:
            b, link = key  # a fused link lost, or a massless one given the default inertia
            change = default_link_inertia(model0, link) if links[link]["mass"] == 0.0 else \
                -link_inertia_in_body(model0, link, links[link])
            current = set_body_inertia(current, b, current.model.body_inertia[b] + change)
            lost.pop(key)
        r = target - run(current)
    current = _exact_tensors(current, model0, links, tensors, states, eng, names, leaf_links, ref_mass_matrix)
    findings = []
    note = " (identified from the engine's outputs)"
    for b in range(model0.n_bodies):
        if not np.array_equal(current.model.body_inertia[b], model0.body_inertia[b]):
            findings += classify_body(model0, links, b, body_parts(current.model, b), model0.mass, note, 1e-9)
    for (kind, k), value in fitted_joint.items():
        findings.append(_joint_finding(model0, kind, k, value, note))
    return current, findings


def _exact_tensors(cause, model0, links, bodies, states, eng, names, leaf_links, ref_mass_matrix):
    """Where a body's identified rotational inertia changed, the named tensors an importer puts in (zero,
    the URDF's principal moments on the inertial axes, a solid sphere), tried on one of its links each:
    one that reproduces the engine replaces the identified tensor (which the data may fix only in part)."""
    for b in sorted(bodies):
        for link in [k for k in [model0.joints[b].child_link] + fused_links(model0, b) if links.get(k, {}).get("mass", 0) > 0]:
            m, I = links[link]["mass"], links[link]["inertia"]
            w = np.linalg.eigvalsh(I)
            candidates = [np.zeros((3, 3)), sphere(m)[1] * np.eye(3)] + \
                [np.diag(p) for p in set(itertools.permutations(w))]
            for tensor in candidates:
                trial = set_part(cause, links, b, link, inertia=tensor)
                if within(quantity_errors(predict(trial, states, names, leaf_links), eng, ref_mass_matrix)):
                    cause = trial
                    break
            else:
                continue
            break
    return cause


def _levels(model, links, b) -> list:
    """Where a body's mass or com can change: each of its links with mass, or the body (one link)."""
    massive = [k for k in [model.joints[b].child_link] + fused_links(model, b) if links.get(k, {}).get("mass", 0.0) > 0]
    return massive if len(massive) > 1 else [None]


def _level_com(model, links, b, level):
    """``(mass, com in the body frame)`` of body ``b`` or of one of its links."""
    m, c, _ = level_parts(model, links, b, level, model.body_inertia[b])
    if level is not None:
        T = model.links[level][1]
        c = T[:3, :3] @ c + T[:3, 3]
    return m, c


FORWARD_TERMS = ("damping", "friction", "armature", "ignored_force")


def _with_forward_terms(terms):
    """A finding's ``apply``: the cause with each ``(kind, k, value)`` of ``terms`` in forward dynamics."""
    return lambda cause: functools.reduce(lambda c, t: c.forward_term(*t), terms, cause)


def identify_forward_terms(cause: Cause, states, eng: dict, leaf_links, ref_mass_matrix=None, joint_dynamics=None):
    """Damping, friction, armature and an ignored share c of the applied force that appear in the
    engine's forward dynamics alone (its bias and inverse dynamics agree): (1 - c) τ - b - D q̇ -
    F sign(q̇) = (M + A) q̈ is linear in D, F, A and c given the engine's q̈, and each joint's row of
    it is its own least-squares fit over the states. A joint with both D and A has implicit damping
    (DART: damping force -D (q̇ + dt q̈), dt = A / D). Returns ``(findings, leftover)``: the terms of
    the rows these terms reproduce exactly, and for every other velocity coordinate (named
    ``joint`` or ``joint[i]``) the largest generalized force left on it, the engine's force that no
    such term is (a constraint's, say); with nothing left over, the findings are proven on the
    engine's forward dynamics, or ``([], {})`` when they do not reproduce it. ``joint_dynamics``
    (:func:`urdf_joint_dynamics`): the URDF's damping and friction, for the leftover forces that are
    a constraint's (:func:`_constraint_forces`)."""
    if "forward_dynamics" not in eng or cause.world_velocity:
        return [], {}
    joint_dynamics = joint_dynamics or {}
    model = cause.model
    P = v_permutation(model, cause.perm)
    pred = predict(cause, states, ["mass_matrix", "bias"], leaf_links)
    a_e, tau = np.asarray(eng["forward_dynamics"], float), np.asarray(states["tau"], float)
    r = np.einsum("bij,bj->bi", pred["mass_matrix"], a_e) + pred["bias"] - tau  # engine layout
    a, v, res, tau_ref = (np.empty_like(x) for x in (a_e, a_e, r, r))
    a[:, P], v[:, P], res[:, P], tau_ref[:, P] = a_e, np.asarray(states["v"], float), r, tau  # reference layout
    scalar = {int(k) for k in model.scalar_v}
    trial, kept, leftover = cause, [], {}
    for k in range(model.nv):
        A = -np.stack([v[:, k], np.sign(v[:, k]), a[:, k], tau_ref[:, k]], axis=1)
        x = np.linalg.lstsq(A, res[:, k], rcond=1e-12)[0] if k in scalar else np.zeros(A.shape[1])
        x = np.where(np.abs(x) > 1e-9 * max(1.0, np.abs(x).max()), x, 0.0)
        left = np.abs(res[:, k] - A @ x).max()
        joint = next(j for j in model.joints if j.v_index <= k < j.v_index + j.nv)
        urdf = joint_dynamics.get(joint.name, {})
        if left > QUANTITIES["forward_dynamics"].tolerance * max(1.0, np.abs(tau_ref[:, k]).max()) or (
                # a sticking friction constraint's force is linear in q̇ and q̈ too: on a joint with URDF
                # friction, terms that are not the URDF's damping are no explanation (the bound is tried below)
                urdf.get("friction", 0) > 0 and abs(x[0] - urdf["damping"]) > 1e-6 * max(1.0, urdf["damping"])):
            leftover[joint.name if joint.nv == 1 else f"{joint.name}[{k - joint.v_index}]"] = float(left)
            continue
        terms = tuple((kind, k, float(val)) for kind, val in zip(FORWARD_TERMS, x) if val)
        for term in terms:
            trial = trial.forward_term(*term)
        if terms:
            kept.append(terms)
    found = [f for terms in kept for f in _forward_findings(model, terms)]
    for mimic in model.mimic:
        f = _mimic_constraint(model, mimic, leftover, v, a, res)
        if f is not None:
            found.append(f)
            trial = f.apply(trial)
    for group in _coupled_groups(model, leftover):
        for f in _constraint_forces(model, group, joint_dynamics, leftover, v, res):
            found.append(f)
            trial = f.apply(trial)
    if leftover:
        return found, leftover
    errs = quantity_errors(predict(trial, states, ["forward_dynamics"], leaf_links), eng, ref_mass_matrix)
    return (found, {}) if found and within(errs) else ([], {})


def _mimic_constraint(model, mimic, leftover: dict, v, a, res) -> Finding | None:
    """A ``<mimic>`` coupling q_j = m q_i + offset enforced as a constraint in forward dynamics alone
    (MuJoCo's joint equality): the two joints' leftover forces are their own damping, friction and
    armature plus one force λ per state along the coupling, λ on j and -m λ on i. One least-squares fit
    (2 equations per state, 6 + one unknown per state); the finding when it reproduces both rows
    exactly (taking them off ``leftover``), else None."""
    index = {j.name: j.v_index for j in model.joints if j.nv == 1}
    i, j = index.get(mimic.mimicked), index.get(mimic.joint)
    if i is None or j is None or mimic.mimicked not in leftover or mimic.joint not in leftover:
        return None
    B, m = len(res), mimic.multiplier
    cols = []
    for k in (i, j):
        for x in (v[:, k], np.sign(v[:, k]), a[:, k]):
            col = np.zeros((B, 2))
            col[:, 0 if k == i else 1] = -x
            cols.append(col.ravel())
    lam = np.zeros((2 * B, B))  # rows: state s, joint i then j
    lam[2 * np.arange(B), np.arange(B)], lam[2 * np.arange(B) + 1, np.arange(B)] = -m, 1.0
    A = np.column_stack([*cols, lam])
    y = np.stack([res[:, i], res[:, j]], axis=1).ravel()
    x = np.linalg.lstsq(A, y, rcond=1e-12)[0]
    left = np.abs(y - A @ x).max()
    if left > QUANTITIES["forward_dynamics"].tolerance * max(1.0, np.abs(y).max()):
        return None
    terms = [(kind, k, float(val)) for (k, kind), val in zip(((k, kind) for k in (i, j) for kind in FORWARD_TERMS[:3]),
                                                              x[:6]) if abs(val) > 1e-9 * max(1.0, np.abs(x[:6]).max())]
    force = x[6:]
    terms += [("force", i, -m * force), ("force", j, force)]
    del leftover[mimic.mimicked], leftover[mimic.joint]
    own = "; ".join(f"{kind} {val:.6g} on {mimic.mimicked if k == i else mimic.joint}" for kind, k, val in terms[:-2])
    return Finding("mimic_constraint", f"joint {mimic.joint!r} mimics {mimic.mimicked!r} (multiplier {m:g}) through a "
                   f"constraint in forward dynamics: a force along q̇_j - {m:g} q̇_i, fitted per state, up to "
                   f"{np.abs(force).max():.3g}{f' (and {own})' if own else ''}", joint=mimic.joint,
                   parameter="constraint force (max |λ|)", engine_value=float(np.abs(force).max()),
                   reference_value=0.0, apply=_with_forward_terms(terms))


def _coupled_groups(model, leftover: dict) -> list[list]:
    """The scalar joints on ``leftover``, grouped by the ``<mimic>`` couplings between them (every
    joint a mimic ties to another leftover one in the same group; the others alone), in model order."""
    joints = [j for j in model.joints if j.nv == 1 and j.name in leftover]
    group = {j.name: {j.name} for j in joints}
    for mimic in model.mimic:
        if mimic.joint in group and mimic.mimicked in group and group[mimic.joint] is not group[mimic.mimicked]:
            merged = group[mimic.joint] | group[mimic.mimicked]
            for name in merged:
                group[name] = merged
    seen, out = set(), []
    for j in joints:
        if j.name not in seen:
            seen |= group[j.name]
            out.append([k for k in joints if k.name in group[j.name]])
    return out


def _constraint_forces(model, group, joint_dynamics: dict, leftover: dict, v, res) -> list[Finding]:
    """The constraints MuJoCo solves in forward dynamics alone, on one group of leftover joints
    (:func:`_coupled_groups`): each ``<mimic>`` q_j = m q_i + offset inside the group a force λ per state
    along the coupling (λ on j, -m λ on i: a joint equality), each URDF ``friction`` F_k a force f per
    state on joint k with ``|f| ≤ F_k`` (a ``frictionloss``: a dry-friction constraint), after every
    joint's URDF damping. The group's leftover forces are one linear system per state, ``G u = M q̈ + b
    - τ + D q̇`` (one row a joint, one column a constraint, G the same at every state); the findings
    when G has full column rank (each force is identified), every state's system is solved exactly
    and every friction force is within its bound (taking the group off ``leftover``), else [].
    Several mimics of one joint (a gripper's fingers, a finger joint with friction) are one group:
    fitted a pair at a time, each pair's mimicked row holds the others' forces, and no pair fits."""
    rows = {j.name: r for r, j in enumerate(group)}
    couplings = [m for m in model.mimic if m.joint in rows and m.mimicked in rows]
    dyn = [joint_dynamics.get(j.name, {}) for j in group]
    bounded = [r for r, d in enumerate(dyn) if d.get("friction", 0) > 0]
    G = np.zeros((len(group), len(couplings) + len(bounded)))
    for c, mimic in enumerate(couplings):
        G[rows[mimic.joint], c], G[rows[mimic.mimicked], c] = 1.0, -mimic.multiplier
    for c, r in enumerate(bounded, len(couplings)):
        G[r, c] = 1.0
    if not G.size or np.linalg.matrix_rank(G) < G.shape[1]:
        return []
    index = [j.v_index for j in group]
    D = np.array([d.get("damping", 0.0) for d in dyn])
    y = res[:, index] + D * v[:, index]  # M q̈ + b - τ = -D q̇ + (the constraints' forces)
    u = np.linalg.lstsq(G, y.T, rcond=None)[0].T  # (states, constraints)
    tol = QUANTITIES["forward_dynamics"].tolerance
    if np.abs(y - u @ G.T).max() > tol * max(1.0, np.abs(y).max()):
        return []
    friction = u[:, len(couplings):]
    F = np.array([dyn[r]["friction"] for r in bounded])
    if np.any(np.abs(friction).max(axis=0, initial=0.0) > F + tol * np.maximum(1.0, F)):
        return []
    for j in group:
        del leftover[j.name]
    out = []
    for c, mimic in enumerate(couplings):
        i, j, lam = group[rows[mimic.mimicked]].v_index, group[rows[mimic.joint]].v_index, u[:, c]
        out.append(Finding("mimic_constraint", f"joint {mimic.joint!r} mimics {mimic.mimicked!r} (multiplier "
                           f"{mimic.multiplier:g}) through a constraint in forward dynamics: a force along q̇_j - "
                           f"{mimic.multiplier:g} q̇_i, fitted per state with the {len(G.T) - 1} other constraint(s) "
                           f"on its {len(group)} joints, up to {np.abs(lam).max():.3g}", joint=mimic.joint,
                           parameter="constraint force (max |λ|)", engine_value=float(np.abs(lam).max()),
                           reference_value=0.0,
                           apply=_with_forward_terms((("force", i, -mimic.multiplier * lam), ("force", j, lam)))))
    for c, r in enumerate(bounded):
        k, f, slack = group[r].v_index, friction[:, c], tol * max(1.0, F[c])
        at_bound = int(np.sum(np.abs(f) >= F[c] - slack))
        out.append(Finding("friction_constraint", f"joint {group[r].name!r}: friction {F[c]:g} N m as a constraint in "
                           f"forward dynamics: a force fitted per state, up to {np.abs(f).max():.3g} N m, within "
                           f"±{F[c]:g} N m at every state ({at_bound} of {len(f)} at the bound: sliding)"
                           + (f", after the URDF's damping {D[r]:g} N m s/rad" if D[r] else ""), joint=group[r].name,
                           parameter="friction force (max |f|)", engine_value=float(np.abs(f).max()),
                           reference_value=float(F[c]),
                           apply=_with_forward_terms(((("damping", k, D[r]),) if D[r] else ()) + (("force", k, f),))))
    out += [_joint_finding(model, "damping", group[r].v_index, D[r], " (in forward dynamics only)",
                           apply=_with_forward_terms((("damping", group[r].v_index, D[r]),)))
            for r in range(len(group)) if D[r] and r not in bounded]
    return out


def _forward_findings(model, terms) -> list[Finding]:
    """The findings for one joint's forward-only terms: implicit damping where damping and armature
    come together, each term alone otherwise."""
    apply = _with_forward_terms
    got = {kind: (k, val) for kind, k, val in terms}
    if "damping" in got and "armature" in got and got["damping"][1] > 0 and got["armature"][1] > 0:
        (k, D), (_, A) = got.pop("damping"), got.pop("armature")
        f = _joint_finding(model, "damping", k, D, f", implicit with time step {A / D:.6g} s: the damping force "
                           "is -D (q̇ + dt q̈) (in forward dynamics only)",
                           apply=apply(tuple(t for t in terms if t[0] in ("damping", "armature"))))
        f.parameter = "damping (implicit)"
        out = [f]
    else:
        out = []
    if "ignored_force" in got:
        k, c = got.pop("ignored_force")
        joint = next(j.name for j in model.joints if j.v_index <= k < j.v_index + j.nv)
        out.append(Finding("ignored_force", f"joint {joint!r}: forward dynamics ignores {c:.6g} of the force applied "
                           "to it (1: all of it, as a passive or mimic-actuated joint does)", joint=joint,
                           parameter="applied force share ignored", engine_value=c, reference_value=0.0,
                           apply=apply((("ignored_force", k, c),))))
    return out + [_joint_finding(model, kind, k, val, " (in forward dynamics only)", apply=apply(((kind, k, val),)))
                  for kind, (k, val) in got.items()]


def _fit(svds: dict, key, columns, r: np.ndarray):
    """Least squares on the combinations that the columns ``A = columns()`` identify (SVD, singular values
    below 1e-9 of the largest cut, as ``np.linalg.lstsq(rcond=1e-9)``): ``(x, |r - A x|²)``. ``A``'s thin SVD
    is kept in ``svds`` under ``key``: the greedy steps ask the same columns again and again (the default
    report's five identifications: 1266 fits, 1.34 s -> 0.35 s on one thread)."""
    if key not in svds:
        A = columns()
        if np.any(A):
            U, sv, Vt = np.linalg.svd(A, full_matrices=False)
            n = int(np.count_nonzero(sv > 1e-9 * sv[0]))  # sv is sorted, largest first
            svds[key] = (A, np.ascontiguousarray(U[:, :n].T), Vt[:n].T / sv[:n])
        else:
            svds[key] = (A, None, None)
    A, Ut, V_over_s = svds[key]
    if Ut is None:
        return np.zeros(A.shape[1]), float(r @ r)
    x = V_over_s @ (Ut @ r)
    e = r - A @ x
    return x, float(e @ e)


# ----------------------------------------------------------------------------------------- gravity

def fit_gravity(cause: Cause, states, eng: dict, leaf_links):
    """The gravity vector (world) that reproduces the engine's ``gravity`` quantity, by least squares
    (gravity(q) is linear in it), or None when no vector does."""
    if "gravity" not in eng:
        return None
    cols = [predict(cause.with_(model=replace(cause.model, gravity=np.eye(3)[k])), states, ["gravity"],
                    leaf_links)["gravity"].ravel() for k in range(3)]
    g, *_ = np.linalg.lstsq(np.stack(cols, axis=1), np.asarray(eng["gravity"], float).ravel(), rcond=None)
    trial = cause.with_(model=replace(cause.model, gravity=g))
    if not within(quantity_errors(predict(trial, states, ["gravity"], leaf_links), eng)):
        return None
    return g
