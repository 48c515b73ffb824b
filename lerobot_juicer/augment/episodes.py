"""Reading one episode's non-video columns at their stored dtypes, and exact replay from `sim_state`.

Upstream `LeRobotDataset.__getitem__` turns every numeric column into a torch tensor with `torch.tensor(list)`,
which makes float64 `sim_state` float32: restoring that is *not* exact. Read `sim_state` with
`load_episode` (pyarrow, float64) whenever the scene must be reset exactly.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow.compute as pc
import pyarrow.parquet as pq


def load_episode(root: str | Path, episode_index: int, columns: list[str] | None = None) -> dict[str, np.ndarray]:
    """Columns of episode `episode_index` of the dataset at `root`, as numpy arrays (frames first).

    List columns become (T, D) arrays of their stored dtype; scalar columns (T,); strings object arrays.
    """
    from lerobot.datasets.dataset_metadata import LeRobotDatasetMetadata

    root = Path(root)
    meta = LeRobotDatasetMetadata("local/episode", root=root)
    if not 0 <= episode_index < meta.total_episodes:
        raise IndexError(f"episode {episode_index} out of range: {root} has {meta.total_episodes} episodes")
    ep = meta.episodes[episode_index]
    path = root / meta.data_path.format(chunk_index=ep["data/chunk_index"], file_index=ep["data/file_index"])
    table = pq.read_table(path, columns=None if columns is None else sorted(set(columns) | {"episode_index"}))
    table = table.filter(pc.equal(table["episode_index"], episode_index))
    out = {}
    for name in table.column_names if columns is None else columns:
        col = table[name]
        if str(col.type).startswith(("list", "fixed_size_list", "large_list")):
            out[name] = np.stack([np.asarray(v) for v in col.to_numpy(zero_copy_only=False)]) if len(col) else \
                np.zeros((0,))
        else:
            out[name] = col.to_numpy(zero_copy_only=False)
    return out


def replay_errors(env, sim_state: np.ndarray, action: np.ndarray) -> np.ndarray:
    """For each t: restore sim_state[t], step action[t], and return max |get_state() - sim_state[t+1]|."""
    u = env.unwrapped
    errors = np.zeros(len(sim_state) - 1)
    for t in range(len(sim_state) - 1):
        u.set_state(sim_state[t])
        env.step(action[t])
        errors[t] = np.max(np.abs(u.get_state() - sim_state[t + 1]))
    return errors
