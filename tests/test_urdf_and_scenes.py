"""The generated URDF and the random scene sampler."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pytest

from conftest import random_rotation
from controllers import planar_arm
from controllers.paper import PAPER_SETUP
from gym_newtonpf.scene_sampler import DIFFICULTIES, check_difficulty, sample_scene
from gym_newtonpf.urdf import PYBULLET_LIMIT_MARGIN, chain_to_urdf, rotation_to_rpy


def rpy_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    cr, sr, cp, sp, cy, sy = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch), np.cos(yaw), np.sin(yaw)
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    return rz @ ry @ rx


def test_rpy_round_trip(rng: np.random.Generator) -> None:
    for _ in range(50):
        rotation = random_rotation(rng)
        np.testing.assert_allclose(rpy_matrix(*rotation_to_rpy(rotation)), rotation, atol=1e-12)
    for pitch in (np.pi / 2, -np.pi / 2):  # gimbal lock
        rotation = rpy_matrix(0.3, pitch, -0.2)
        np.testing.assert_allclose(rpy_matrix(*rotation_to_rpy(rotation)), rotation, atol=1e-9)


def test_urdf_has_one_revolute_joint_and_capsule_per_link() -> None:
    chain = planar_arm(5, 0.2, 0.01)
    robot = ET.fromstring(chain_to_urdf(chain))
    assert PYBULLET_LIMIT_MARGIN > 0
    joints = [j for j in robot.iter("joint") if j.get("type") == "revolute"]
    assert [j.get("name") for j in joints] == [f"joint{k}" for k in range(5)]
    for joint, (low, high) in zip(joints, chain.joint_limits, strict=True):
        limit = joint.find("limit")
        # PyBullet's limits lie beyond the chain's, which the env enforces itself (PYBULLET_LIMIT_MARGIN).
        assert float(limit.get("lower")) == low - PYBULLET_LIMIT_MARGIN
        assert float(limit.get("upper")) == high + PYBULLET_LIMIT_MARGIN
        assert joint.find("axis").get("xyz") == "0 0 1"
    capsules = [c for c in robot.iter("collision")]
    assert len(capsules) == 5
    for collision in capsules:
        capsule = collision.find("geometry/capsule")
        assert float(capsule.get("radius")) == 0.01 and float(capsule.get("length")) == pytest.approx(0.2)


@pytest.mark.parametrize("difficulty", sorted(DIFFICULTIES))
def test_scenes_repeat_for_a_seed_and_pass_their_checks(difficulty: str) -> None:
    chain = planar_arm(15, 0.2, 0.01)
    spec = check_difficulty(difficulty)
    scenes = [sample_scene(np.random.default_rng(seed), chain, spec, PAPER_SETUP.potential_params) for seed in (1, 1, 2)]
    assert np.array_equal(scenes[0].goal, scenes[1].goal)
    assert [o.center.tolist() for o in scenes[0].obstacles] == [o.center.tolist() for o in scenes[1].obstacles]
    assert not np.array_equal(scenes[0].goal, scenes[2].goal)
    for scene in scenes:
        assert len(scene.obstacles) == spec.n_obstacles
        assert all(o.radius in spec.radii for o in scene.obstacles)
        for a in range(len(scene.obstacles)):
            for b in range(a + 1, len(scene.obstacles)):
                first, second = scene.obstacles[a], scene.obstacles[b]
                assert np.linalg.norm(first.center - second.center) >= first.radius + second.radius


def test_obstacle_count_can_be_overridden_and_bad_names_rejected() -> None:
    chain = planar_arm(15, 0.2, 0.01)
    scene = sample_scene(np.random.default_rng(0), chain, DIFFICULTIES["medium"], PAPER_SETUP.potential_params, n_obstacles=3)
    assert len(scene.obstacles) == 3
    with pytest.raises(ValueError, match="difficulty must be one of"):
        check_difficulty("impossible")
