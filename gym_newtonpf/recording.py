"""Write an episode as a GIF or MP4 (imageio)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import imageio.v3 as iio
import numpy as np
from numpy.typing import NDArray

from gym_newtonpf.overlay import annotate, outcome_of


def write_video(frames: Sequence[NDArray[np.uint8]], path: str | Path, fps: float) -> Path:
    """Write ``(H, W, 3)`` uint8 frames to ``path``; ``.gif`` or ``.mp4`` by suffix.

    Raises:
        ValueError: On an unknown suffix or no frames.
        RuntimeError: For ``.mp4`` when no video backend is installed (``pip install imageio-ffmpeg``).
    """
    path = Path(path)
    if not frames:
        raise ValueError("frames must not be empty")
    suffix = path.suffix.lower()
    if suffix not in (".gif", ".mp4"):
        raise ValueError(f"path must end in .gif or .mp4, got {path.name!r}")
    stack = np.stack(frames)
    path.parent.mkdir(parents=True, exist_ok=True)
    if suffix == ".gif":
        iio.imwrite(path, stack, duration=1000.0 / fps, loop=0)
        return path
    try:
        iio.imwrite(path, stack, fps=fps)
    except Exception as error:  # imageio reports a missing backend with several exception types
        raise RuntimeError(f"writing {path.name} needs a video backend: pip install imageio-ffmpeg ({error})") from error
    return path


def overlay_lines(step: int, info: dict[str, Any], title: str | None = None) -> list[str]:
    """The overlay's text: an optional title, the step, the distance to the goal and the clearance [m]."""
    clearance = info["min_clearance"]
    lines = [title] if title else []
    lines += [
        f"step {step}",
        f"distance to goal {info['distance_to_goal']:.3f} m",
        f"min clearance {clearance:.3f} m" if np.isfinite(clearance) else "min clearance -",
    ]
    return lines


def record_episode(
    env: Any,
    policy: Any,
    seed: int,
    path: str | Path,
    every: int = 1,
    max_steps: int | None = None,
    overlay: bool = False,
    title: str | None = None,
    hold_s: float = 1.0,
) -> Path:
    """Run one episode of ``policy`` (anything with SB3's ``predict``) in ``env`` and write it to ``path``.

    The frames are :func:`episode_frames`'s, written by :func:`write_video`.

    Args:
        env: A Gymnasium env made with ``render_mode="rgb_array"``.
        policy: Its ``predict(observation, state, episode_start, deterministic)`` gives the actions.
        seed: The episode's reset seed.
        path: ``.gif`` or ``.mp4``.
        every: Keep every ``every``-th frame.
        max_steps: Stop after this many steps even without an episode end.
        overlay: Write the step, the distance to the goal and the clearance on every frame, and the
            outcome (success, collision or time out) on the last ones (:mod:`gym_newtonpf.overlay`).
        title: A first overlay line, e.g. the policy's name.
        hold_s: With ``overlay``, how long the last frame stays [s], so that the outcome can be read.
    """
    frames, fps = episode_frames(env, policy, seed, every, max_steps, overlay, title, hold_s)
    return write_video(frames, path, fps)


def episode_frames(
    env: Any,
    policy: Any,
    seed: int,
    every: int = 1,
    max_steps: int | None = None,
    overlay: bool = False,
    title: str | None = None,
    hold_s: float = 1.0,
) -> tuple[list[NDArray[np.uint8]], float]:
    """The ``(H, W, 3)`` frames of one episode and their rate [1/s]; the arguments are :func:`record_episode`'s.

    With ``overlay``, the last frame is repeated to last ``hold_s`` (a GIF writer may merge the
    repeats into one longer frame).
    """
    if getattr(env, "render_mode", None) != "rgb_array":
        raise ValueError(f"env must be made with render_mode='rgb_array', got {getattr(env, 'render_mode', None)!r}")
    if every < 1:
        raise ValueError(f"every must be an integer >= 1, got {every}")
    observation, info = env.reset(seed=seed)
    frames = [_frame(env, 0, info, overlay, title, None)]
    step, outcome = 0, None
    while max_steps is None or step < max_steps:
        action, _ = policy.predict(observation, episode_start=np.array([step == 0]), deterministic=True)
        observation, _, terminated, truncated, info = env.step(action)
        step += 1
        outcome = outcome_of(info, truncated) if terminated or truncated else None
        if step % every == 0 or terminated or truncated:
            frames.append(_frame(env, step, info, overlay, title, outcome))
        if terminated or truncated:
            break
    fps = env.metadata.get("render_fps", 30) / every
    if overlay and outcome is not None:
        frames += [frames[-1]] * max(0, round(hold_s * fps) - 1)
    return frames, fps


def _frame(env: Any, step: int, info: dict[str, Any], overlay: bool, title: str | None, outcome: str | None) -> NDArray[np.uint8]:
    frame = env.render()
    return annotate(frame, overlay_lines(step, info, title), outcome) if overlay else frame
