"""The reader refuses every broken input of the project's hostile corpus with one line naming file,
element and reason (issue 9): the URDFs in ``tests/data/hostile/<class>/`` (each states what it
expects in an ``<!-- expect: element | reason -->`` comment), and hostile paths made at test time."""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import socket
import subprocess
import sys
import threading
from pathlib import Path

import pytest

import reference as rd
from models import synthetic

HOSTILE = Path(__file__).parent / "data" / "hostile"
CORPUS = sorted(p for p in HOSTILE.rglob("*") if p.is_file())
EXPECT = re.compile(r"<!-- expect: (.*?) \| (.*?) -->")
ROOT = Path(__file__).parents[1]
# root reads any folder: a child without the override of file permissions sees what a user sees
SETPRIV = ["setpriv", "--bounding-set=-dac_override,-dac_read_search", "--inh-caps=-dac_override,-dac_read_search"]


def expected(path: Path) -> tuple[str, str]:
    match = EXPECT.search(path.read_text(errors="replace"))
    assert match, f"{path} states no <!-- expect: element | reason -->"
    return match[1], match[2]


def _locked_folder(tmp_path):
    folder = tmp_path / "locked"
    folder.mkdir()
    shutil.copy(HOSTILE.parent / "one_link.urdf", folder / "robot.urdf")
    folder.chmod(0o600)  # readable, but no search (x) permission: the file inside cannot be reached
    return folder / "robot.urdf"


def _unreadable_file(tmp_path):
    path = tmp_path / "robot.urdf"
    shutil.copy(HOSTILE.parent / "one_link.urdf", path)
    path.chmod(0o200)
    return path


def _socket(tmp_path):
    server = socket.socket(socket.AF_UNIX)
    server.bind(str(tmp_path / "s"))
    return tmp_path / "s"


def _symlink_loop(tmp_path):
    (tmp_path / "a.urdf").symlink_to(tmp_path / "b.urdf")
    (tmp_path / "b.urdf").symlink_to(tmp_path / "a.urdf")
    return tmp_path / "a.urdf"


def _fifo(tmp_path):
    path = tmp_path / "robot.urdf"
    os.mkfifo(path)

    def unblock():  # should a regression open the FIFO, this writer ends its wait: a failure, not a hang
        with contextlib.suppress(OSError):
            os.close(os.open(path, os.O_WRONLY | os.O_NONBLOCK))

    timer = threading.Timer(10, unblock)
    timer.daemon = True
    timer.start()
    return path


# case -> (make the path in tmp_path, the reason); the element is <robot> (the file as a whole)
PATHS = {
    "directory": (lambda tmp: tmp, "is a directory"),
    "fifo": (_fifo, "is a FIFO, not a file"),  # opening it would block: it must not be opened
    "device": (lambda tmp: Path(os.devnull), "is a character device, not a file"),
    "missing": (lambda tmp: tmp / "nope.urdf", "cannot read: no such file or directory"),
    "empty file": (lambda tmp: synthetic.write("", tmp / "empty.urdf"), "the file is empty"),
    "name too long": (lambda tmp: tmp / ("x" * 300 + ".urdf"), "cannot read: file name too long"),
    "under a file": (lambda tmp: Path(__file__) / "robot.urdf", "cannot read: not a directory"),
    "symlink loop": (_symlink_loop, "cannot read: too many levels of symbolic links"),
    "folder without search permission": (_locked_folder, "cannot read: permission denied (a folder on the path "
                                         "lacks search permission)"),
    "unreadable file": (_unreadable_file, "cannot read: permission denied"),
    "socket": (_socket, "is a socket, not a file"),
}
AS_USER = {"folder without search permission", "unreadable file"}  # root would read them


def _unprivileged() -> list[str]:
    """The command prefix that runs a child as a user, not as root, whose file permissions apply."""
    if os.geteuid() != 0:
        return []
    if shutil.which("setpriv") is None:
        pytest.skip("running as root without setpriv: root reads a folder without search permission")
    return SETPRIV


def _load_error(path: Path, case: str = "") -> str:
    """The message of the URDFError that ``rd.load_urdf(path)`` raises (in a child where the case needs
    a user's file permissions)."""
    if case in AS_USER:
        code = "import sys, reference as rd\ntry:\n    rd.load_urdf(sys.argv[1])\nexcept rd.URDFError as e:\n    print(e)"
        out = subprocess.run([*_unprivileged(), sys.executable, "-c", code, str(path)], cwd=ROOT,
                             capture_output=True, text=True, timeout=60)
        assert out.returncode == 0 and out.stderr == "", out.stderr
        return out.stdout.strip()
    with pytest.raises(rd.URDFError) as err:
        rd.load_urdf(path)
    return str(err.value)


@pytest.mark.parametrize("path", CORPUS, ids=lambda p: str(p.relative_to(HOSTILE)))
def test_corpus_file_is_refused_naming_file_element_and_reason(path):
    element, reason = expected(path)
    message = _load_error(path)
    assert message.startswith(f"{path}: {element}: "), message
    assert reason in message.removeprefix(f"{path}: {element}: ") and "\n" not in message


@pytest.mark.parametrize("case", PATHS)
def test_hostile_path_is_refused_saying_what_it_is(tmp_path, case):
    make, reason = PATHS[case]
    path = make(tmp_path)
    message = _load_error(path, case)
    assert message == f"{path}: <robot>: {reason}"


def _check(path: Path, prefix=()) -> subprocess.CompletedProcess:
    return subprocess.run([*prefix, sys.executable, "-m", "harness.cli", "check", str(path)], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)


# one corpus file per class, and one hostile path (each class of path needs the same CLI handling)
CLASSES = {p.parent.name: p for p in reversed(CORPUS)}


@pytest.mark.parametrize("case", sorted(CLASSES) + ["fifo", "folder without search permission"])
def test_harness_check_exits_2_with_one_line_naming_file_and_element(tmp_path, case):
    if case in CLASSES:
        path, prefix = CLASSES[case], ()
        element, _ = expected(path)
    else:
        path, element = PATHS[case][0](tmp_path), "<robot>"
        prefix = _unprivileged() if case in AS_USER else ()
    out = _check(path, prefix)
    assert out.returncode == 2, out.stdout + out.stderr
    assert out.stderr.count("\n") == 1 and "Traceback" not in out.stderr + out.stdout, out.stderr
    assert f"{path}: {element}: " in out.stderr


def test_a_long_mimic_cycle_is_named_in_one_short_line(tmp_path):
    n = 2000  # every joint mimics the next, the last the first
    links = "".join(f'<link name="l{i}"/>' for i in range(n + 1))
    joints = "".join(f'<joint name="j{i}" type="continuous"><parent link="l{i - 1}"/><child link="l{i}"/>'
                     f'<mimic joint="j{i % n + 1}"/></joint>' for i in range(1, n + 1))
    path = synthetic.write(f'<robot name="ring">{links}{joints}</robot>', tmp_path / "ring.urdf")
    message = _load_error(path)
    assert message == f"{path}: joint 'j1' <mimic>: a mimic cycle: j1 -> j2 -> j3 -> ({n - 4} more) -> j{n} -> j1"
