"""Pushing a finalized dataset to the Hugging Face Hub with upstream `LeRobotDataset.push_to_hub`.

The token comes from the usual places (`HF_TOKEN`, `hf auth login`); it is never read into our own code
beyond checking that one exists, and never printed.
"""

from __future__ import annotations

from pathlib import Path

from lerobot_juicer.augment.shards import JuicerDataError, dataset_exists


def check_repo_id(repo_id: str) -> str:
    parts = repo_id.split("/")
    if len(parts) != 2 or not all(parts) or any(c.isspace() for c in repo_id):
        raise JuicerDataError(f"--repo-id must look like '<user_or_org>/<name>', got {repo_id!r}")
    return repo_id


def push_dataset(repo_id: str, root: Path, private: bool = False, tags: list[str] | None = None) -> str:
    """Upload the dataset at `root` to the dataset repo `repo_id` (created if needed) and tag it v3.0."""
    import huggingface_hub
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    check_repo_id(repo_id)
    if not dataset_exists(root):
        raise JuicerDataError(f"no finalized dataset at {root} to push")
    if huggingface_hub.get_token() is None:
        raise JuicerDataError("--push-to-hub needs a Hugging Face token: run `hf auth login` or set HF_TOKEN")
    ds = LeRobotDataset(repo_id, root=root, video_backend="pyav")
    try:
        ds.push_to_hub(private=private, tags=tags, license="apache-2.0")
    except Exception as e:  # noqa: BLE001 - say what failed, keep the cause chained
        raise JuicerDataError(f"pushing {root} to the Hub as {repo_id} failed: {type(e).__name__}: {e}") from e
    return f"https://huggingface.co/datasets/{repo_id}"
