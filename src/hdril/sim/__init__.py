"""Headless PyBullet simulation of bimanual tasks.

This package never imports torch: it turns a seed into a demonstration (arrays of numbers) and
executes gripper-pose targets, nothing more. Learning code depends on the arrays, not on PyBullet.
"""

from hdril.sim._quiet import quiet_c_stdout

with quiet_c_stdout():
    import pybullet  # noqa: F401  (imported here once, so its banner is silenced)
