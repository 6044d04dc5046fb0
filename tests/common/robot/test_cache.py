"""The robot's normalised MJCF comes from the cache when its inputs are unchanged: the same text, and a
process that only needs Pinocchio then never imports MuJoCo."""

from __future__ import annotations

import logging
import os
import subprocess
import sys

from common.robot import load_robot
from common.robot.cache import cache_key, normalised_robot_mjcf
from common.robot.normalise import normalised_mjcf

_KINEMATICS_ONLY = """
import sys
from common.robot import Kinematics, load_robot
kinematics = Kinematics(load_robot())
print(kinematics.model.nq, "mujoco" in sys.modules)
"""


def _run(cache_dir) -> str:
    env = {**os.environ, "RTAMP_CACHE_DIR": str(cache_dir)}
    done = subprocess.run(
        [sys.executable, "-c", _KINEMATICS_ONLY], env=env, capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0, done.stderr
    return done.stdout.split()


def test_a_second_process_builds_the_kinematics_from_the_cache_without_importing_mujoco(tmp_path):
    first_nq, first_imported = _run(tmp_path)
    second_nq, second_imported = _run(tmp_path)
    assert first_imported == "True", "the first process normalises the model, with MuJoCo"
    assert (second_nq, second_imported) == (first_nq, "False")
    assert len(list((tmp_path / "robots").glob("openarm-*.xml"))) == 1


def test_the_cached_text_is_the_normalised_text(tmp_path, monkeypatch):
    monkeypatch.setenv("RTAMP_CACHE_DIR", str(tmp_path))
    robot = load_robot()
    fresh = normalised_mjcf(robot.spec(), robot.mjcf_path.parent)
    assert normalised_robot_mjcf(robot) == fresh  # made and written
    assert normalised_robot_mjcf(robot) == fresh  # read back


def test_a_changed_description_is_another_entry():
    assert cache_key(load_robot(finger_kp=100.0)) == cache_key(load_robot(finger_kp=100.0))
    assert cache_key(load_robot(finger_kp=100.0)) != cache_key(load_robot(finger_kp=50.0))


def test_an_unwritable_cache_folder_still_gives_the_model_and_says_so(tmp_path, monkeypatch, caplog):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    monkeypatch.setenv("RTAMP_CACHE_DIR", str(blocker))
    robot = load_robot()
    with caplog.at_level(logging.WARNING, logger="common.robot.cache"):
        text = normalised_robot_mjcf(robot)
    assert text == normalised_mjcf(robot.spec(), robot.mjcf_path.parent)
    assert "robot model not cached" in caplog.text and str(blocker) in caplog.text
