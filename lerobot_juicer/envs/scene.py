"""Scene composition with MjSpec: physics options, table, the corner fixture, lights, cameras, the robot and
the task's parts. Everything is in the robot base frame: origin at the Panda base, x forward, z up; the
table surface is at z = -0.015 (FurnitureBench mounts the robot 15 mm above the table).

Rendering choices measured here (reference/mujoco.md §2): no shadows and no MSAA (`offsamples=0`) take a
two-camera frame from ~400 ms to ~15 ms on llvmpipe.
"""

from __future__ import annotations

import mujoco
import numpy as np

from lerobot_juicer.envs import robot
from lerobot_juicer.envs.furniture.base import FurnitureTask
from lerobot_juicer.geometry import rot_z
from lerobot_juicer.envs.furniture.primitives import CONTYPE_TABLE, PART_FRICTION, PART_SOLIMP, PART_SOLREF, TABLE_FRICTION

TIMESTEP = 0.002  # contact-rich insertion and screwing want 2 ms (prototype: 5 ms lets the top creep 5x more)
TABLE_Z = -0.015

# FurnitureSim obstacle poses (robot frame): a U open toward the robot; inner faces x = 0.6715, y = +-0.165.
OBSTACLES = {
    "obstacle_front": ((0.6815, 0.0, 0.0), (0.01, 0.175, 0.015)),
    "obstacle_right": ((0.6065, -0.175, 0.0), (0.085, 0.01, 0.015)),
    "obstacle_left": ((0.6065, 0.175, 0.0), (0.085, 0.01, 0.015)),
}
OBSTACLE_FOOTPRINTS = [(np.array(p[:2]), np.array(h[:2])) for p, h in OBSTACLES.values()]

# FurnitureBench front camera: world (0.90, 0, 0.65) looking at (-1, 0, 0.3), i.e. in the robot frame it sits
# 1.2 m in front of the base, 0.22 m up, looking back; vertical field of view 42.6 degrees.
FRONT_CAMERA_POS = np.array([1.2, 0.0, 0.22])
FRONT_CAMERA_TARGET = np.array([-0.7, 0.0, -0.13])
FRONT_FOVY = 42.6
# Wrist camera on the hand, 10 cm behind the TCP on the hand's side, tilted 20 degrees toward the fingertips
# so that the fingers are at the bottom of the image and the scene ahead of them fills the rest.
WRIST_CAMERA_OFFSET = np.array([0.06, 0.0, -0.10])  # in the end_effector site frame (z: approach, y: closing)
WRIST_TILT = np.deg2rad(20.0)
WRIST_FOVY = 60.0
CAMERAS = ("front", "wrist")


def _look_at_xyaxes(pos: np.ndarray, target: np.ndarray) -> list[float]:
    forward = (target - pos) / np.linalg.norm(target - pos)
    x = np.cross(forward, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(x, forward)
    return [*x, *y]


def build_scene(task: FurnitureTask, image_height: int = 240, image_width: int = 320) -> mujoco.MjSpec:
    spec = mujoco.MjSpec()
    spec.modelname = f"juicer_{task.name}"
    spec.compiler.degree = False  # all angles in radians (the kitchen assets are written in radians too)
    spec.option.timestep = TIMESTEP
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.impratio = 1.0
    spec.nuser_actuator = 5  # the kitchen actuators carry 5 user values; avoids an attach conflict
    spec.visual.quality.offsamples = 0
    spec.visual.global_.offwidth = max(640, image_width)
    spec.visual.global_.offheight = max(480, image_height)
    spec.visual.headlight.ambient = [0.35, 0.35, 0.35]
    spec.visual.headlight.diffuse = [0.3, 0.3, 0.3]
    spec.visual.headlight.specular = [0.0, 0.0, 0.0]

    world = spec.worldbody
    light = world.add_light()
    light.name = "sun"
    light.type = mujoco.mjtLightType.mjLIGHT_DIRECTIONAL
    light.dir = [-0.2, 0.05, -1.0]
    light.pos = [0.5, 0.0, 1.5]
    light.diffuse = [0.6, 0.6, 0.6]
    light.castshadow = False

    floor = world.add_geom()
    floor.name = "floor"
    floor.type = mujoco.mjtGeom.mjGEOM_PLANE
    floor.size = [3, 3, 0.1]
    floor.pos = [0.3, 0, -0.78]
    floor.rgba = [0.35, 0.37, 0.40, 1]
    floor.contype = floor.conaffinity = 0

    table = world.add_geom()
    table.name = "table"
    table.type = mujoco.mjtGeom.mjGEOM_BOX
    table.size = [0.65, 0.4, 0.015]
    table.pos = [0.3, 0.0, TABLE_Z - 0.015]
    table.rgba = [0.92, 0.92, 0.90, 1]
    table.friction = TABLE_FRICTION
    table.contype = CONTYPE_TABLE
    table.conaffinity = 1
    for name, (pos, half) in OBSTACLES.items():
        g = world.add_geom()
        g.name = name
        g.type = mujoco.mjtGeom.mjGEOM_BOX
        g.size = list(half)
        g.pos = list(pos)
        g.rgba = [0.25, 0.25, 0.27, 1]
        g.friction = PART_FRICTION
        g.solref = PART_SOLREF
        g.solimp = PART_SOLIMP
        g.condim = 4

    front = world.add_camera()
    front.name = "front"
    front.pos = list(FRONT_CAMERA_POS)
    front.alt.type = mujoco.mjtOrientation.mjORIENTATION_XYAXES
    front.alt.xyaxes = _look_at_xyaxes(FRONT_CAMERA_POS, FRONT_CAMERA_TARGET)
    front.fovy = FRONT_FOVY

    frame = world.add_frame()
    spec.attach(robot.panda_spec(), frame=frame, prefix=robot.PREFIX)
    hand = spec.body(robot.HAND_BODY)
    site = spec.site(robot.EE_SITE)
    site.group = 5  # a debugging marker: keep it out of the camera images
    # The site sits 0.21 m along link7's z, yawed -45 deg (kitchen chain.xml); express the camera in link7's frame.
    site_rot = rot_z(-np.pi / 4)
    c, s_ = np.cos(WRIST_TILT), np.sin(WRIST_TILT)
    y_img, x_img = np.array([c, 0.0, s_]), np.array([0.0, 1.0, 0.0])  # image up: away from the fingers
    wrist = hand.add_camera()
    wrist.name = "wrist"
    wrist.pos = list(np.array([0.0, 0.0, 0.21]) + site_rot @ WRIST_CAMERA_OFFSET)
    wrist.alt.type = mujoco.mjtOrientation.mjORIENTATION_XYAXES
    wrist.alt.xyaxes = [*(site_rot @ x_img), *(site_rot @ y_img)]
    wrist.fovy = WRIST_FOVY

    task.build(spec)
    return spec
