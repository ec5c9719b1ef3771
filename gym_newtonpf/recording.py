"""Write an episode as a GIF or MP4 (imageio)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import imageio.v3 as iio
import numpy as np
from numpy.typing import NDArray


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


def record_episode(env: Any, policy: Any, seed: int, path: str | Path, every: int = 1, max_steps: int | None = None) -> Path:
    """Run one episode of ``policy`` (anything with SB3's ``predict``) in ``env`` and write it to ``path``.

    Args:
        env: A Gymnasium env made with ``render_mode="rgb_array"``.
        policy: Its ``predict(observation, state, episode_start, deterministic)`` gives the actions.
        seed: The episode's reset seed.
        path: ``.gif`` or ``.mp4``.
        every: Keep every ``every``-th frame.
        max_steps: Stop after this many steps even without an episode end.
    """
    if getattr(env, "render_mode", None) != "rgb_array":
        raise ValueError(f"env must be made with render_mode='rgb_array', got {getattr(env, 'render_mode', None)!r}")
    observation, _ = env.reset(seed=seed)
    frames = [env.render()]
    step = 0
    while max_steps is None or step < max_steps:
        action, _ = policy.predict(observation, episode_start=np.array([step == 0]), deterministic=True)
        observation, _, terminated, truncated, _ = env.step(action)
        step += 1
        if step % every == 0 or terminated or truncated:
            frames.append(env.render())
        if terminated or truncated:
            break
    fps = env.metadata.get("render_fps", 30) / every
    return write_video(frames, path, fps)
