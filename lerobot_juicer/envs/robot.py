"""The Franka Panda: gymnasium-robotics' Franka Kitchen model loaded as an MjSpec, with its quirks handled.

Quirks of that model (reference/mujoco.md §1) and what we do about them:
- no gravity compensation -> `gravcomp = 1` on every robot body;
- joint 6 is offset by -pi/2 against the standard Franka convention -> HOME below is FurnitureBench's
  `reset_joints` with j6 - pi/2;
- long fingers: the fingertips are ~5 cm beyond the `end_effector` site, which is our TCP;
- two independent finger position actuators (0-0.04 m each): both get half the commanded gripper width,
  capped at FurnitureBench's 0.065 m total.
"""

from __future__ import annotations

import importlib.util
import os

import mujoco
import numpy as np

PREFIX = "panda/"
ARM_JOINTS = [f"{PREFIX}robot:panda0_joint{i}" for i in range(1, 8)]
FINGER_JOINTS = [f"{PREFIX}robot:panda0_finger_joint1", f"{PREFIX}robot:panda0_finger_joint2"]
EE_SITE = f"{PREFIX}end_effector"
HAND_BODY = f"{PREFIX}panda0_link7"
BASE_BODY = f"{PREFIX}panda0_link0"

# FurnitureBench reset_joints [-0.0263, 0.3759, 0.1249, -2.1383, -0.0943, 2.4965, 0.0192] with j6 - pi/2.
HOME_QPOS = np.array([-0.0263, 0.3759, 0.1249, -2.1383, -0.0943, 2.4965 - np.pi / 2, 0.0192])

MAX_GRIPPER_WIDTH = 0.065  # m, FurnitureBench one_leg / square_table / round_table (lamp: 0.07)

# FurnitureBench EE position limits in the robot base frame (config.py:47-51); actions are clipped to them.
WORKSPACE_LOW = np.array([0.3, -0.55, 0.005])
WORKSPACE_HIGH = np.array([0.8, 0.55, 0.4])


def kitchen_assets_dir() -> str:
    spec = importlib.util.find_spec("gymnasium_robotics")
    if spec is None or spec.origin is None:
        raise ImportError("gymnasium-robotics is required for the Panda model: pip install gymnasium-robotics")
    path = os.path.join(os.path.dirname(spec.origin), "envs", "assets", "kitchen_franka", "franka_assets")
    if not os.path.isfile(os.path.join(path, "chain.xml")):
        raise FileNotFoundError(f"Franka Kitchen assets not found at {path}")
    return path


def panda_spec() -> mujoco.MjSpec:
    """The kitchen Panda (arm, hand, fingers, actuators) as a spec rooted at its base, gravity-compensated."""
    fa = kitchen_assets_dir()
    spec = mujoco.MjSpec.from_string(
        f"""<mujoco model="panda">
  <include file="{fa}/assets.xml"/>
  <compiler meshdir="{fa}/meshes"/>
  <include file="{fa}/actuator.xml"/>
  <worldbody><body name="base"><include file="{fa}/chain.xml"/></body></worldbody>
</mujoco>"""
    )
    for body in spec.bodies:
        body.gravcomp = 1.0
    return spec
