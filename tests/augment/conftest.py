"""Shared fixtures of the dataset-tool tests: tiny datasets written through the real CLI, once per session.

The machine has 2 shared cores and rendering is software (llvmpipe): camera datasets here are 48x64 and a
dozen steps long (structure only); the real, successful expert episodes are recorded in state mode.
"""

from __future__ import annotations

from pathlib import Path

import pytest

import lerobot_juicer  # noqa: F401  (gym ids)
from lerobot_juicer.augment.cli import main as augment_main

PIXEL_H, PIXEL_W, PIXEL_LEN = 48, 64, 12


def run_demos(root: Path, *extra: str, num_episodes: int = 2, repo_id: str = "local/test") -> int:
    return augment_main(["demos", "--task", "one_leg", "--num-episodes", str(num_episodes), "--repo-id", repo_id,
                         "--root", str(root), *extra])


def _shared(tmp_path_factory, name: str, *args: str) -> Path:
    """Write a dataset once per session, whichever test module (augment or viz) asks first."""
    root = tmp_path_factory.getbasetemp() / "shared_datasets" / name
    if not (root / "meta" / "juicer_demos.json").exists():
        assert run_demos(root, *args, repo_id=f"local/{name}") == 0
    return root


@pytest.fixture(scope="session")
def pixel_dataset(tmp_path_factory) -> Path:
    """2 short episodes (12 steps, kept whatever their outcome) with both cameras at 48x64."""
    return _shared(tmp_path_factory, "one_leg_pixels", "--obs-type", "pixels_state", "--image-height", str(PIXEL_H),
                   "--image-width", str(PIXEL_W), "--episode-length", str(PIXEL_LEN), "--keep", "all")


@pytest.fixture(scope="session")
def expert_dataset(tmp_path_factory) -> Path:
    """2 real successful scripted-expert episodes (state mode, ~600 steps each, --keep success)."""
    return _shared(tmp_path_factory, "one_leg_expert", "--obs-type", "state")
