"""Furniture tasks: one module per task (parts, holes, assembly pairs, success) on the shared task layer."""

from __future__ import annotations

from lerobot_juicer.envs.furniture.base import FurnitureTask

TASKS = ("one_leg", "lamp", "round_table", "square_table")


def make_task(name: str, **kwargs) -> FurnitureTask:
    """The task object for `name`; only one_leg is built so far."""
    if name == "one_leg":
        from lerobot_juicer.envs.furniture.one_leg import OneLeg

        return OneLeg(**kwargs)
    if name in TASKS:
        raise NotImplementedError(
            f"task {name!r} is not implemented yet (implemented: 'one_leg'); it will use the same task layer"
        )
    raise ValueError(f"unknown task {name!r}; expected one of {TASKS}")
