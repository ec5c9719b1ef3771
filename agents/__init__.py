"""The application layer: the paper reproduction, and (later) RL agents and the ``newtonpf`` CLI.

It builds on :mod:`controllers` and :mod:`gym_newtonpf`; nothing below imports it.
"""
