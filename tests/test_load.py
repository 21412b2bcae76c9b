"""tddob.model.load.load_robot: the one name-or-path loader with package folders and locks."""

from __future__ import annotations

import pytest

from tddob.errors import UnknownNameError
from tddob.model.load import load_robot, looks_like_path
from tddob.model.robot import Robot


def test_name_and_path_give_the_same_arm() -> None:
    by_name = load_robot("two_link")
    by_path = load_robot(str(by_name.source.path))
    assert by_name.nv == by_path.nv == 2
    assert by_name.joint_names == by_path.joint_names
    assert looks_like_path("robots/x.urdf") and not looks_like_path("two_link")


def test_unknown_name_lists_the_closest() -> None:
    with pytest.raises(UnknownNameError, match="closest first\\): two_link"):
        load_robot("two_lnk")


def test_cache_returns_the_same_object_only_when_asked() -> None:
    a = load_robot("two_link", cache=True)
    assert load_robot("two_link", cache=True) is a
    assert load_robot("two_link") is not a


@pytest.mark.slow
def test_locks_add_to_a_catalog_arms_own_and_unknown_ones_are_named() -> None:
    panda = Robot.from_name("panda")
    assert panda.nv == 7
    fewer = load_robot("panda", locked_joints=["panda_joint7"])
    assert fewer.nv == 6  # the fingers stay locked
    assert set(panda.locked_joints) < set(fewer.locked_joints)
    with pytest.raises(UnknownNameError) as e:
        load_robot("panda", locked_joints=["nojoint"])
    msg = str(e.value)
    assert "'nojoint'" in msg and "mimic" not in msg and "\n" not in msg
