"""The URDF reader: conventions (joint order, fusion, massless links, mimic) and bad input."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import reference as rd
from models import synthetic
from models.catalog import DEFAULT_ROBOTS, catalog, get

from .conftest import random_tree_model

LINK = '<link name="{}"><inertial><mass value="1"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link>'


def urdf(tmp_path, body, name="bad.urdf"):
    path = tmp_path / name
    path.write_text(f'<?xml version="1.0"?><robot name="r">{body}</robot>')
    return path


def joint(name, parent, child, jtype="revolute", axis="0 0 1"):
    return (f'<joint name="{name}" type="{jtype}"><parent link="{parent}"/><child link="{child}"/>'
            f'<axis xyz="{axis}"/></joint>')


BAD = {
    "cycle": (LINK.format("a") + LINK.format("b") + joint("j1", "a", "b") + joint("j2", "b", "a"),
              "no root link: the joints form a cycle"),
    "two parents": (LINK.format("a") + LINK.format("b") + LINK.format("c") + joint("j1", "a", "c") + joint("j2", "b", "c"),
                    "already the child of joint 'j1'"),
    "two roots": (LINK.format("a") + LINK.format("b"), "2 root links"),
    "missing child": (LINK.format("a") + joint("j1", "a", "ghost"), "joint 'j1': child link 'ghost' is not defined"),
    "missing parent": (LINK.format("a") + joint("j1", "ghost", "a"), "joint 'j1': parent link 'ghost' is not defined"),
    "unknown type": (LINK.format("a") + LINK.format("b") + joint("j1", "a", "b", "hinge"), "joint 'j1': unknown joint type 'hinge'"),
    "zero axis": (LINK.format("a") + LINK.format("b") + joint("j1", "a", "b", axis="0 0 0"), "joint 'j1' <axis>: axis [0.0, 0.0, 0.0] has zero length"),
    "nan axis": (LINK.format("a") + LINK.format("b") + joint("j1", "a", "b", axis="0 nan 1"), "joint 'j1' <axis>: axis is not finite"),
    "negative mass": ('<link name="a"><inertial><mass value="-2"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link>',
                      "link 'a' <inertial>: negative mass -2.0"),
    "indefinite inertia": ('<link name="a"><inertial><mass value="1"/><inertia ixx="1" ixy="0" ixz="0" iyy="-1" iyz="0" izz="1"/></inertial></link>',
                           "link 'a' <inertial>: inertia is not positive semi-definite"),
    "nan mass": ('<link name="a"><inertial><mass value="nan"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link>',
                 "link 'a' <inertial>: mass is not finite"),
}


@pytest.mark.parametrize("case", BAD)
def test_bad_urdf_raises_one_error_naming_file_element_reason(tmp_path, case):
    body, message = BAD[case]
    path = urdf(tmp_path, body)
    with pytest.raises(rd.URDFError) as err:
        rd.load_urdf(path)
    assert str(path) in str(err.value) and message in str(err.value)
    assert "\n" not in str(err.value)


def test_unreadable_and_malformed_files(tmp_path):
    with pytest.raises(rd.URDFError, match="cannot read: no such file"):
        rd.load_urdf(tmp_path / "nope.urdf")
    path = tmp_path / "broken.urdf"
    path.write_text('<robot name="r"><link name="a"')
    with pytest.raises(rd.URDFError, match=r"broken\.urdf: <robot>: not well-formed XML"):
        rd.load_urdf(path)
    path.write_text("<robot><link/></robot>")  # ur3.urdf of example-robot-data is such a stub
    with pytest.raises(rd.URDFError, match="<robot>: required attribute 'name' is missing"):
        rd.load_urdf(path)


def test_triangle_inequality_is_a_warning_not_a_fix(tmp_path):
    path = urdf(tmp_path, '<link name="a"/><link name="b"><inertial><mass value="1"/>'
                '<inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="3"/></inertial></link>' + joint("j", "a", "b"))
    with pytest.warns(rd.URDFWarning, match="triangle inequality"):
        model = rd.load_urdf(path)
    assert rd.crba(model, np.zeros(1))[0, 0] == pytest.approx(3.0)  # kept as written


def test_massless_link_and_singular_joint(tmp_path):
    path = urdf(tmp_path, '<link name="a"/><link name="b"/>' + joint("j", "a", "b"))
    with pytest.warns(rd.URDFWarning, match="joint 'j': moves no inertia"):
        model = rd.load_urdf(path)
    assert model.mass == 0.0  # no <inertial>: massless, as the URDF specification says


DATA = Path(__file__).parent / "data"


def test_joints_moving_no_inertia_are_those_whose_column_of_M_is_zero_at_every_q():
    with pytest.warns(rd.URDFWarning, match="singular at every q"):
        model = rd.load_urdf(DATA / "massless_hand.urdf")
    singular = model.joints_moving_no_inertia()
    assert singular == ["elbow", "wrist", "finger"]  # a point mass on the elbow's axis, then a massless hand
    M = rd.crba(model, rd.random_configuration(model, np.random.default_rng(3), 5))
    zero = [model.joint(name).v_index for name in singular]
    # zero columns but for CRBA's rounding (5e-18 for the elbow's point mass), the shoulder's not
    assert np.abs(M[:, :, zero]).max() < 1e-15 * np.abs(M).max() and (M[:, 0, 0] > 0.1).all()


def test_a_massless_link_with_inertia_about_its_joint_keeps_M_regular(tmp_path):
    # mass 0 but a rotational inertia (MuJoCo refuses such a body): its joint's column is not zero
    hand = '<link name="b"><inertial><mass value="0"/><inertia ixx="0.005" ixy="0" ixz="0" iyy="0.005" iyz="0" izz="0.01"/></inertial></link>'
    model = rd.load_urdf(urdf(tmp_path, LINK.format("a") + hand + joint("j", "a", "b")))
    assert model.joints_moving_no_inertia() == []
    assert rd.crba(model, np.zeros(1))[0, 0] == pytest.approx(0.01)


def test_joint_order_is_depth_first_in_document_order(tmp_path):
    # root has children x (first in the file) and y; x has child x2: order x, x2, y
    body = "".join(LINK.format(n) for n in ("r", "x", "y", "x2")) + joint("jx", "r", "x") + joint("jy", "r", "y") \
        + joint("jx2", "x", "x2")
    model = rd.load_urdf(urdf(tmp_path, body, "order.urdf"))
    assert model.joint_names == ["jx", "jx2", "jy"]


def test_fixed_joints_fuse_but_links_stay_addressable(tmp_path):
    body = LINK.format("a") + LINK.format("b") + LINK.format("c") + joint("j", "a", "b") \
        + '<joint name="weld" type="fixed"><parent link="b"/><child link="c"/><origin xyz="1 0 0"/></joint>'
    model = rd.load_urdf(urdf(tmp_path, body, "fuse.urdf"))
    assert model.n_bodies == 1 and set(model.link_names) == {"a", "b", "c"}
    assert model.mass == 2.0  # b and c fused; a is welded to the world
    pose = rd.link_poses(model, np.array([np.pi / 2]))["c"]
    np.testing.assert_allclose(pose[:3, 3], [0, 1, 0], atol=1e-15)


def test_continuous_joint_has_one_coordinate_and_floating_base_layout(tmp_path):
    model = random_tree_model(7, tmp_path, floating_base=True)
    assert model.nq == model.nv + 1 and model.joints[0].type == "floating"
    assert model.joints[0].q_index == 0 and model.joints[0].v_index == 0
    # v[:3] is the base origin's velocity in the base frame: with the base rotated 90° about z,
    # v = e_x moves the origin along world +y
    q = rd.neutral_configuration(model)
    q[3:7] = [0, 0, np.sin(np.pi / 4), np.cos(np.pi / 4)]
    v = np.zeros(model.nv)
    v[0] = 1.0
    q1 = rd.integrate(model, q, 1e-3 * v)
    np.testing.assert_allclose((q1[:3] - q[:3]) / 1e-3, [0, 1, 0], atol=1e-12)


def test_mimic_joints_are_exposed_and_independent():
    from models.catalog import get

    model = rd.load_urdf(get("panda").path)
    assert [(m.joint, m.mimicked) for m in model.mimic] == [("panda_finger_joint2", "panda_finger_joint1")]
    assert model.nv == 9  # both fingers keep their coordinate


def test_catalog_lists_every_urdf_with_unique_names():
    robots = catalog()
    assert len(robots) == len({r.path for r in robots.values()}) >= 60
    assert set(DEFAULT_ROBOTS) <= set(robots)
    assert not robots["panda"].floating_base and robots["solo12"].floating_base


def test_random_trees_have_every_joint_type(tmp_path):
    types = set()
    for seed in range(6):
        text = synthetic.random_tree_urdf(np.random.default_rng(seed), 10)
        types |= {t for t in ("revolute", "continuous", "prismatic", "fixed") if f'type="{t}"' in text}
    assert types == {"revolute", "continuous", "prismatic", "fixed"}


def test_a_replaced_model_shares_its_trees_tables_and_computes_as_a_new_one(rng):
    """``dataclasses.replace`` (the diagnosis's one changed inertia) reuses the tree tables of the model
    it copies, a model of another structure gets its own, and the copy's dynamics are a fresh model's."""
    import dataclasses

    robot = get("panda")
    model = rd.load_urdf(robot.path, robot.floating_base)
    heavier = model.body_inertia.copy()
    heavier[2] *= 1.5
    copy = dataclasses.replace(model, body_inertia=heavier)
    assert copy.tree is model.tree
    other = rd.load_urdf(get("solo12").path, True)
    assert other.tree is not model.tree and other.tree.n != model.tree.n
    fresh = rd.load_urdf(robot.path, robot.floating_base)
    fresh = dataclasses.replace(fresh, body_inertia=heavier)
    q = rd.random_configuration(model, rng, 3)
    np.testing.assert_array_equal(rd.crba(copy, q), rd.crba(fresh, q))
    assert not np.allclose(rd.crba(copy, q), rd.crba(model, q))
    quick = model.with_body_inertia(heavier)  # the same model, its joint tables shared, not rebuilt
    assert quick.tree is model.tree and quick.S_body is model.S_body
    assert set(vars(quick)) == set(vars(copy))
    for name, value in vars(copy).items():
        if isinstance(value, np.ndarray):
            np.testing.assert_array_equal(getattr(quick, name), value, err_msg=name)
    np.testing.assert_array_equal(rd.crba(quick, q), rd.crba(copy, q))
