"""FurnitureBench's square table parts (square tabletop with four holes, four legs), shared by one_leg and
square_table. Dimensions from the FurnitureBench meshes (reference/juicer.md §1.1, mujoco.md §5).

Frames: the tabletop's local y is its thickness axis (up when it lies flat), origin at the plate centre;
a leg's local y is its long axis, the peg at -y. The assembled pose of a leg in the tabletop frame is
(+-0.05625, 0.046875, +-0.05625) with identity rotation (square_table.py:25-34 in FurnitureBench).
"""

from __future__ import annotations

import numpy as np

from lerobot_juicer.envs.furniture.base import Fastening, PartInit
from lerobot_juicer.envs.furniture.primitives import NutSpec, add_lock, add_nut, add_part_geom, add_plate_with_openings, add_round_hole
from lerobot_juicer.geometry import make_pose, rot_x

TOP = "square_table_top"
LEGS = [f"square_table_leg{i}" for i in range(1, 5)]

TOP_HALF = (0.08125, 0.0156, 0.08125)  # 162.5 x 31.2 x 162.5 mm
TOP_DENSITY = 498.68
LEG_DENSITY = 369.98
LEG_HALF = (0.015, 0.0375, 0.015)  # square section 30 mm; box spans y in [-0.03125, 0.04375]
LEG_BOX_Y = 0.00625
PEG_RADIUS = 0.005
PEG_TIP = (0.0, -0.04375, 0.0)  # hemispherical tip: a chamfer that guides the peg in
HOLE_XZ = [(0.05625, 0.05625), (0.05625, -0.05625), (-0.05625, 0.05625), (-0.05625, -0.05625)]
HOLE_DEPTH = 0.0125
HOLE_OPENING_HALF = 0.012
LEG_IN_TOP_Y = 0.046875
DEFAULT_CLEARANCE = 0.0015  # diametral hole - peg clearance (m)

TOP_RGBA = [0.80, 0.65, 0.45, 1.0]
LEG_RGBA = [0.55, 0.38, 0.22, 1.0]
LEG4_RGBA = [0.35, 0.55, 0.80, 1.0]  # the leg one_leg asks for, in a colour a camera can tell apart

# Lying leg: its long axis (y) along world +x, its x along world +y, its z down.
LEG_LYING_ROT = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
TOP_FLAT_ROT = rot_x(np.pi / 2)  # local y up


def hole_name(k: int) -> str:
    return f"hole{k}"


def nut_name(k: int) -> str:
    return f"{TOP}_nut{k}"


def lock_name(leg: str, k: int) -> str:
    return f"lock_{leg}_{hole_name(k)}"


def assembled_leg_poses() -> list[np.ndarray]:
    return [make_pose([hx, LEG_IN_TOP_Y, hz]) for hx, hz in HOLE_XZ]


def build_top(spec, clearance: float, nut: NutSpec) -> None:
    body = spec.worldbody.add_body()
    body.name = TOP
    body.add_freejoint()
    hx, hy, hz = TOP_HALF
    add_plate_with_openings(body, hx, hy, hz, HOLE_XZ, HOLE_OPENING_HALF, TOP_DENSITY, TOP_RGBA)
    radius = PEG_RADIUS + clearance / 2
    for k, xz in enumerate(HOLE_XZ):
        add_round_hole(body, xz, top_y=hy, bottom_y=-hy + 0.002, radius=radius, opening_half=HOLE_OPENING_HALF,
                       depth=HOLE_DEPTH, density=TOP_DENSITY, rgba=TOP_RGBA)
        add_nut(spec, body, nut_name(k), (xz[0], hy - nut.engagement_depth, xz[1]), radius, nut)


def build_leg(spec, name: str, rgba) -> None:
    body = spec.worldbody.add_body()
    body.name = name
    body.add_freejoint()
    add_part_geom(body, "box", LEG_HALF, [0, LEG_BOX_Y, 0], rgba=rgba, density=LEG_DENSITY)
    add_part_geom(body, "capsule", [PEG_RADIUS], fromto=[0, -0.030, 0, 0, PEG_TIP[1] + PEG_RADIUS, 0], rgba=rgba,
                  density=LEG_DENSITY)


def leg_fastenings(spec, leg: str, nut: NutSpec) -> list[Fastening]:
    out = []
    for k, (x, z) in enumerate(HOLE_XZ):
        add_lock(spec, lock_name(leg, k), nut_name(k), leg)
        out.append(Fastening(part=leg, owner=TOP, hole=hole_name(k), nut=nut_name(k), lock=lock_name(leg, k),
                             peg_tip=PEG_TIP, hole_pos=(x, TOP_HALF[1], z), engagement_depth=nut.engagement_depth))
    return out


def initial_parts() -> dict[str, PartInit]:
    """FurnitureBench reset poses converted to the robot base frame (reference/juicer.md §1.3)."""
    parts = {TOP: PartInit((0.5415, 0.0, 0.0006), TOP_FLAT_ROT, (0.1625, 0.1625),
                           ((0.533, 0.002), (0.510, -0.021), (0.440, -0.074)))}
    for leg, y in zip(LEGS, (-0.2, -0.12, 0.12, 0.2)):
        parts[leg] = PartInit((0.3715, y, 0.0), LEG_LYING_ROT, (0.0875, 0.03))
    parts[LEGS[3]] = PartInit((0.3715, 0.2, 0.0), LEG_LYING_ROT, (0.0875, 0.03),
                              ((0.429, -0.153), (0.555, -0.148), (0.582, 0.085)))
    return parts
