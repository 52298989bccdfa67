"""What the reader accepts that is unusual but valid: huge files, deep chains, robots without moving
joints, a zero-mass link with rotational inertia (kept, with a warning); and the catalog robots it
refuses, each for its reason."""

from __future__ import annotations

import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

import reference as rd
from models import synthetic
from models.catalog import catalog, get

DATA = Path(__file__).parent / "data"


def test_a_20_mb_comment_and_text_node_load_as_the_same_robot_silently(tmp_path, capfd):
    text = synthetic.serial_chain_urdf(3)
    padded = text.replace("<robot ", f"<!-- {'x' * 20_000_000} -->\n<robot ", 1)
    padded = padded.replace("</robot>", f"<gazebo><plugin>{'y' * 20_000_000}</plugin></gazebo></robot>", 1)
    path = synthetic.write(padded, tmp_path / "padded.urdf")
    assert path.stat().st_size > 40e6  # each above libxml2's default limit of 10 MB for one text node
    model, plain = rd.load_urdf(path), rd.load_urdf(synthetic.write(text, tmp_path / "plain.urdf"))
    assert model.joint_names == plain.joint_names == ["joint1", "joint2", "joint3"]
    np.testing.assert_array_equal(model.body_inertia, plain.body_inertia)
    assert capfd.readouterr() == ("", "")  # no parser fallback, no log line


def test_a_chain_deeper_than_the_recursion_limit_loads_in_order(tmp_path):
    n = sys.getrecursionlimit() + 500  # a recursive tree walk raises RecursionError here
    model = rd.load_urdf(synthetic.write(synthetic.serial_chain_urdf(n), tmp_path / "chain.urdf"))
    assert model.nv == n and model.joint_names == [f"joint{i}" for i in range(1, n + 1)]
    assert [j.parent for j in model.joints] == list(range(-1, n - 1))
    assert model.links[f"link{n}"][0] == n - 1


def test_one_link_robot_has_no_coordinates_and_its_link_on_the_world():
    model = rd.load_urdf(DATA / "one_link.urdf")
    assert (model.nq, model.nv, model.n_bodies) == (0, 0, 0) and model.body_names == [] == model.joint_names
    assert list(model.links) == ["base"] and model.links["base"][0] == -1
    np.testing.assert_array_equal(model.links["base"][1], np.eye(4))
    assert model.body_inertia.shape == (0, 6, 6) and model.mass == 0.0  # welded to the world: nothing moves


def test_one_link_robot_with_a_floating_base_is_one_free_body():
    model = rd.load_urdf(DATA / "one_link.urdf", floating_base=True)
    assert (model.nq, model.nv, model.joint_names) == (7, 6, ["root_joint"])
    assert model.mass == 2.0 and model.links["base"][0] == 0


def test_all_fixed_robot_keeps_every_link_pose_on_the_world():
    model = rd.load_urdf(DATA / "all_fixed.urdf")
    assert (model.nq, model.nv) == (0, 0) and model.body_names == []
    assert set(model.links) == {"base", "post", "sensor"} and {b for b, _ in model.links.values()} == {-1}
    np.testing.assert_allclose(model.links["post"][1][:3, 3], [0, 0, 0.5])
    T = model.links["sensor"][1]
    np.testing.assert_allclose(T[:3, 3], [0.1, 0, 0.5], atol=1e-15)
    np.testing.assert_allclose(T[:3, :3], [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-15)


def _zero_mass_link(tmp_path, inertia):
    ixx, iyy, izz = inertia
    return synthetic.write(
        '<robot name="r"><link name="a"/><link name="b"><inertial><mass value="1"/>'
        '<inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link>'
        f'<link name="foot"><inertial><mass value="0"/><inertia ixx="{ixx}" ixy="0" ixz="0" iyy="{iyy}" iyz="0" '
        f'izz="{izz}"/></inertial></link>'
        '<joint name="j" type="continuous"><parent link="a"/><child link="b"/><axis xyz="0 0 1"/></joint>'
        '<joint name="f" type="fixed"><parent link="b"/><child link="foot"/></joint></robot>', tmp_path / "r.urdf")


def test_zero_mass_with_rotational_inertia_warns_and_is_kept(tmp_path):
    with pytest.warns(rd.URDFWarning, match=r"link 'foot' <inertial>: zero mass with non-zero rotational inertia"):
        model = rd.load_urdf(_zero_mass_link(tmp_path, (0.1, 0.2, 0.3)))
    np.testing.assert_allclose(model.body_inertia[0, :3, :3], np.diag([1.1, 1.2, 1.3]))  # kept as written
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a massless link without inertia is the URDF default: no warning
        rd.load_urdf(_zero_mass_link(tmp_path, (0, 0, 0)))


def test_bolt_feet_are_the_catalog_case_of_zero_mass_with_inertia():
    with pytest.warns(rd.URDFWarning, match="zero mass with non-zero rotational inertia") as record:
        rd.load_urdf(get("bolt").path, floating_base=True)
    assert any("FOOT" in str(w.message) for w in record)


# the catalog robots the reader refuses, and why: each is broken as shipped
REFUSED = {
    "alex_psyonic_hands": "joint 'Left_index_q2' <mimic>: mimics joint 'index_q1', which is not defined",
    "romeo_laas_small": "link 'body' <inertial>: inertia is not positive semi-definite",
    "tiago": "link 'base_antenna_left_link' <inertial>: inertia is not positive semi-definite",
    "tiago_dual": "link 'base_antenna_left_link' <inertial>: inertia is not positive semi-definite",
    "tiago_no_hand": "link 'base_antenna_left_link' <inertial>: inertia is not positive semi-definite",
    "ur3": "<robot>: required attribute 'name' is missing",  # an empty <robot/> stub
}


def test_catalog_loads_except_the_broken_robots_each_for_its_reason():
    refused = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", rd.URDFWarning)
        for name, robot in catalog().items():
            try:
                rd.load_urdf(robot.path, floating_base=robot.floating_base)
            except rd.URDFError as exc:
                refused[name] = str(exc)
    assert set(refused) == set(REFUSED)
    for name, reason in REFUSED.items():
        assert refused[name].startswith(f"{get(name).path}: {reason}")
