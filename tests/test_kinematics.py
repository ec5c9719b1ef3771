"""Forward kinematics and partial Jacobians."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import central_difference, random_chain
from controllers import SerialChain, compute_point_jacobian, forward_kinematics, planar_arm
from controllers.kinematics import compute_ee_jacobian


@pytest.mark.parametrize("n", [2, 7, 15, 40])
@pytest.mark.parametrize("planar", [True, False])
def test_point_jacobian_matches_central_differences(rng: np.random.Generator, n: int, planar: bool) -> None:
    chain = planar_arm(n) if planar else random_chain(rng, n)
    for _ in range(3):
        q = rng.uniform(-np.pi, np.pi, n)
        pose = forward_kinematics(chain, q)
        link = int(rng.integers(n))
        t = rng.uniform()
        # A point fixed in the link frame, tracked through FD by its local coordinates.
        local = chain.link_segments[link, 0] + t * (chain.link_segments[link, 1] - chain.link_segments[link, 0])
        point = pose.joint_origins[link] + pose.link_rotations[link] @ local

        def world_point(qq: np.ndarray, local: np.ndarray = local, link: int = link) -> np.ndarray:
            p = forward_kinematics(chain, qq)
            return p.joint_origins[link] + p.link_rotations[link] @ local

        numeric = central_difference(world_point, q)
        analytic = compute_point_jacobian(pose, link, point)
        np.testing.assert_allclose(analytic, numeric, atol=1e-8)
        assert np.all(analytic[:, link + 1 :] == 0.0)


@pytest.mark.parametrize("n", [2, 7, 15, 40])
def test_ee_jacobian_matches_central_differences(rng: np.random.Generator, n: int) -> None:
    chain = random_chain(rng, n)
    q = rng.uniform(-np.pi, np.pi, n)
    numeric = central_difference(lambda qq: forward_kinematics(chain, qq).ee_position, q)
    np.testing.assert_allclose(compute_ee_jacobian(chain, forward_kinematics(chain, q)), numeric, atol=1e-8)


def test_planar_arm_matches_cumulative_angles(rng: np.random.Generator) -> None:
    chain = planar_arm(15, 0.2)
    q = rng.uniform(-1.0, 1.0, 15)
    heading = np.pi / 2 + np.cumsum(q)  # q = 0 points along +y
    joints = np.concatenate([[0.0], np.cumsum(0.2 * np.cos(heading))]), np.concatenate([[0.0], np.cumsum(0.2 * np.sin(heading))])
    pose = forward_kinematics(chain, q)
    np.testing.assert_allclose(pose.joint_origins[:, 0], joints[0][:-1], atol=1e-12)
    np.testing.assert_allclose(pose.joint_origins[:, 1], joints[1][:-1], atol=1e-12)
    np.testing.assert_allclose(pose.ee_position, [joints[0][-1], joints[1][-1], 0.0], atol=1e-12)
    assert chain.is_planar


def test_planar_arm_starts_upright_and_stretched() -> None:
    pose = forward_kinematics(planar_arm(15, 0.2), np.zeros(15))
    np.testing.assert_allclose(pose.ee_position, [0.0, 3.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(pose.link_segments[:, :, 0], 0.0, atol=1e-12)


def test_rotations_stay_orthonormal(rng: np.random.Generator) -> None:
    chain = random_chain(rng, 40)
    pose = forward_kinematics(chain, rng.uniform(-np.pi, np.pi, 40))
    for rotation in pose.link_rotations:
        np.testing.assert_allclose(rotation @ rotation.T, np.eye(3), atol=1e-12)


@pytest.mark.parametrize(
    "q, message",
    [
        (np.zeros(14), r"q must have shape \(15,\), got shape \(14,\)"),
        (np.full(15, np.nan), "q must be finite, got nan at index 0"),
        (np.r_[np.zeros(14), np.inf], "q must be finite, got inf at index 14"),
        ("abc", "q must be numeric"),
    ],
)
def test_bad_configurations_raise_value_error_naming_the_value(q: object, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        forward_kinematics(planar_arm(), q)  # type: ignore[arg-type]


def test_bad_jacobian_arguments_raise() -> None:
    pose = forward_kinematics(planar_arm(3), np.zeros(3))
    with pytest.raises(ValueError, match=r"link must be an integer in \[0, 3\), got 3"):
        compute_point_jacobian(pose, 3, np.zeros(3))
    with pytest.raises(ValueError, match="point must be finite"):
        compute_point_jacobian(pose, 0, [0.0, np.nan, 0.0])


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"n_links": 0}, "n_links must be an integer >= 1, got 0"),
        ({"link_length": -0.2}, "link_length must be > 0, got -0.2"),
        ({"link_radius": -0.01}, "link_radius must be >= 0, got -0.01"),
        ({"joint_limit": 0.0}, "joint_limit must be > 0"),
    ],
)
def test_bad_planar_arm_arguments_raise(kwargs: dict[str, float], message: str) -> None:
    with pytest.raises(ValueError, match=message):
        planar_arm(**kwargs)  # type: ignore[arg-type]


def test_bad_chain_arrays_raise() -> None:
    good = planar_arm(3)
    with pytest.raises(ValueError, match="link_radii must be >= 0"):
        SerialChain(
            good.joint_positions,
            good.joint_rotations,
            good.joint_axes,
            good.link_segments,
            [0.0, -1.0, 0.0],
            good.ee_point,
            good.joint_limits,
        )
    with pytest.raises(ValueError, match=r"joint_axes\[1\] must be a nonzero vector"):
        SerialChain(
            good.joint_positions,
            good.joint_rotations,
            [[0, 0, 1], [0, 0, 0], [0, 0, 1]],
            good.link_segments,
            good.link_radii,
            good.ee_point,
            good.joint_limits,
        )
    with pytest.raises(ValueError, match=r"joint_limits\[0\] must satisfy lower < upper"):
        SerialChain(
            good.joint_positions,
            good.joint_rotations,
            good.joint_axes,
            good.link_segments,
            good.link_radii,
            good.ee_point,
            [[1, -1], [-1, 1], [-1, 1]],
        )
    with pytest.raises(ValueError, match=r"joint_rotations\[0\] must be a rotation matrix"):
        SerialChain(
            good.joint_positions,
            2 * good.joint_rotations,
            good.joint_axes,
            good.link_segments,
            good.link_radii,
            good.ee_point,
            good.joint_limits,
        )
