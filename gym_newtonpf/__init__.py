"""PyBullet-backed Gymnasium environments for redundant arms among obstacles.

The environments arrive with the next issue; this package exists now so that the
distribution's layout (controllers, gym_newtonpf, agents) is fixed from the start.
"""

ENV_IDS: list[str] = []
