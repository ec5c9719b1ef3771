"""The reaching environment: a redundant planar arm, obstacles, a goal."""

from __future__ import annotations

import os
import sys
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.utils import EzPickle
from numpy.typing import ArrayLike, NDArray

from controllers._validation import as_finite_array, check_positive, check_positive_int
from controllers.chain import planar_arm
from controllers.damper import gap_rows_kernel
from controllers.field import NearestObstacles, PotentialField, nearest_obstacles_packed
from controllers.paper import PAPER_SETUP
from controllers.potentials.params import PotentialParams
from controllers.sweep import compute_sweep_radii, find_sweep_entry
from gym_newtonpf.obstacle_list import COLUMNS as OBSTACLE_COLUMNS
from gym_newtonpf.obstacle_list import encode_obstacles
from gym_newtonpf.overlay import draw_goal
from gym_newtonpf.reward import RewardParams, compute_reward, point_distance, transition_reward
from gym_newtonpf.scene_sampler import SCENE_ATTEMPTS, check_difficulty, sample_scene
from gym_newtonpf.scenes import Scene, paper_scene
from gym_newtonpf.simulation import MAX_BODY_JOINTS, BulletSim

SCENES = ("random", "test1", "test2")
#: Longest arm PyBullet can simulate: one joint per link plus the fixed end-effector joint.
MAX_LINKS = MAX_BODY_JOINTS - 1
#: Seed of the trial draw that checks, at construction, that random scenes fit the arm.
TRIAL_SCENE_SEED = 0


class ReachEnv(gym.Env[dict[str, NDArray[np.float32]], NDArray[np.float32]], EzPickle):
    """A hyper-redundant planar arm reaches for a goal among circular obstacles.

    ## Description

    The arm of Safeea, Béarée and Neto (2020): ``n_links`` links of ``link_length``
    in the horizontal :math:`xy` plane, every joint turning about :math:`z`, the base
    at the origin, starting upright along :math:`+y` and fully stretched. The task
    is to bring the end effector within ``tolerance`` (0.02 m, as in the paper) of
    the goal without entering any obstacle's forbidden zone: the links must stay
    more than :math:`\\rho_0` (0.01 m) from every circle. Links may cross one
    another, as in the paper's planar arm; only obstacle zones count.

    Scenes are the paper's Test 1 or Test 2 (``scene="test1"``/``"test2"``) or
    random (``scene="random"``) at a ``difficulty`` of ``"easy"``, ``"medium"``
    (ten circles around the upper workspace, like the paper's) or ``"hard"``;
    :mod:`gym_newtonpf.scene_sampler` says how they are drawn and checked.

    PyBullet simulates the arm (:class:`~gym_newtonpf.simulation.BulletSim`),
    loaded from a URDF generated from the same
    :class:`~controllers.chain.SerialChain` that :mod:`controllers` uses.

    ## Action space

    ``Box(-1, 1, (n_links,), float32)``: the change of every joint's position target,
    in units of ``max_joint_step`` [rad]. The target is the measured angle plus
    ``action * max_joint_step``, each joint stopped at the chain's limit (:math:`\\pm\\pi`;
    PyBullet's own limits lie beyond, never reached); PyBullet's position control then tracks it over
    ``substeps`` physics steps of ``timestep`` seconds (one control tick lasts
    ``dt = substeps * timestep``, 1/60 s by default). An action with the wrong shape,
    a NaN, or an entry outside [-1, 1] raises ``ValueError``.

    ## Observation space

    A ``Dict`` for goal-conditioned agents (SB3's HER), float32, SI units:

    | key | index | meaning | unit |
    |---|---|---|---|
    | ``observation`` | ``[0, n)`` | joint angles :math:`q` | rad |
    | | ``[n, 2n)`` | last joint step :math:`q_t - q_{t-1}` | rad |
    | | ``[2n, 2n+3)`` | end-effector position | m |
    | | ``[2n+3, 3n+3)`` | per link: clearance :math:`\\min_j \\rho_{(i,j)} - \\rho_0`, capped at ``sensing_range`` | m |
    | | ``[3n+3, 6n+3)`` | per link: vector to its nearest obstacle (link-major, x y z), 0 beyond the range | m |
    | ``achieved_goal`` | ``[0, 3)`` | end-effector position | m |
    | ``desired_goal`` | ``[0, 3)`` | goal position | m |
    | ``obstacles`` | ``[0, 5K)`` | with ``obstacle_slots=K > 0`` only: per obstacle, centre x y z, bounding radius, 1 | m |
    | ``gap_rows`` | ``[0, n^2)`` | with ``gap_rows=True`` only: per link, each joint's closing of its nearest gap | m |

    The ``obstacles`` rows are ordered nearest the base first, and zero rows pad
    the set to ``K`` (:mod:`gym_newtonpf.obstacle_list`). ``gap_rows`` is the
    geometry the expert's velocity damper reads: row :math:`i` is
    :math:`-\\hat n_i^\\top J_i\\, \\Delta q_{max}`, so that an action :math:`a`
    closes link :math:`i`'s gap by about ``gap_rows[i] @ a`` metres in one tick
    (:func:`controllers.damper.compute_gap_rows`); rows are link-major, and zero
    for a link whose nearest obstacle lies beyond ``sensing_range``.

    ## Rewards

    Ordered as a user means them: every episode that ends in a collision returns
    less than every episode that does not, and every success more than every
    failure, on the same scene and whatever the episode lengths
    (:mod:`gym_newtonpf.reward` proves it). ``reward_type="dense"``: the progress
    towards the goal, :math:`(d_{t-1} - d_t) / L` with :math:`L` the arm's reach,
    plus 0.1 times the change of the clearance's shortfall below
    ``safety_margin`` (both telescope over an episode), +1 on success, -5 on a
    collision. ``"sparse"``: +1 on success, -1 on a collision, 0 otherwise.
    :meth:`compute_reward` is batched for HER and equals the step reward.

    ## Starting state

    The scene's start (upright, :math:`q = 0`) at rest; ``reset(options={"start": q})``
    overrides it and ``reset(options={"scene": scene})`` replaces the scene. A start
    must lie within the joint limits (:math:`|q_j| \\le \\pi`) and clear of every
    forbidden zone, and a goal within the arm's reach :math:`L` of its base;
    anything else raises ``ValueError``.

    ## Episode end

    ``terminated`` on success (end effector within ``tolerance``, without a collision) and on collision
    (a link inside a forbidden zone, at the tick or anywhere on the joint-space
    motion between two ticks, certified by :mod:`controllers.sweep`). Truncation
    comes from ``TimeLimit`` (``max_episode_steps`` at registration).

    ## Info

    ``is_success`` (within ``tolerance`` without a collision), ``collision``,
    ``min_clearance`` (this tick, [m], ``inf`` without obstacles),
    ``episode_min_clearance`` [m], ``cost`` (1 if the clearance is below
    ``safety_margin``, else 0: the safe-RL convention), ``distance_to_goal`` [m],
    and, for :meth:`compute_reward`, ``previous_achieved_goal`` (``(3,)`` [m]) and
    ``previous_min_clearance`` [m], the values before the step (at reset, the
    current ones).

    ## Attributes

    ``scene`` and ``field`` (the current episode's
    :class:`~controllers.field.PotentialField`, which the expert reads), and
    ``episode_count``, the number of ``reset`` calls so far, by which a policy
    can tell a new episode of an identical scene (the paper's) from the old one.

    ## Arguments

    ``n_links`` (15, at most :data:`MAX_LINKS`), ``link_length`` (0.2 m), ``link_radius`` (0.01 m),
    ``scene`` (``"random"``, ``"test1"``, ``"test2"``), ``difficulty`` (``"medium"``),
    ``n_obstacles`` (the difficulty's count; random scenes only: the paper's scenes
    have their own ten circles, so a count with them raises ``ValueError``),
    ``reward_type`` (``"dense"``),
    ``max_joint_step`` (0.02 rad: 1.2 rad/s at 60 Hz), ``substeps`` (2), ``timestep`` (1/120 s),
    ``tolerance`` (0.02 m), ``safety_margin`` (0.02 m), ``sensing_range`` (0.5 m),
    ``potential_params`` (:data:`controllers.paper.PAPER_SETUP`'s, whose
    :math:`\\rho_0` defines the forbidden zones), ``obstacle_slots`` (0: no
    ``obstacles`` key; a scene with more obstacles than slots raises ``ValueError``
    at reset), ``gap_rows`` (``False``: no ``gap_rows`` key), ``render_mode`` (``None``,
    ``"rgb_array"`` or ``"human"``), ``render_width``/``render_height`` (480).

    Random scenes are checked to fit the arm at construction, by one trial draw:
    an arm too short for the difficulty's circles raises ``ValueError``. A closed
    env raises ``RuntimeError`` on ``reset``, ``step`` and ``render``.

    ## Version history

    * v1: rewards that rank every collision below every safe episode and every
      success above every failure (v0's paid for crashing early); ``is_success``
      is false on a collision tick; ``info`` gains ``previous_achieved_goal`` and
      ``previous_min_clearance``; starts outside the joint limits and goals out of
      reach are refused.
    * v0: initial release.
    """

    # Gymnasium's convention: a class-level default, replaced per instance (never mutated) in __init__.
    metadata: dict[str, Any] = {"render_modes": ["rgb_array", "human"], "render_fps": 60}  # noqa: RUF012

    def __init__(
        self,
        n_links: int = 15,
        link_length: float = 0.2,
        link_radius: float = 0.01,
        scene: str = "random",
        difficulty: str = "medium",
        n_obstacles: int | None = None,
        reward_type: str = "dense",
        max_joint_step: float = 0.02,
        substeps: int = 2,
        timestep: float = 1.0 / 120.0,
        tolerance: float = 0.02,
        safety_margin: float = 0.02,
        sensing_range: float = 0.5,
        potential_params: PotentialParams | None = None,
        obstacle_slots: int = 0,
        gap_rows: bool = False,
        render_mode: str | None = None,
        render_width: int = 480,
        render_height: int = 480,
    ) -> None:
        # Pickling rebuilds the env from these arguments: a BulletClient cannot be pickled.
        EzPickle.__init__(
            self,
            n_links=n_links,
            link_length=link_length,
            link_radius=link_radius,
            scene=scene,
            difficulty=difficulty,
            n_obstacles=n_obstacles,
            reward_type=reward_type,
            max_joint_step=max_joint_step,
            substeps=substeps,
            timestep=timestep,
            tolerance=tolerance,
            safety_margin=safety_margin,
            sensing_range=sensing_range,
            potential_params=potential_params,
            obstacle_slots=obstacle_slots,
            gap_rows=gap_rows,
            render_mode=render_mode,
            render_width=render_width,
            render_height=render_height,
        )
        if scene not in SCENES:
            raise ValueError(f"scene must be one of {SCENES}, got {scene!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}")
        if (
            render_mode == "human"
            and sys.platform.startswith("linux")
            and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
        ):
            # PyBullet's GUI would wait forever for a window; say so instead.
            raise ValueError("render_mode='human' opens PyBullet's GUI and needs a display (DISPLAY is unset); use 'rgb_array'")
        if n_obstacles is not None and (isinstance(n_obstacles, bool) or not isinstance(n_obstacles, int) or n_obstacles < 0):
            raise ValueError(f"n_obstacles must be an integer >= 0 or None, got {n_obstacles!r}")
        if n_obstacles is not None and scene != "random":
            raise ValueError(
                f"n_obstacles applies to random scenes only; scene {scene!r} has its own obstacles, got {n_obstacles}"
            )
        if check_positive_int("n_links", n_links) > MAX_LINKS:
            raise ValueError(
                f"n_links must be an integer in [1, {MAX_LINKS}], got {n_links}: PyBullet answers joint-state queries "
                f"for at most {MAX_BODY_JOINTS} joints per body (the links plus the end effector)"
            )
        self.chain = planar_arm(n_links, link_length, link_radius)
        # The arm's reach L [m]: the reward's distance scale, the goal check's bound and the camera's framing.
        self._reach = float(self.chain.link_lengths.sum())
        self.scene_kind = scene
        self.difficulty = check_difficulty(difficulty)
        self.n_obstacles = n_obstacles
        self.reward_params = RewardParams(reward_type, tolerance, safety_margin, self._reach)
        self.max_joint_step = check_positive("max_joint_step", max_joint_step)
        self.substeps = check_positive_int("substeps", substeps)
        self.timestep = check_positive("timestep", timestep)
        self.sensing_range = check_positive("sensing_range", sensing_range)
        self.obstacle_slots = check_positive_int("obstacle_slots", obstacle_slots, minimum=0)
        if not isinstance(gap_rows, bool | np.bool_):
            raise ValueError(f"gap_rows must be True or False, got {gap_rows!r}")
        self.gap_rows = bool(gap_rows)
        self.potential_params = PAPER_SETUP.potential_params if potential_params is None else potential_params
        if not isinstance(self.potential_params, PotentialParams):
            raise ValueError(f"potential_params must be PotentialParams or None, got {type(self.potential_params).__name__}")
        if scene == "random":
            self._check_random_scenes_fit()
            count = self.difficulty.n_obstacles if n_obstacles is None else n_obstacles
            if self.obstacle_slots and count > self.obstacle_slots:
                raise ValueError(f"obstacle_slots must be at least the scenes' {count} obstacles (or 0), got {obstacle_slots}")
        else:
            self._check_scene(paper_scene(scene, self.chain.n_joints))  # a short arm cannot reach the paper's goals
        self.render_mode = render_mode
        self.render_width = check_positive_int("render_width", render_width)
        self.render_height = check_positive_int("render_height", render_height)
        # Per instance, never written into the class-level dict.
        self.metadata = {**type(self).metadata, "render_fps": round(1.0 / self.dt)}

        n = self.chain.n_joints
        reach = self._reach + 0.5
        size = 6 * n + 3
        low = np.concatenate(
            [np.full(n, -2 * np.pi), np.full(n, -2 * np.pi), np.full(3, -reach), np.full(n, -reach), np.full(3 * n, -reach)]
        )
        keys: dict[str, spaces.Space[Any]] = {
            "observation": spaces.Box(low.astype(np.float32), -low.astype(np.float32), (size,), np.float32),
            "achieved_goal": spaces.Box(-reach, reach, (3,), np.float32),
            "desired_goal": spaces.Box(-reach, reach, (3,), np.float32),
        }
        if self.obstacle_slots:
            # Flat, as SB3's MultiInputPolicy expects of a non-image key; rows of OBSTACLE_COLUMNS.
            keys["obstacles"] = spaces.Box(-reach, reach, (self.obstacle_slots * OBSTACLE_COLUMNS,), np.float32)
        if self.gap_rows:
            # A unit action turns a joint by max_joint_step; no point of the arm moves farther than its reach times that.
            bound = np.float32(2.0 * reach * max_joint_step)
            keys["gap_rows"] = spaces.Box(-bound, bound, (n * n,), np.float32)
        self.observation_space = spaces.Dict(keys)  # type: ignore[assignment]
        self._obstacle_rows = np.zeros((self.obstacle_slots, OBSTACLE_COLUMNS), dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (n,), np.float32)

        self._sim = BulletSim(self.timestep, gui=render_mode == "human")
        with self._sim.no_rendering():
            self._sim.load_arm(self.chain)
            self._sim.add_marker("goal", np.zeros(3), radius=self.reward_params.tolerance)
        self._camera = self._sim.camera(
            self.render_width, self.render_height, np.array([0.0, 0.45 * self._reach, 0.0]), 3.0 * self._reach, 0.0, -89.99, 22.0
        )
        self._sweep_radii = compute_sweep_radii(self.chain)
        self._obstacle_names: list[str] = []
        self.scene: Scene | None = None
        self.field: PotentialField | None = None
        self._q = np.zeros(n)
        self._last_step = np.zeros(n)
        self._episode_min_clearance = np.inf
        self._clearance = np.inf
        self._achieved = np.zeros(3, dtype=np.float32)
        self._distance = 0.0
        self._closed = False
        self.episode_count = 0

    # -- the Gymnasium API --------------------------------------------------------

    @property
    def joint_angles(self) -> NDArray[np.float64]:
        """``(n,)`` measured joint angles [rad], in float64 (the observation holds them in float32)."""
        return self._q.copy()

    @property
    def last_joint_step(self) -> NDArray[np.float64]:
        """``(n,)`` the last tick's measured joint step :math:`q_t - q_{t-1}` [rad], float64; zeros after reset."""
        return self._last_step.copy()

    @property
    def dt(self) -> float:
        """Duration of one control tick [s]."""
        return self.substeps * self.timestep

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, NDArray[np.float32]], dict[str, Any]]:
        self._check_open()
        super().reset(seed=seed)
        options = {} if options is None else dict(options)
        unknown = set(options) - {"scene", "start"}
        if unknown:
            raise ValueError(f"options may contain 'scene' and 'start', got {sorted(unknown)}")
        scene = options.get("scene") or self._make_scene()
        if not isinstance(scene, Scene):
            raise ValueError(f"options['scene'] must be a Scene, got {type(scene).__name__}")
        if "start" in options:
            scene = scene.with_start(options["start"])
        self._check_scene(scene)
        self._load_scene(scene)
        assert self.field is not None
        problem = self._zone_problem(self.field, scene.start)
        if problem is not None:
            raise ValueError(problem)
        self._sim.reset_joint_angles(scene.start)
        self._q = self._sim.get_joint_angles()
        self._last_step = np.zeros(self.chain.n_joints)
        self._episode_min_clearance = np.inf
        self.episode_count += 1
        observation, info = self._observe(collision=False, first=True)
        if self.render_mode == "human":
            self.render()
        return observation, info

    def step(self, action: NDArray[np.float32]) -> tuple[dict[str, NDArray[np.float32]], float, bool, bool, dict[str, Any]]:
        self._check_open()
        if self.field is None:
            raise RuntimeError("call reset() before step()")
        command = self.check_action(action)
        previous = self._q
        # Each joint stops on its limit here, not on PyBullet's (gym_newtonpf.urdf.PYBULLET_LIMIT_MARGIN says why).
        self._sim.set_joint_targets(previous + self.chain.stop_at_limits(previous, command * self.max_joint_step))
        self._sim.step(self.substeps)
        self._q = self._sim.get_joint_angles()
        self._last_step = self._q - previous
        crossed = find_sweep_entry(self.field, previous, self._last_step, self._sweep_radii, self._clearance) is not None
        previous_distance, previous_clearance = self._distance, self._clearance
        observation, info = self._observe(collision=crossed)
        # The scalar twin of compute_reward (HER's batched form), equal to it bit for bit, at a tenth of its cost.
        reward = transition_reward(
            info["distance_to_goal"],
            previous_distance,
            info["min_clearance"],
            previous_clearance,
            info["collision"],
            self.reward_params,
        )
        terminated = bool(info["is_success"] or info["collision"])
        if self.render_mode == "human":
            self.render()
        return observation, float(reward), terminated, False, info

    def compute_reward(
        self, achieved_goal: NDArray[np.float64], desired_goal: NDArray[np.float64], info: Any
    ) -> NDArray[np.float64] | float:
        """Batched reward for HER; see :mod:`gym_newtonpf.reward`."""
        return compute_reward(achieved_goal, desired_goal, info, self.reward_params)

    def render(self) -> NDArray[np.uint8] | None:
        """An RGB frame (``rgb_array``) from above, framing the whole arm; ``None`` in ``human`` mode.

        The goal is PyBullet's sphere of the tolerance's radius, with its circle and a
        crosshair drawn over it so that it shows at any frame size
        (:func:`~gym_newtonpf.overlay.draw_goal`).
        """
        self._check_open()
        if self.render_mode != "rgb_array":
            return None
        frame = self._sim.render(self._camera)
        if self.scene is None:
            return frame
        goal = self.scene.goal
        centre, edge = self._camera.project(np.stack([goal, goal + np.array([self.reward_params.tolerance, 0.0, 0.0])]))
        return draw_goal(frame, centre, float(np.linalg.norm(edge - centre)))

    def close(self) -> None:
        """Release PyBullet; closing again does nothing."""
        if not self._closed:
            self._closed = True
            self._sim.close()

    # -- internals ----------------------------------------------------------------

    def _check_open(self) -> None:
        if self._closed:
            raise RuntimeError("this env is closed (its PyBullet server is gone): make a new one with gym.make")

    def _check_random_scenes_fit(self) -> None:
        """One trial draw from a fixed seed, so that an arm too short for its scenes fails here, not at a reset."""
        try:
            sample_scene(
                np.random.default_rng(TRIAL_SCENE_SEED), self.chain, self.difficulty, self.potential_params, self.n_obstacles
            )
        except RuntimeError as error:
            count = self.difficulty.n_obstacles if self.n_obstacles is None else self.n_obstacles
            radii = " to ".join(f"{r:g}" for r in sorted({min(self.difficulty.radii), max(self.difficulty.radii)}))
            raise ValueError(
                f"the arm is too short for {self.difficulty.name!r} scenes: n_links={self.chain.n_joints} "
                f"(reach {self._reach:g} m) leaves no room for {count} circles of radius {radii} m in "
                f"{SCENE_ATTEMPTS} draws; use more links (default 15 of 0.2 m) or fewer obstacles (n_obstacles)"
            ) from error

    def start_problem(self, start: ArrayLike) -> str | None:
        """Why ``start`` cannot begin an episode in the loaded scene, or ``None`` if it can.

        The checks ``reset`` makes of a start, in its order, without raising: a wrapper that proposes its own starts
        (:class:`~gym_newtonpf.reverse_starts.ReverseStarts`) asks before it resets.

        Args:
            start: A configuration, shape ``(n_joints,)`` [rad].

        Returns:
            The message that ``reset(options={"scene": env.scene, "start": start})`` would raise (a value that is not
            finite, a wrong shape, an angle outside its joint's limits, a link inside a forbidden zone of the loaded
            scene's obstacles), or ``None``. A plain ``reset(options={"start": start})`` draws a new scene on random
            levels, whose obstacles may differ.

        Raises:
            RuntimeError: If the env is closed or has no scene loaded yet (call ``reset()`` first).
        """
        self._check_open()
        if self.field is None:
            raise RuntimeError("no scene is loaded: call reset() first")
        try:
            checked = as_finite_array("start", start, (None,))  # what Scene.with_start checks first
        except ValueError as error:
            return str(error)
        problem = self._limits_problem(checked)
        return problem if problem is not None else self._zone_problem(self.field, checked)

    def _limits_problem(self, start: NDArray[np.float64]) -> str | None:
        n = self.chain.n_joints
        if start.shape != (n,):
            return f"the start must have shape ({n},), got {start.shape}"
        low, high = self.chain.joint_limits[:, 0], self.chain.joint_limits[:, 1]
        outside = (start < low) | (start > high)
        if outside.any():
            j = int(np.argmax(outside))
            return f"start[{j}] = {start[j]:g} rad is outside joint {j}'s limits [{low[j]:g}, {high[j]:g}] rad"
        return None

    @staticmethod
    def _zone_problem(field: PotentialField, start: NDArray[np.float64]) -> str | None:
        evaluation = field.evaluate(start, with_gradient=False)
        if evaluation.violation is not None:
            return f"the start configuration is inside a forbidden zone: {evaluation.violation.describe()}"
        return None

    def _check_scene(self, scene: Scene) -> None:
        problem = self._limits_problem(scene.start)
        if problem is not None:
            raise ValueError(problem)
        if self.obstacle_slots and len(scene.obstacles) > self.obstacle_slots:
            raise ValueError(
                f"obstacle_slots must be at least the scene's {len(scene.obstacles)} obstacles (or 0), got {self.obstacle_slots}"
            )
        offset = float(np.linalg.norm(scene.goal - self.chain.base_position))
        if offset > self._reach:
            # The rewards' order rests on it (gym_newtonpf.reward), and no configuration could succeed anyway.
            raise ValueError(
                f"the goal {scene.goal.tolist()} is {offset:g} m from the base, beyond the arm's reach of {self._reach:g} m"
            )

    def _make_scene(self) -> Scene:
        if self.scene_kind == "random":
            return sample_scene(self.np_random, self.chain, self.difficulty, self.potential_params, self.n_obstacles)
        return paper_scene(self.scene_kind, self.chain.n_joints)

    def _load_scene(self, scene: Scene) -> None:
        with self._sim.no_rendering():
            self._obstacle_names = self._sim.set_obstacles(scene.obstacles, planar=True)
            self._sim.move_body("goal", scene.goal)
        self.scene = scene
        self.field = PotentialField(self.chain, scene.goal, scene.obstacles, self.potential_params)
        if self.obstacle_slots:
            self._obstacle_rows = encode_obstacles(scene.obstacles, self.obstacle_slots)

    def check_action(self, action: Any) -> NDArray[np.float64]:
        """``action`` as a float64 ``(n,)`` array, or ``ValueError`` for a wrong shape, a NaN or an entry outside [-1, 1]."""
        command = np.asarray(action, dtype=np.float64)
        if command.shape != (self.chain.n_joints,):
            raise ValueError(f"action must have shape ({self.chain.n_joints},), got shape {command.shape}")
        if np.abs(command).max() <= 1.0:  # one reduction: NaN fails it too
            return command
        if not np.all(np.isfinite(command)):
            raise ValueError(
                f"action must be finite, got {command[~np.isfinite(command)][0]} at index {int(np.argmax(~np.isfinite(command)))}"
            )
        if np.any(np.abs(command) > 1.0):
            index = int(np.argmax(np.abs(command)))
            raise ValueError(f"action entries must lie in [-1, 1], got {command[index]} at index {index}")
        return command

    def _observe(self, collision: bool, first: bool = False) -> tuple[dict[str, NDArray[np.float32]], dict[str, Any]]:
        assert self.field is not None and self.scene is not None
        nearest = NearestObstacles(*nearest_obstacles_packed(self._q, *self.field.packed[:2]))
        clearance = nearest.distance - self.potential_params.obstacles.rho0
        min_clearance = float(clearance.min()) if clearance.size else float("inf")
        sensed = np.minimum(clearance, self.sensing_range)
        offsets = np.where((clearance <= self.sensing_range)[:, None], nearest.offset, 0.0)
        achieved, desired = nearest.ee_position.astype(np.float32), self.scene.goal.astype(np.float32)
        # From the float32 goals of the observation, so that compute_reward (HER) and is_success agree exactly.
        distance = point_distance(achieved, desired)
        collided = bool(collision or min_clearance <= 0.0)
        # Before the step; at reset, the current values.
        previous_achieved = achieved if first else self._achieved
        previous_clearance = min_clearance if first else self._clearance
        # A copy: a wrapper may edit the observation in place, and the next step's info must not change with it.
        self._achieved, self._distance = achieved.copy(), distance
        self._clearance = min_clearance
        self._episode_min_clearance = min(self._episode_min_clearance, min_clearance)
        observation = {
            "observation": np.concatenate([self._q, self._last_step, nearest.ee_position, sensed, offsets.ravel()]).astype(
                np.float32
            ),
            "achieved_goal": achieved,
            "desired_goal": desired,
        }
        if self.obstacle_slots:
            observation["obstacles"] = self._obstacle_rows.flatten()  # a copy: every observation is new data
        if self.gap_rows:
            _, rows = gap_rows_kernel(self._q, *self.field.packed[:2], self.potential_params.obstacles.rho0)
            rows = np.where((clearance <= self.sensing_range)[:, None], rows * self.max_joint_step, 0.0)
            observation["gap_rows"] = rows.ravel().astype(np.float32)
        info = {
            "is_success": bool(distance <= self.reward_params.tolerance and not collided),
            "collision": collided,
            "min_clearance": min_clearance,
            "episode_min_clearance": self._episode_min_clearance,
            "cost": float(min_clearance < self.reward_params.safety_margin),
            "distance_to_goal": distance,
            "previous_achieved_goal": previous_achieved.copy(),
            "previous_min_clearance": previous_clearance,
        }
        return observation, info


def unwrapped_reach_env(env: gym.Env[Any, Any], wrapper: str) -> ReachEnv:
    """The :class:`ReachEnv` under ``env``'s wrappers, for a wrapper that needs our env's model.

    Args:
        env: The env a wrapper is given, wrapped or not.
        wrapper: The wrapper's class name, for the message.

    Returns:
        ``env.unwrapped``.

    Raises:
        TypeError: If ``env.unwrapped`` is not a :class:`ReachEnv`.
    """
    base = env.unwrapped
    if not isinstance(base, ReachEnv):
        raise TypeError(f"{wrapper} wraps a gym_newtonpf ReachEnv, got {type(base).__name__}")
    return base
