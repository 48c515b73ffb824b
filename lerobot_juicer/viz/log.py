"""Rerun logging shared by `juicer-view`'s dataset and live modes: one call per frame.

Entity paths (time lines `frame_index` (sequence) and `timestamp` (seconds)):

- `cameras/front`, `cameras/wrist`: the camera images (JPEG-compressed);
- `world`: the robot base frame (z up); `world/ee` the end-effector frame (axes, from observation.state),
  `world/target` the commanded EE pose (smaller axes, from action), `world/parts/<part>` each part as its
  boxes / cylinders at its pose (from observation.environment_state), `world/table` the table top and
  `world/fixture` the corner fixture (static);
- `state/<group>` and `action/<group>`: named scalar plots (groups: ee_pos, ee_rot6d, ee_linvel, ee_angvel,
  gripper_width; target_pos, target_rot6d, gripper);
- `markers/bottleneck` (1 on bottleneck frames, else 0), `markers/success` (the episode's flag at every
  frame in dataset mode; `info["is_success"]` live) and `events` (a text log: the episode's source/seed/success
  at frame 0, each bottleneck frame, the end).
"""

from __future__ import annotations

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from lerobot_juicer.augment.features import ACTION_GROUPS, ACTION_NAMES, STATE_GROUPS, STATE_NAMES
from lerobot_juicer.envs.furniture import square_table as st
from lerobot_juicer.envs.scene import OBSTACLES, TABLE_Z
from lerobot_juicer.geometry import rot6d_to_mat

_Y_ALONG_Z = rr.Quaternion(xyzw=[-np.sqrt(0.5), 0.0, 0.0, np.sqrt(0.5)])  # rotates a cylinder's z axis onto y


def _rgba(c) -> list[int]:
    return [int(round(255 * x)) for x in c]


def part_shapes(part: str) -> list[dict]:
    """Primitives of a part in its own frame (dimensions from envs/furniture/square_table.py)."""
    if part == st.TOP:
        return [{"kind": "box", "half": st.TOP_HALF, "center": (0.0, 0.0, 0.0), "color": st.TOP_RGBA}]
    if part in st.LEGS:
        color = st.LEG4_RGBA if part == st.LEGS[3] else st.LEG_RGBA
        top, tip = -0.030, st.PEG_TIP[1]
        return [{"kind": "box", "half": st.LEG_HALF, "center": (0.0, st.LEG_BOX_Y, 0.0), "color": color},
                {"kind": "cylinder", "radius": st.PEG_RADIUS, "length": top - tip, "center": (0.0, (top + tip) / 2, 0.0),
                 "color": color}]
    return [{"kind": "box", "half": (0.02, 0.02, 0.02), "center": (0.0, 0.0, 0.0), "color": (0.7, 0.7, 0.7, 1.0)}]


def blueprint(cameras: list[str]) -> rrb.Blueprint:
    views = [rrb.Spatial2DView(origin=f"cameras/{c}", name=c) for c in cameras]
    plots = [rrb.TimeSeriesView(origin=f"state/{g}", name=f"state {g}") for g, _ in STATE_GROUPS]
    plots += [rrb.TimeSeriesView(origin=f"action/{g}", name=f"action {g}") for g, _ in ACTION_GROUPS]
    left = [rrb.Spatial3DView(origin="world", name="scene")] + ([rrb.Horizontal(*views)] if views else [])
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(*left),
            rrb.Vertical(rrb.Grid(*plots), rrb.TimeSeriesView(origin="markers", name="markers"),
                         rrb.TextLogView(origin="events", name="events"), row_shares=[4, 1, 1]),
            column_shares=[3, 2],
        ),
        collapse_panels=True,
    )


class EpisodeLogger:
    """Logs frames of one episode into `rec` (a rerun RecordingStream)."""

    def __init__(self, rec: rr.RecordingStream, parts: list[str], fps: int = 10, jpeg_quality: int = 80,
                 state_names: list[str] | None = None, action_names: list[str] | None = None):
        self.rec, self.parts, self.fps, self.jpeg_quality = rec, list(parts), fps, jpeg_quality
        self.state_names = list(state_names or STATE_NAMES)
        self.action_names = list(action_names or ACTION_NAMES)
        self._log_static()

    def _log_static(self) -> None:
        rec = self.rec
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        rec.log("world/table", rr.Boxes3D(centers=[[0.45, 0.0, TABLE_Z - 0.005]], half_sizes=[[0.45, 0.45, 0.005]],
                                          colors=[[200, 200, 200, 90]], fill_mode="solid"), static=True)
        rec.log("world/fixture", rr.Boxes3D(centers=[c for c, _ in OBSTACLES.values()],
                                            half_sizes=[h for _, h in OBSTACLES.values()],
                                            colors=[[90, 90, 90, 255]] * len(OBSTACLES), fill_mode="solid"), static=True)
        rec.log("world/ee", rr.TransformAxes3D(0.08), static=True)
        rec.log("world/target", rr.TransformAxes3D(0.04), static=True)
        for part in self.parts:
            shapes = part_shapes(part)
            boxes = [s for s in shapes if s["kind"] == "box"]
            cyl = [s for s in shapes if s["kind"] == "cylinder"]
            if boxes:
                rec.log(f"world/parts/{part}/boxes", rr.Boxes3D(
                    half_sizes=[b["half"] for b in boxes], centers=[b["center"] for b in boxes],
                    colors=[_rgba(b["color"]) for b in boxes], fill_mode="solid", labels=[part] + [""] * (len(boxes) - 1),
                    show_labels=False), static=True)
            if cyl:
                rec.log(f"world/parts/{part}/cylinders", rr.Cylinders3D(
                    lengths=[c["length"] for c in cyl], radii=[c["radius"] for c in cyl],
                    centers=[c["center"] for c in cyl], quaternions=[_Y_ALONG_Z] * len(cyl),
                    colors=[_rgba(c["color"]) for c in cyl], fill_mode="solid"), static=True)
        for prefix, groups, names in (("state", STATE_GROUPS, self.state_names),
                                      ("action", ACTION_GROUPS, self.action_names)):
            for group, sl in groups:
                rec.log(f"{prefix}/{group}", rr.SeriesLines(names=names[sl]), static=True)
        rec.log("markers/bottleneck", rr.SeriesPoints(names="bottleneck", marker_sizes=4.0), static=True)
        rec.log("markers/success", rr.SeriesLines(names="success"), static=True)

    def event(self, t: int, text: str, level: str = "INFO") -> None:
        self._time(t)
        self.rec.log("events", rr.TextLog(text, level=level))

    def _time(self, t: int) -> None:
        self.rec.set_time("frame_index", sequence=int(t))
        self.rec.set_time("timestamp", duration=float(t) / self.fps)

    def log_frame(self, t: int, state: np.ndarray, action: np.ndarray, env_state: np.ndarray | None = None,
                  images: dict[str, np.ndarray] | None = None, bottleneck: bool = False,
                  success: bool | None = None) -> None:
        rec = self.rec
        self._time(t)
        for cam, img in (images or {}).items():
            rec.log(f"cameras/{cam}", rr.Image(np.ascontiguousarray(img)).compress(jpeg_quality=self.jpeg_quality))
        state = np.asarray(state, dtype=np.float64)
        action = np.asarray(action, dtype=np.float64)
        rec.log("world/ee", rr.Transform3D(translation=state[:3], mat3x3=rot6d_to_mat(state[3:9])))
        rec.log("world/target", rr.Transform3D(translation=action[:3], mat3x3=rot6d_to_mat(action[3:9])))
        if env_state is not None:
            pose = np.asarray(env_state, dtype=np.float64).reshape(-1, 7)
            for part, p in zip(self.parts, pose):
                w, x, y, z = p[3:7]
                rec.log(f"world/parts/{part}", rr.Transform3D(translation=p[:3], quaternion=rr.Quaternion(xyzw=[x, y, z, w])))
        for prefix, groups, vec in (("state", STATE_GROUPS, state), ("action", ACTION_GROUPS, action)):
            for group, sl in groups:
                rec.log(f"{prefix}/{group}", rr.Scalars(vec[sl]))
        rec.log("markers/bottleneck", rr.Scalars([1.0 if bottleneck else 0.0]))
        if success is not None:
            rec.log("markers/success", rr.Scalars([1.0 if success else 0.0]))
        if bottleneck:
            rec.log("events", rr.TextLog(f"bottleneck at frame {t}", level="WARN"))
