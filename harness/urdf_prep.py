"""Rewrite a URDF for an engine's importer, so that the engine reads the dynamics the URDF states.

Engines import more than rigid-body parameters (damping, friction, mimic couplings), need files
they cannot find (``package://`` URIs), or choke on meshes that dynamics never uses. Every adapter
passes its URDF through :func:`prepare_urdf` with the options its importer needs; what each option
changes is listed in the report as part of the comparison mode.

The copies live in a private folder of this user (:data:`CACHE`, mode 0700; ``RBD_HARNESS_URDF_CACHE``
moves it), named by the hash of their content and checked against it before each use: a copy that was
edited, or a file, link or folder planted in its place, is named in a warning, removed and written
again, never used. ``--fresh`` (:func:`clear`) writes every copy a run uses again, atomically, rather
than deleting the folder: another run reading the same copies at that moment sees the old file or
the new one, never none.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import stat
import tempfile
import time
import warnings
from pathlib import Path

from lxml import etree

from reference.model import URDFError

CACHE = Path(os.environ.get("RBD_HARNESS_URDF_CACHE")
             or Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "rbd-harness" / "urdf")


def private_dir() -> Path:
    """:data:`CACHE`, created with mode 0700; refused (``PermissionError`` saying what to do) if it is a
    link, not a folder, not this user's, or open to others."""
    CACHE.mkdir(mode=0o700, parents=True, exist_ok=True)
    st = os.lstat(CACHE)
    if not stat.S_ISDIR(st.st_mode) or st.st_uid != os.getuid() or st.st_mode & 0o077:
        raise PermissionError(f"{CACHE}: the folder of prepared URDF copies is not a private folder of this user "
                              f"(mode {stat.filemode(st.st_mode)}, owner uid {st.st_uid}); remove it, or set "
                              "RBD_HARNESS_URDF_CACHE to another path")
    return CACHE


REWRITE_VAR = "RBD_HARNESS_URDF_REWRITE"  # set by clear(): this process and the workers it starts rewrite every copy
UNUSED_SECONDS = 7 * 24 * 3600  # a copy folder not written or read for this long is removed by clear()


def clear() -> None:
    """``--fresh``: every copy this process and its workers use is written again (:func:`store`),
    and copy folders unused for :data:`UNUSED_SECONDS` are removed. Nothing a run beside this one
    may be reading is deleted."""
    os.environ[REWRITE_VAR] = "1"
    if not CACHE.is_dir() or CACHE.is_symlink():
        return
    for folder in CACHE.iterdir():
        try:
            if time.time() - max(os.lstat(folder).st_mtime, os.lstat(folder).st_atime) > UNUSED_SECONDS:
                _remove(folder)
        except OSError:  # removed by another run meanwhile
            pass


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path)
    else:
        path.unlink()


def store(data: bytes, name: str) -> Path:
    """``data`` as ``CACHE/<hash of data>/name``: the existing file if it is a regular file with exactly
    this content, else written afresh (temp file + rename) after a warning naming what was there."""
    folder = private_dir() / hashlib.sha256(data).hexdigest()[:24]
    dst = folder / name
    try:
        if (not os.environ.get(REWRITE_VAR) and stat.S_ISDIR(os.lstat(folder).st_mode)
                and stat.S_ISREG(os.lstat(dst).st_mode) and dst.read_bytes() == data):
            return dst
    except OSError:
        pass
    for path, what in ((folder, "folder"), (dst, "copy")):
        if os.path.lexists(path) and (path is dst or not stat.S_ISDIR(os.lstat(path).st_mode)) \
                and not _is_copy(path, data):
            warnings.warn(f"{path}: a prepared URDF {what} that does not match its content hash (edited or "
                          "planted); removed and written again", stacklevel=2)
            _remove(path)
    folder.mkdir(mode=0o700, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=folder, prefix=".tmp-")
    with os.fdopen(fd, "wb") as f:
        f.write(data)
    os.replace(tmp, dst)
    return dst


def _is_copy(path: Path, data: bytes) -> bool:
    """``path`` is a regular file (not a link) holding exactly ``data``: a good copy, rewritten in place."""
    try:
        return stat.S_ISREG(os.lstat(path).st_mode) and path.read_bytes() == data
    except OSError:
        return False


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
    """Write a cleaned copy of ``src`` (:func:`store`: named by its content) and return its path.

    - ``strip_geometry``: drop ``<visual>`` and ``<collision>`` (meshes are irrelevant to dynamics);
      otherwise mesh paths are made absolute (``package://`` URIs, and relative paths against the
      folder of ``src``, so that they still resolve from the copy);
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
            mesh.set("filename", _absolute(resolve_uri(mesh.get("filename"), roots), src.parent))
    for joint in root.iter("joint"):
        for tag, on in (("dynamics", strip_joint_dynamics), ("safety_controller", strip_joint_dynamics),
                        ("mimic", strip_mimic)):
            if on:
                for el in joint.findall(tag):
                    joint.remove(el)
    for tag in ("gazebo", "transmission"):
        for el in root.findall(tag):
            root.remove(el)
    return store(etree.tostring(root, xml_declaration=True, encoding="utf-8", pretty_print=True), src.name)


def _absolute(filename: str, folder: Path) -> str:
    """A relative mesh path resolved against the URDF's folder; a URI (``file://``, an unresolved
    ``package://``) or an absolute path as it is."""
    if "://" in filename or Path(filename).is_absolute():
        return filename
    return str((folder / filename).resolve())
