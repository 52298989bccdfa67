"""Reading a URDF into a :class:`~reference.model.Model`, in the project's convention (CONVENTIONS.md).

The reader refuses what it cannot model faithfully with one :class:`URDFError` whose message is
``file: element: reason``, and fixes nothing silently; what it keeps as written but a user (or an
engine) may not expect is a :class:`URDFWarning`. It reads in three steps:

1. **the path** (:func:`_check_path`): a directory, FIFO, device or socket is named as such, and an
   OS refusal (no such file, file name too long, a folder without search permission) is given in the
   OS's words, before anything opens the file (opening a FIFO would block);
2. **the document**, with lxml (:func:`_parse_document`, :func:`_check_document`), where yourdfpy is
   silent or vague: well-formedness (large files accepted: ``huge_tree``), what the file is when it is
   not a URDF (SDF, MJCF, unexpanded xacro), required elements and attributes, names defined twice,
   repeated ``<inertial>``, the arity and the numbers of every numeric attribute (:data:`NUMBERS`),
   mimic joints that name no joint or mimic each other;
3. **the tree**, from yourdfpy's objects: the link/joint graph (one root, no cycles), inertias
   (finite, positive semi-definite), axes, limits (finite, lower ≤ upper), walked depth-first with an
   explicit stack (no recursion: deep chains load), children in document order.

Frames in names: ``T_a_b`` is the 4×4 pose of frame b in frame a (see :mod:`reference.model`).
"""

from __future__ import annotations

import errno
import math
import os
import stat
import warnings
from pathlib import Path

import numpy as np
from lxml import etree

from .model import Joint, Mimic, Model
from .spatial import motion_transform, spatial_inertia

JOINT_TYPES = ("revolute", "continuous", "prismatic", "fixed", "floating")

# element -> {attribute: how many numbers it holds}, after the URDF specification (wiki.ros.org/urdf/XML)
NUMBERS = {
    "origin": {"xyz": 3, "rpy": 3},
    "axis": {"xyz": 3},
    "mass": {"value": 1},
    "inertia": dict.fromkeys(("ixx", "ixy", "ixz", "iyy", "iyz", "izz"), 1),
    "limit": dict.fromkeys(("lower", "upper", "effort", "velocity"), 1),
    "mimic": dict.fromkeys(("multiplier", "offset"), 1),
    "dynamics": dict.fromkeys(("damping", "friction"), 1),
    "box": {"size": 3},
    "cylinder": dict.fromkeys(("radius", "length"), 1),
    "sphere": {"radius": 1},
    "mesh": {"scale": 3},
    "color": {"rgba": 4},
}
# (element, attribute) the URDF specification requires, where yourdfpy would put a default in silently
REQUIRED = {"mass": ("value",), "inertia": NUMBERS["inertia"], "parent": ("link",), "child": ("link",)}
# element -> the children it has at most once (the URDF specification); yourdfpy would take the first
AT_MOST_ONCE = {"link": ("inertial",), "inertial": ("origin", "mass", "inertia"),
                "joint": ("parent", "child", "origin", "axis", "limit", "mimic", "dynamics")}
FILE_TYPES = {stat.S_ISDIR: "is a directory", stat.S_ISFIFO: "is a FIFO, not a file",
              stat.S_ISCHR: "is a character device, not a file", stat.S_ISBLK: "is a block device, not a file",
              stat.S_ISSOCK: "is a socket, not a file"}


class URDFError(ValueError):
    """A URDF this project cannot model; the message names the file, the element and the reason."""

    def __init__(self, path, element: str, reason: str):
        self.path, self.element, self.reason = str(path), element, reason
        super().__init__(f"{self.path}: {element}: {reason}")


class URDFWarning(UserWarning):
    """Something in a URDF that is kept as written but that a user (or an engine) may not expect."""


# ------------------------------------------------------------------------------------ the path


def _check_path(path: Path) -> None:
    """Refuse a path that is not a readable regular file, saying what it is or what the OS said."""
    try:
        st = os.stat(path)
    except OSError as exc:
        reason = os.strerror(exc.errno).lower() if exc.errno else str(exc)
        if exc.errno == errno.EACCES:
            reason += " (a folder on the path lacks search permission)"
        raise URDFError(path, "<robot>", f"cannot read: {reason}") from exc
    for is_type, reason in FILE_TYPES.items():
        if is_type(st.st_mode):
            raise URDFError(path, "<robot>", reason)
    if st.st_size == 0:
        raise URDFError(path, "<robot>", "the file is empty")
    if not os.access(path, os.R_OK):
        raise URDFError(path, "<robot>", "cannot read: permission denied")
    if path.suffix == ".xacro":
        raise URDFError(path, "<robot>", "an unexpanded xacro file; " + _xacro_hint(path))


def _xacro_hint(path: Path) -> str:
    out = path.name.removesuffix(".xacro")
    out = path.stem + ".expanded.urdf" if out == path.name else out if out.endswith(".urdf") else out + ".urdf"
    return f"run xacro first: `xacro {path.name} > {out}`"


# ------------------------------------------------------------------------------------ the document


def _parse_document(path: Path) -> etree._Element:
    """The document's root element, parsed strictly (yourdfpy recovers from broken XML silently)."""
    parser = etree.XMLParser(recover=False, huge_tree=True, remove_comments=True, resolve_entities="internal",
                             no_network=True)
    try:
        return etree.parse(str(path), parser).getroot()
    except etree.XMLSyntaxError as exc:
        if "Namespace prefix xacro" in str(exc):
            raise URDFError(path, "<robot>", "xacro elements without the xacro namespace: an unexpanded xacro "
                            "file; " + _xacro_hint(path)) from exc
        raise URDFError(path, "<robot>", f"not well-formed XML: {exc}") from exc
    except OSError as exc:
        raise URDFError(path, "<robot>", f"cannot read: {exc}") from exc


def _describe(el) -> str:
    """``joint 'j1' <origin>``: the element, under its named link or joint."""
    chain = [el, *el.iterancestors()][:-1][::-1]  # from the <robot>'s child down to el
    top, rest = chain[0], chain[1:]
    head = f"{top.tag} {top.get('name')!r}" if top.get("name") is not None else f"<{top.tag}>"
    return " ".join([head] + [f"<{e.tag}>" for e in rest])


def _check_format(path: Path, root) -> None:
    """Say what the file is when it is not a URDF, and what to do."""
    tag = etree.QName(root).localname
    if tag == "sdf":
        raise URDFError(path, "<sdf>", "this is an SDF file (<sdf>), not a URDF; convert it to URDF first")
    if tag == "mujoco":
        raise URDFError(path, "<mujoco>", "this is an MJCF file (<mujoco>, MuJoCo's format), not a URDF; "
                        "convert it to URDF first")
    if tag != "robot":
        raise URDFError(path, f"<{tag}>", "the root element is not <robot>: not a URDF file")
    xacro = next((e for e in root.iter(etree.Element) if "xacro" in (etree.QName(e).namespace or "")), None)
    if xacro is not None:
        raise URDFError(path, f"<xacro:{etree.QName(xacro).localname}>", "an unexpanded xacro file; "
                        + _xacro_hint(path))


def _check_numbers(path: Path, root) -> None:
    """Every numeric attribute of a link, joint or material holds as many numbers as the spec says."""
    for top in root.iterchildren("link", "joint", "material"):
        for el in top.iter(*NUMBERS):
            for attr, n in NUMBERS[el.tag].items():
                text = el.get(attr)
                if text is None:
                    continue
                try:
                    values = [float(x) for x in text.split()]
                except ValueError:
                    raise URDFError(path, _describe(el), f"attribute {attr}={text!r} is not "
                                    + ("a number" if n == 1 else f"{n} numbers")) from None
                if len(values) != n:
                    raise URDFError(path, _describe(el), f"attribute {attr}={text!r} has {len(values)} "
                                    f"number{'s' * (len(values) != 1)}, expected {n}")


def _check_names(path: Path, root) -> dict[str, etree._Element]:
    """Every link and joint is named once; returns the joints by name."""
    if root.get("name") is None:
        raise URDFError(path, "<robot>", "required attribute 'name' is missing")
    named = {}
    for kind in ("link", "joint"):
        named[kind] = {}
        for i, el in enumerate(root.iterchildren(kind), 1):
            name = el.get("name")
            if name is None:
                raise URDFError(path, f"<{kind}> number {i}", "required attribute 'name' is missing")
            if name in named[kind]:
                raise URDFError(path, f"{kind} {name!r}",
                                "defined twice" + " (joints are matched by name)" * (kind == "joint"))
            named[kind][name] = el
    if not named["link"]:
        raise URDFError(path, "<robot>", "no <link> elements")
    return named["joint"]


def _check_elements(path: Path, root) -> None:
    """What the URDF specification requires, where yourdfpy would default or fail without a name."""
    for top in root.iterchildren("link", "joint"):
        for el in top.iter(*AT_MOST_ONCE):
            for tag in AT_MOST_ONCE[el.tag]:
                if len(found := el.findall(tag)) > 1:
                    article = "an" if el.tag[0] in "aeiou" else "a"
                    raise URDFError(path, _describe(el), f"{len(found)} <{tag}> elements; {article} <{el.tag}> has "
                                    "at most one (which one is meant is not for the reader to guess)")
    for joint in root.iterchildren("joint"):
        if joint.get("type") is None:
            raise URDFError(path, _describe(joint), "required attribute 'type' is missing")
        for role in ("parent", "child"):
            if joint.find(role) is None:
                raise URDFError(path, _describe(joint), f"no <{role}> element (a joint connects a parent link "
                                "to a child link)")
    for top in root.iterchildren("link", "joint"):
        for el in top.iter(*REQUIRED):
            missing = [a for a in REQUIRED[el.tag] if el.get(a) is None]
            if missing:
                raise URDFError(path, _describe(el), f"required attribute{'s' * (len(missing) > 1)} "
                                f"{', '.join(map(repr, missing))} missing")


def _check_mimic(path: Path, joints: dict) -> None:
    """Each ``<mimic>`` names a defined joint, and no chain of mimics comes back to its start."""
    mimicked = {}
    for name, el in joints.items():
        mimic = el.find("mimic")
        if mimic is None:
            continue
        target = mimic.get("joint")
        if target is None:
            raise URDFError(path, _describe(mimic), "required attribute 'joint' is missing")
        if target not in joints:
            raise URDFError(path, _describe(mimic), f"mimics joint {target!r}, which is not defined")
        mimicked[name] = target
    done: set[str] = set()  # joints whose chain of mimics ends at a joint that mimics none
    for start in mimicked:
        chain, position, name = [], {}, start
        while name in mimicked and name not in done and name not in position:
            position[name] = len(chain)
            chain.append(name)
            name = mimicked[name]
        if name in position:
            cycle = chain[position[name]:]
            shown = cycle if len(cycle) <= 6 else cycle[:3] + [f"({len(cycle) - 4} more)"] + cycle[-1:]
            raise URDFError(path, f"joint {cycle[0]!r} <mimic>", "a mimic cycle: " + " -> ".join(shown + cycle[:1]))
        done.update(chain)


def _check_document(path: Path, root) -> None:
    """Refuse a document that is not a URDF, or a URDF that yourdfpy would read wrongly or vaguely."""
    _check_format(path, root)
    joints = _check_names(path, root)
    _check_elements(path, root)
    _check_numbers(path, root)
    _check_mimic(path, joints)


def _read_robot(path: Path):
    """yourdfpy's objects (``yourdfpy.Robot``) for a URDF that passed the path and document checks.

    yourdfpy turns the strictly parsed tree into objects (``URDF._parse_robot``): its ``URDF.load``
    would parse the file again without ``huge_tree`` and fall back, with log lines, to a recovering
    parser."""
    import yourdfpy

    _check_path(path)
    root = _parse_document(path)
    _check_document(path, root)
    try:
        return yourdfpy.URDF._parse_robot(xml_element=root)
    except Exception as exc:  # what the document checks did not foresee, still in one line
        reason = " ".join(str(exc).split()) or type(exc).__name__
        raise URDFError(path, "<robot>", f"cannot parse: {reason}") from exc


# ------------------------------------------------------------------------------------ the tree


def _finite(path, element, name, value):
    if not np.all(np.isfinite(value)):
        raise URDFError(path, element, f"{name} is not finite: {np.asarray(value).tolist()}")


def _link_inertia(path, link) -> np.ndarray:
    """Spatial inertia of one URDF link about the link origin (zero for a link with no <inertial>)."""
    element = f"link {link.name!r} <inertial>"
    inertial = link.inertial
    if inertial is None:
        return np.zeros((6, 6))
    mass = 0.0 if inertial.mass is None else float(inertial.mass)
    inertia = np.zeros((3, 3)) if inertial.inertia is None else np.asarray(inertial.inertia, float)
    T = np.eye(4) if inertial.origin is None else np.asarray(inertial.origin, float)
    _finite(path, element, "mass", mass)
    _finite(path, element, "inertia", inertia)
    _finite(path, element, "origin", T)
    if mass < 0:
        raise URDFError(path, element, f"negative mass {mass}")
    eig = np.linalg.eigvalsh(inertia)
    scale = max(1.0, float(np.abs(eig).max()))
    if eig.min() < -1e-12 * scale:
        raise URDFError(path, element, f"inertia is not positive semi-definite (eigenvalues {eig.tolist()})")
    if eig.min() >= 0 and eig[0] + eig[1] < eig[2] * (1 - 1e-9):
        warnings.warn(
            f"{path}: {element}: principal moments {eig.tolist()} break the triangle inequality "
            "(no rigid body has them); kept as written, some engines refuse or change them",
            URDFWarning, stacklevel=4,
        )
    if mass == 0 and np.any(inertia != 0):
        warnings.warn(
            f"{path}: {element}: zero mass with non-zero rotational inertia (principal moments "
            f"{eig.tolist()}); kept as written, engines read it differently (Drake gives the link 1 kg, "
            "iDynTree drops its rotational inertia)", URDFWarning, stacklevel=4,
        )
    R, c = T[:3, :3], T[:3, 3]
    return spatial_inertia(mass, c, R @ inertia @ R.T)


def _check_tree(path, robot) -> str:
    """Validate the link/joint graph; return the root link's name."""
    links = {link.name for link in robot.links}
    parent_joint: dict[str, str] = {}
    for j in robot.joints:
        element = f"joint {j.name!r}"
        if j.type not in JOINT_TYPES:
            raise URDFError(path, element, f"unknown joint type {j.type!r} (supported: {', '.join(JOINT_TYPES)})")
        for role, name in (("parent", j.parent), ("child", j.child)):
            if name not in links:
                raise URDFError(path, element, f"{role} link {name!r} is not defined")
        if j.child in parent_joint:
            raise URDFError(path, element, f"link {j.child!r} is already the child of joint "
                            f"{parent_joint[j.child]!r} (a URDF is a tree: one parent per link)")
        parent_joint[j.child] = j.name
    roots = [link.name for link in robot.links if link.name not in parent_joint]
    if not roots:
        raise URDFError(path, "<robot>", "no root link: the joints form a cycle")
    if len(roots) > 1:
        raise URDFError(path, "<robot>", f"{len(roots)} root links {roots[:4]}; a URDF tree has one")
    # links not reachable from the root sit on a cycle
    children: dict[str, list] = {}
    for j in robot.joints:
        children.setdefault(j.parent, []).append(j.child)
    seen, stack = set(), [roots[0]]
    while stack:
        n = stack.pop()
        seen.add(n)
        stack.extend(children.get(n, []))
    if len(seen) != len(links):
        cycle = sorted(links - seen)
        raise URDFError(path, f"link {cycle[0]!r}", f"on a kinematic cycle with {cycle[1:4]}")
    return roots[0]


def _joint_axis(path, j) -> np.ndarray:
    element = f"joint {j.name!r} <axis>"
    axis = np.array([1.0, 0.0, 0.0]) if j.axis is None else np.asarray(j.axis, float)
    _finite(path, element, "axis", axis)
    n = np.linalg.norm(axis)
    if n < 1e-12:
        raise URDFError(path, element, f"axis {axis.tolist()} has zero length")
    if abs(n - 1.0) > 1e-6:
        warnings.warn(f"{path}: {element}: axis {axis.tolist()} is not unit length; normalized",
                      URDFWarning, stacklevel=3)
    return axis / n


def _joint_limits(path, j) -> tuple[float, float]:
    """(lower, upper) of a revolute or prismatic joint, ±inf where the URDF gives none.

    Any joint's ``<limit>`` must be finite with lower ≤ upper: the reader does not pick a meaning for
    a broken one (samplers draw configurations between the limits)."""
    lower = upper = None
    if j.limit is not None:
        lower, upper = j.limit.lower, j.limit.upper
        for name, value in (("lower", lower), ("upper", upper)):
            if value is not None and not math.isfinite(value):
                raise URDFError(path, f"joint {j.name!r} <limit>", f"{name} is not finite: {value}")
        if lower is not None and upper is not None and lower > upper:
            raise URDFError(path, f"joint {j.name!r} <limit>", f"lower {lower} > upper {upper}")
    if j.type not in ("revolute", "prismatic"):
        return -math.inf, math.inf
    return (-math.inf if lower is None else float(lower)), (math.inf if upper is None else float(upper))


def load_urdf(path, floating_base: bool = False) -> Model:
    """Read a URDF into a :class:`Model` (joint order, free joint, fusion: see CONVENTIONS.md).

    Raises :class:`URDFError` naming the file, the element and the reason for a malformed URDF.
    Geometry (meshes, ``package://`` URIs) is not read: dynamics needs none of it. A robot without
    moving joints (one link, or all joints fixed) is a model with ``nv == 0`` whose links are all
    welded to the world (body -1).
    """
    path = Path(path)
    robot = _read_robot(path)
    root = _check_tree(path, robot)
    link_by_name = {link.name: link for link in robot.links}
    children: dict[str, list] = {}
    for j in robot.joints:  # document order
        children.setdefault(j.parent, []).append(j)

    joints: list[Joint] = []
    inertias: list[np.ndarray] = []
    links: dict[str, tuple[int, np.ndarray]] = {}
    counts = {"q": 0, "v": 0}

    def add_joint(name, jtype, urdf_type, parent, child, T, axis, lower=-math.inf, upper=math.inf):
        joint = Joint(name, jtype, urdf_type, parent, child, T, axis, counts["q"], counts["v"], lower, upper)
        joints.append(joint)
        inertias.append(np.zeros((6, 6)))
        counts["q"] += joint.nq
        counts["v"] += joint.nv
        return len(joints) - 1

    def attach(link_name, body, T_body_link):
        links[link_name] = (body, T_body_link)
        if body >= 0:  # links welded to the world do not move: no dynamics
            inertias[body] += _transform_inertia(T_body_link, _link_inertia(path, link_by_name[link_name]))
        else:
            _link_inertia(path, link_by_name[link_name])  # still validated

    if floating_base:
        base = add_joint("root_joint", "floating", "floating", -1, root, np.eye(4), np.zeros(3))
        attach(root, base, np.eye(4))
    else:
        attach(root, -1, np.eye(4))

    # depth first, children in document order: an explicit stack (a deep chain exceeds Python's recursion)
    stack = list(reversed(children.get(root, [])))
    while stack:
        j = stack.pop()
        body, T_body_link = links[j.parent]
        element = f"joint {j.name!r} <origin>"
        T_link_joint = np.eye(4) if j.origin is None else np.asarray(j.origin, float)
        _finite(path, element, "origin", T_link_joint)
        T_body_joint = T_body_link @ T_link_joint
        lower, upper = _joint_limits(path, j)
        if j.type == "fixed":
            attach(j.child, body, T_body_joint)
        else:
            jtype = {"continuous": "revolute"}.get(j.type, j.type)
            axis = np.zeros(3) if jtype == "floating" else _joint_axis(path, j)
            k = add_joint(j.name, jtype, j.type, body, j.child, T_body_joint, axis, lower, upper)
            attach(j.child, k, np.eye(4))
        stack.extend(reversed(children.get(j.child, [])))

    mimic = [Mimic(j.name, j.mimic.joint, 1.0 if j.mimic.multiplier is None else float(j.mimic.multiplier),
                   0.0 if j.mimic.offset is None else float(j.mimic.offset))
             for j in robot.joints if j.mimic is not None]
    for m in mimic:
        _finite(path, f"joint {m.joint!r} <mimic>", "multiplier", m.multiplier)
        _finite(path, f"joint {m.joint!r} <mimic>", "offset", m.offset)
    body_inertia = np.array(inertias) if inertias else np.zeros((0, 6, 6))
    model = Model(robot.name, str(path), floating_base, root, joints, body_inertia, links, mimic)
    for name in model.joints_moving_no_inertia():  # kept as written: forward dynamics is refused there
        warnings.warn(f"{path}: joint {name!r}: moves no inertia (its column of M(q) is zero), so M(q) is "
                      "singular at every q", URDFWarning, stacklevel=2)
    return model


def _transform_inertia(T_body_link: np.ndarray, I_link: np.ndarray) -> np.ndarray:
    """Express a spatial inertia about the link origin as one about the body origin (``Xᵀ I X``)."""
    X_link_body = motion_transform(T_body_link[:3, :3], T_body_link[:3, 3])
    return X_link_body.T @ I_link @ X_link_body
