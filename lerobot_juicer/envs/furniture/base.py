"""The task layer: what every furniture task declares, and the parts of the check that are shared.

A task lists its parts (in the fixed order of `environment_state`), builds them into the scene spec, says
where they start (and how that is randomised), which part can be fastened into which hole (the virtual-nut
locks), and which pairs must end up assembled. The env (`furniture_env.py`) runs the physics and applies
these rules; it knows nothing task-specific.

Success is FurnitureBench's sim check (reference/juicer.md §1.2): for each required pair, the relative pose
inv(T_part1) @ T_part2 is within 5 mm per axis of one of the CAD poses and every rotation column has
cosine >= 0.94 with it -- and, here, the part is fastened (welded to its nut and turned to within
`fastened_tolerance` of the nut's stop).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from lerobot_juicer.geometry import inv_pose, quat_to_mat, rot_z

POS_THRESHOLD = 0.005  # m per axis (FurnitureBench sim_config.py:13)
ORI_BOUND = 0.94  # cosine per rotation axis (furniture.py:27)

# Part centres stay inside FurnitureBench's tag-frame box x in [-0.21, 0.21], y in [0.07, 0.37] (robot frame below).
RESET_AREA_LOW = np.array([0.3715, -0.21])
RESET_AREA_HIGH = np.array([0.6715, 0.21])
RESET_MARGIN = 0.01  # footprints keep this clearance from each other and from the obstacles
RANDOMNESS = {"low": (0.015, np.deg2rad(15)), "med": (0.05, np.deg2rad(45))}  # xy offset, yaw (uniform +-)
RANDOMNESS_LEVELS = ("low", "med", "high")


@dataclass(frozen=True)
class PartInit:
    """Where a part starts: centre position and orientation (robot base frame) before randomisation."""

    pos: tuple[float, float, float]
    rot: np.ndarray  # 3x3
    footprint: tuple[float, float]  # x and y extent (m) on the table at this orientation
    high_variants: tuple[tuple[float, float], ...] = ()  # FurnitureBench's predefined `high` xy positions


@dataclass(frozen=True)
class Fastening:
    """A peg of `part` that can be screwed into `hole` of `owner` through the nut `nut` (lock weld `lock`)."""

    part: str
    owner: str
    hole: str
    nut: str
    lock: str
    peg_tip: tuple[float, float, float]  # part frame; the peg axis is the part's -y direction
    hole_pos: tuple[float, float, float]  # owner frame: hole centre at the owner's surface; axis +y
    engagement_depth: float  # tip depth at which the thread starts


@dataclass
class FurnitureTask:
    name: str
    task_description: str
    parts: list[str]
    episode_length: int
    max_gripper_width: float
    fastenings: list[Fastening]
    assembly_pairs: list[tuple[str, str]]
    assembled_poses: dict[tuple[str, str], list[np.ndarray]]
    bottleneck_count: int = 1  # bottleneck states annotated per demonstration (the paper: 1 for one_leg)
    engagement_lateral: float = 0.0012  # m: peg tip within this of the hole axis...
    engagement_depth_slack: float = 0.0008  # ... and at most this shallower than the thread start ...
    engagement_tilt: float = np.deg2rad(4.0)  # ... and this straight, to catch the thread
    fastened_tolerance: float = 0.05  # fraction of the thread left: within 18 degrees of the nut's stop
    obstacles: list[tuple[np.ndarray, np.ndarray]] = field(default_factory=list)  # (centre xy, half xy) footprints

    def build(self, spec: mujoco.MjSpec) -> None:
        """Add the parts (free bodies named as in `parts`), holes, nuts and locks to the spec."""
        raise NotImplementedError

    def initial_parts(self) -> dict[str, PartInit]:
        raise NotImplementedError

    # --- initial poses -------------------------------------------------------------------------------

    def sample_initial_poses(self, rng: np.random.Generator, randomness: str) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """Collision-free start poses {part: (pos, 3x3 rot)} by rejection sampling, as FurnitureBench does."""
        if randomness not in RANDOMNESS_LEVELS:
            raise ValueError(f"randomness must be one of {RANDOMNESS_LEVELS}, got {randomness!r}")
        inits = self.initial_parts()
        for _ in range(10_000):
            poses, rects = {}, []
            for name in self.parts:
                init = inits[name]
                pos = np.array(init.pos, dtype=np.float64)
                if randomness == "high" and init.high_variants:
                    pos[:2] = init.high_variants[rng.integers(len(init.high_variants))]
                    yaw = 0.0
                else:
                    # Parts without predefined `high` poses (we only know them for some) get `low` noise there.
                    offset, max_yaw = RANDOMNESS["low" if randomness == "high" else randomness]
                    pos[:2] += rng.uniform(-offset, offset, size=2)
                    yaw = rng.uniform(-max_yaw, max_yaw)
                poses[name] = (pos, rot_z(yaw) @ init.rot)
                rects.append((pos[:2], np.array(init.footprint) / 2, yaw))
            if self._valid(rects):
                return poses
        raise RuntimeError(f"{self.name}: no collision-free initial configuration found at randomness={randomness!r}")

    def _valid(self, rects) -> bool:
        for c, _, _ in rects:
            if np.any(c < RESET_AREA_LOW) or np.any(c > RESET_AREA_HIGH):
                return False
        boxes = rects + [(c, h, 0.0) for c, h in self.obstacles]
        for i in range(len(rects)):
            for j in range(i + 1, len(boxes)):
                if _rects_overlap(boxes[i], boxes[j], RESET_MARGIN):
                    return False
        return True

    # --- assembly check ---------------------------------------------------------------------------------

    def pair_assembled(self, pose1: np.ndarray, pose2: np.ndarray, pair: tuple[str, str]) -> bool:
        """FurnitureBench's relative-pose check (position per axis in part1's frame, cosine per rotation axis)."""
        rel = inv_pose(pose1) @ pose2
        for target in self.assembled_poses[pair]:
            if np.all(np.abs(rel[:3, 3] - target[:3, 3]) <= POS_THRESHOLD):
                cos = np.sum(rel[:3, :3] * target[:3, :3], axis=0)  # column-wise cosine similarity
                if np.all(cos >= ORI_BOUND):
                    return True
        return False


def _rects_overlap(a, b, margin: float) -> bool:
    """Separating-axis test for two yaw-rotated rectangles (centre, half extents, yaw), grown by `margin`."""
    (ca, ha, ya), (cb, hb, yb) = a, b
    axes = []
    for yaw in (ya, yb):
        axes += [np.array([np.cos(yaw), np.sin(yaw)]), np.array([-np.sin(yaw), np.cos(yaw)])]

    def radius(h, yaw, axis):
        ux, uy = np.array([np.cos(yaw), np.sin(yaw)]), np.array([-np.sin(yaw), np.cos(yaw)])
        return (h[0] + margin / 2) * abs(ux @ axis) + (h[1] + margin / 2) * abs(uy @ axis)

    d = cb - ca
    return all(abs(d @ ax) <= radius(ha, ya, ax) + radius(hb, yb, ax) for ax in axes)


def body_pose(data: mujoco.MjData, body_id: int) -> np.ndarray:
    t = np.eye(4)
    t[:3, :3] = data.xmat[body_id].reshape(3, 3)
    t[:3, 3] = data.xpos[body_id]
    return t


def quat_pose(pos, quat) -> np.ndarray:
    t = np.eye(4)
    t[:3, :3] = quat_to_mat(quat)
    t[:3, 3] = pos
    return t
