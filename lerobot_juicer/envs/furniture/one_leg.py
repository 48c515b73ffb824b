"""FurnitureBench `one_leg`: push the square tabletop into the corner fixture, then insert leg4 into one of
its four holes and screw it in. The other three legs lie on the table as obstacles."""

from __future__ import annotations

from dataclasses import dataclass, field

from lerobot_juicer.envs.furniture import square_table as st
from lerobot_juicer.envs.furniture.base import FurnitureTask
from lerobot_juicer.envs.furniture.primitives import NutSpec
from lerobot_juicer.envs.scene import OBSTACLE_FOOTPRINTS


@dataclass
class OneLeg(FurnitureTask):
    name: str = "one_leg"
    task_description: str = (
        "push the square tabletop into the corner of the fixture, then insert the blue leg into one of its "
        "holes and screw it in"
    )
    parts: list = field(default_factory=lambda: [st.TOP, *st.LEGS])
    episode_length: int = 1000  # FurnitureBench/JUICER eval cap (tasks.py task_timeout)
    max_gripper_width: float = 0.065
    fastenings: list = field(default_factory=list)
    assembly_pairs: list = field(default_factory=lambda: [(st.TOP, st.LEGS[3])])
    assembled_poses: dict = field(default_factory=lambda: {(st.TOP, st.LEGS[3]): st.assembled_leg_poses()})
    obstacles: list = field(default_factory=lambda: list(OBSTACLE_FOOTPRINTS))
    clearance: float = st.DEFAULT_CLEARANCE
    nut: NutSpec = field(default_factory=NutSpec)

    def build(self, spec) -> None:
        st.build_top(spec, self.clearance, self.nut)
        for leg in st.LEGS:
            st.build_leg(spec, leg, st.LEG4_RGBA if leg == st.LEGS[3] else st.LEG_RGBA)
        self.fastenings = st.leg_fastenings(spec, st.LEGS[3], self.nut)

    def initial_parts(self):
        return st.initial_parts()
