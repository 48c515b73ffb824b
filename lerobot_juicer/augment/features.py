"""The LeRobotDataset feature dict every juicer-augment tool writes (DESIGN.md §3), with human-readable names.

One function builds it, so shards written by parallel workers (and by later tools: backward augmentation,
harvesting) have byte-identical feature dicts and merge with upstream `aggregate_datasets`.

Per frame t (fps 10, `timestamp = t / 10`):

- `observation.images.front`, `observation.images.wrist`: video, (H, W, 3) uint8 RGB, the cameras at obs t
  (left out with `obs_type="state"`).
- `observation.state` (16, float32): EE position (3, m), EE 6-D rotation (6: first two columns of R),
  EE linear velocity (3, m/s), EE angular velocity (3, rad/s; both world = robot-base aligned),
  gripper width (1, m).
- `observation.environment_state` (7 x parts, float32): per part, in the task's fixed order, position (3, m)
  and quaternion (w, x, y, z; w >= 0), robot base frame (left out with `obs_type="pixels_agent_pos"`, as in
  the env).
- `action` (10, float32): the command chosen at obs t: target EE position (3, m, robot base frame), target
  6-D rotation (6), gripper (1: > 0 close, <= 0 open).
- `bottleneck` (bool, (1,)): True on the annotated bottleneck frame(s).
- `source` (string): `scripted`, `teleop`, `augmentation` or `rollout`.
- `sim_state` (float64, (state_dim,)): `env.unwrapped.get_state()` at obs t; `set_state(sim_state[t])` then
  `step(action[t])` reproduces frame t+1 exactly.
- `seed` (int64, (1,)): the `env.reset(seed=...)` of the episode the frame belongs to (-1: not from a reset).
- `episode_success` (bool, (1,)): whether the episode the frame belongs to ended in success.
- `origin_episode`, `origin_frame` (int64, (1,)): for `augmentation` episodes, the demo episode (its index in
  the dataset `juicer-augment backward` read) and the bottleneck frame of it that the trajectory was grown
  from (`seed` is then that demo's seed); -1 for every other source.
- `task` (the LeRobot task string): the env's natural-language task description.
"""

from __future__ import annotations

SOURCES = ("scripted", "teleop", "augmentation", "rollout")
CAMERAS = ("front", "wrist")
FPS = 10
ROBOT_TYPE = "franka_panda"

STATE_NAMES = [
    "ee_x", "ee_y", "ee_z",
    *[f"ee_rot6d_{i}" for i in range(6)],
    "ee_vx", "ee_vy", "ee_vz",
    "ee_wx", "ee_wy", "ee_wz",
    "gripper_width",
]
ACTION_NAMES = [
    "target_x", "target_y", "target_z",
    *[f"target_rot6d_{i}" for i in range(6)],
    "gripper",
]
POSE_SUFFIXES = ("x", "y", "z", "qw", "qx", "qy", "qz")

# Plot groups for the viewer: (group name, slice of the vector); every dimension is in exactly one group.
STATE_GROUPS = [("ee_pos", slice(0, 3)), ("ee_rot6d", slice(3, 9)), ("ee_linvel", slice(9, 12)),
                ("ee_angvel", slice(12, 15)), ("gripper_width", slice(15, 16))]
ACTION_GROUPS = [("target_pos", slice(0, 3)), ("target_rot6d", slice(3, 9)), ("gripper", slice(9, 10))]


def environment_state_names(parts: list[str]) -> list[str]:
    return [f"{part}_{s}" for part in parts for s in POSE_SUFFIXES]


def parts_from_names(names: list[str]) -> list[str]:
    """Inverse of `environment_state_names` (the part order of a dataset's environment_state)."""
    if len(names) % 7:
        raise ValueError(f"environment_state names must come in groups of 7, got {len(names)}")
    parts = []
    for k in range(0, len(names), 7):
        group = names[k:k + 7]
        part = group[0][: -len("_x")]
        if group != [f"{part}_{s}" for s in POSE_SUFFIXES]:
            raise ValueError(f"unexpected environment_state names {group}")
        parts.append(part)
    return parts


def dataset_features(parts: list[str], state_dim: int, obs_type: str = "pixels_state",
                     image_height: int = 240, image_width: int = 320) -> dict:
    """The feature dict for a task with `parts` (environment_state order) and `state_dim` (get_state size)."""
    if obs_type not in ("pixels_state", "pixels_agent_pos", "state"):
        raise ValueError(f"obs_type must be 'pixels_state', 'pixels_agent_pos' or 'state', got {obs_type!r}")
    features: dict = {}
    if obs_type != "state":
        for cam in CAMERAS:
            features[f"observation.images.{cam}"] = {
                "dtype": "video", "shape": (image_height, image_width, 3), "names": ["height", "width", "channels"]}
    features["observation.state"] = {"dtype": "float32", "shape": (len(STATE_NAMES),), "names": list(STATE_NAMES)}
    # The dataset's observations mirror the env's for the same obs_type, so a policy trained on it can be
    # evaluated in that env: pixels_agent_pos has no (privileged) environment_state.
    if obs_type != "pixels_agent_pos":
        features["observation.environment_state"] = {
            "dtype": "float32", "shape": (7 * len(parts),), "names": environment_state_names(parts)}
    features["action"] = {"dtype": "float32", "shape": (len(ACTION_NAMES),), "names": list(ACTION_NAMES)}
    features["bottleneck"] = {"dtype": "bool", "shape": (1,), "names": None}
    features["source"] = {"dtype": "string", "shape": (1,), "names": None}
    features["sim_state"] = {"dtype": "float64", "shape": (int(state_dim),), "names": None}
    features["seed"] = {"dtype": "int64", "shape": (1,), "names": None}
    features["episode_success"] = {"dtype": "bool", "shape": (1,), "names": None}
    features["origin_episode"] = {"dtype": "int64", "shape": (1,), "names": None}
    features["origin_frame"] = {"dtype": "int64", "shape": (1,), "names": None}
    return features


def env_features(env, obs_type: str | None = None) -> dict:
    """`dataset_features` for a made env (gym wrapper or unwrapped)."""
    u = env.unwrapped
    return dataset_features(list(u.task.parts), u.state_dim, obs_type or u.obs_type, u.image_height, u.image_width)


def camera_keys(features: dict) -> list[str]:
    return [k for k, f in features.items() if f["dtype"] in ("video", "image")]
