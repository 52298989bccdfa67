"""Rewrite a URDF for an engine's importer, so that the engine reads the dynamics the URDF states.

Engines import more than rigid-body parameters (damping, friction, mimic couplings), need files
they cannot find (``package://`` URIs), or choke on meshes that dynamics never uses. Every adapter
passes its URDF through :func:`prepare_urdf` with the options its importer needs; what each option
changes is listed in the report as part of the comparison mode.
"""

from __future__ import annotations

import hashlib
import tempfile
from pathlib import Path

from lxml import etree

from reference.model import URDFError

CACHE = Path(tempfile.gettempdir()) / "rbd-harness-urdf"


def package_roots(extra=()) -> list[Path]:
    """Folders that hold ROS packages: ``package://NAME/x`` is ``ROOT/NAME/x`` for one of them."""
    roots = [Path(p) for p in extra]
    try:
        from models.catalog import robots_dir

        robots = robots_dir()
        roots += [robots.parent.parent, robots]  # share/ (example-robot-data) and robots/ (its packages)
    except (ImportError, FileNotFoundError):
        pass
    return roots


def resolve_uri(uri: str, roots) -> str:
    """``package://NAME/rest`` -> an absolute path under the first root that has ``NAME``."""
    if not uri.startswith("package://"):
        return uri
    name, _, rest = uri[len("package://"):].partition("/")
    for root in roots:
        if (Path(root) / name).is_dir():
            return str(Path(root) / name / rest)
    return uri


def prepare_urdf(src, *, strip_geometry: bool = True, strip_joint_dynamics: bool = True,
                 strip_mimic: bool = True, explicit_massless: bool = False,
                 package_dirs=()) -> Path:
    """Write a cleaned copy of ``src`` (cached by content and options) and return its path.

    - ``strip_geometry``: drop ``<visual>`` and ``<collision>`` (meshes are irrelevant to dynamics);
      otherwise ``package://`` URIs are made absolute;
    - ``strip_joint_dynamics``: drop ``<dynamics>`` (damping, friction) and ``<safety_controller>``;
    - ``strip_mimic``: drop ``<mimic>`` (the convention treats mimic joints as independent);
    - ``explicit_massless``: give links without ``<inertial>`` an explicit zero mass and inertia
      (PyBullet and DART otherwise give them 1 kg and unit inertia).
    """
    src = Path(src)
    try:
        data = src.read_bytes()
    except OSError as exc:
        raise URDFError(src, "<robot>", f"cannot read: {exc.strerror or exc}") from exc
    options = (strip_geometry, strip_joint_dynamics, strip_mimic, explicit_massless, tuple(map(str, package_dirs)))
    key = hashlib.sha1(data + repr(options).encode() + str(src.resolve()).encode()).hexdigest()[:16]
    dst = CACHE / key / src.name
    if dst.is_file():
        return dst
    try:
        root = etree.fromstring(data, parser=etree.XMLParser(remove_comments=True, huge_tree=True))
    except etree.XMLSyntaxError as exc:
        raise URDFError(src, "<robot>", f"not well-formed XML: {exc}") from exc
    roots = package_roots(package_dirs) + [src.parent]
    for link in root.iter("link"):
        if strip_geometry:
            for tag in ("visual", "collision"):
                for el in link.findall(tag):
                    link.remove(el)
        if explicit_massless and link.find("inertial") is None:
            inertial = etree.SubElement(link, "inertial")
            etree.SubElement(inertial, "mass", value="0")
            etree.SubElement(inertial, "inertia", ixx="0", ixy="0", ixz="0", iyy="0", iyz="0", izz="0")
    for mesh in root.iter("mesh"):
        if mesh.get("filename"):
            mesh.set("filename", resolve_uri(mesh.get("filename"), roots))
    for joint in root.iter("joint"):
        for tag, on in (("dynamics", strip_joint_dynamics), ("safety_controller", strip_joint_dynamics),
                        ("mimic", strip_mimic)):
            if on:
                for el in joint.findall(tag):
                    joint.remove(el)
    for tag in ("gazebo", "transmission"):
        for el in root.findall(tag):
            root.remove(el)
    dst.parent.mkdir(parents=True, exist_ok=True)
    tmp = dst.with_suffix(".tmp")
    tmp.write_bytes(etree.tostring(root, xml_declaration=True, encoding="utf-8", pretty_print=True))
    tmp.replace(dst)
    return dst
