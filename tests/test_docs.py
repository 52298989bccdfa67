"""The documentation is exact: the README's Python snippet runs as pasted, its list of report outputs
is what ``harness report`` writes, and nothing points outside the repository."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

from harness.cli import main

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()


def _section(markdown: str, title: str) -> str:
    return markdown.split(f"## {title}\n", 1)[1].split("\n## ", 1)[0]


def test_readme_python_snippet_runs_as_pasted(tmp_path):
    # the snippet after "From Python"; the CI section's pytest example is another python block
    snippets = re.findall(r"From Python[^\n]*\n\n```python\n(.*?)```", README, re.S)
    assert len(snippets) == 1
    script = tmp_path / "snippet.py"
    script.write_text(snippets[0])
    done = subprocess.run([sys.executable, str(script)], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    assert len(lines) == 2 and lines[0].startswith("panda: nq = 9, nv = 9"), done.stdout
    # numbers it measured: the reference's own round trip and Pinocchio against it, both at rounding level
    errors = [float(x) for x in re.findall(r"\d\.\de[-+]\d+", done.stdout)]
    assert len(errors) == 3 and max(errors) < 1e-9, done.stdout


def test_readme_lists_what_report_writes(tmp_path, monkeypatch):
    from harness import identities, simulate

    # every section, on the smallest workload: one robot, one time step (the files do not depend on it)
    monkeypatch.setattr(identities, "DEFAULT_ROBOTS", ("double_pendulum",))
    monkeypatch.setattr(simulate, "DEFAULT_ROBOTS", ("double_pendulum",))
    monkeypatch.setattr(simulate, "DEFAULT_DTS", (8e-3,))
    listed = set(re.findall(r"`([\w<>]+\.(?:csv|json|md|html|png|log))`", _section(README, "The report")))
    out = tmp_path / "report"
    assert main(["report", "--robots", "double_pendulum", "--engines", "pinocchio", "--samples", "2", "--modes",
                 "aligned", "--no-timing", "--out", str(out), "--cache", str(tmp_path / "cache"), "--quiet"]) == 0
    written = sorted(p.name for p in out.iterdir())
    patterns = {name: re.compile(re.escape(name).replace("<robot>", r"\w+") + "$") for name in listed}
    assert [f for f in written if not any(p.match(f) for p in patterns.values())] == [], "written, not in README"
    optional = {"engines.log"}  # only when an engine printed something
    assert [n for n, p in patterns.items() if n not in optional and not any(p.match(f) for f in written)] == [], \
        "in README, not written"


def test_nothing_points_outside_the_repository():
    tracked = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout.split()
    texts = [f for f in tracked if f.endswith((".md", ".py", ".toml", ".html")) and (ROOT / f).is_file()]
    needle = "/".join(["..", "shared"])  # the seed's folder beside a checkout (spelt so that this file has none)
    outside = [f for f in texts if needle in (ROOT / f).read_text(errors="replace")]
    assert outside == [] and len(texts) > 20


def test_equations_doc_cites_its_source_and_covers_the_reference():
    text = (ROOT / "docs" / "equations.md").read_text()
    assert "Multi-joint kinematics and dynamics" in text
    for module in ("spatial", "kinematics", "dynamics", "explicit", "lagrangian", "constraints", "pointmass",
                   "integrators"):
        assert (ROOT / "reference" / f"{module}.py").is_file() and f"reference/{module}.py" in text, module
    assert "docs/equations.md" in README


URDF = """<robot name="welded">
  <link name="base"><inertial><origin xyz="0 0 2"/><mass value="5"/>
    <inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="arm"><inertial><origin xyz="0.5 0 0"/><mass value="1"/>
    <inertia ixx="0.1" iyy="0.1" izz="0.1" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="hinge" type="revolute"><parent link="base"/><child link="arm"/><origin xyz="0 0 1"/>
    <axis xyz="0 1 0"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
</robot>
"""


def test_conventions_state_the_welded_link_rule_and_root_joint(tmp_path):
    import numpy as np

    import reference as rd

    text = (ROOT / "CONVENTIONS.md").read_text()
    assert "welded to the world" in text and "`root_joint`" in text
    path = tmp_path / "welded.urdf"
    path.write_text(URDF)
    fixed = rd.load_urdf(path, floating_base=False)
    q = np.zeros(1)  # the arm's centre of mass at (0.5, 0, 1): the 5 kg base at z = 2 does not count
    assert np.allclose(rd.center_of_mass(fixed, q), [0.5, 0, 1]) and np.isclose(rd.potential_energy(fixed, q), 9.81)
    floating = rd.load_urdf(path, floating_base=True)
    assert floating.joint_names[0] == "root_joint"
    assert np.isclose(rd.potential_energy(floating, rd.neutral_configuration(floating)), 9.81 * (5 * 2 + 1))
