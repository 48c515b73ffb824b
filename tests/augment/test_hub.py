"""`--push-to-hub`, tested at the Hub API boundary: there is no network here, so the HfApi calls that
`LeRobotDataset.push_to_hub` makes (create_repo, upload_folder, tags) and the dataset-card upload are replaced
by a local fake that records them. Nothing leaves the machine."""

from __future__ import annotations

import huggingface_hub
import huggingface_hub.repocard
import pytest

from tests.augment.conftest import run_demos

FAKE_TOKEN = "hf_fake_token_for_tests_0123456789"


@pytest.fixture
def fake_hub(monkeypatch):
    calls = []

    def record(name):
        def fake(*args, **kwargs):
            calls.append((name, kwargs))
            return f"https://huggingface.co/fake/{name}"
        return fake

    for name in ("create_repo", "upload_folder", "upload_large_folder", "create_branch", "create_tag", "delete_tag"):
        monkeypatch.setattr(huggingface_hub.HfApi, name, record(name))
    monkeypatch.setattr(huggingface_hub.repocard, "upload_file", record("upload_card"))
    monkeypatch.setattr(huggingface_hub.RepoCard, "validate", lambda self, repo_type=None: None)
    monkeypatch.setenv("HF_TOKEN", FAKE_TOKEN)
    return calls


def test_push_to_hub_uploads_the_finalized_dataset(tmp_path, fake_hub, capsys):
    root = tmp_path / "pushed"
    rc = run_demos(root, "--obs-type", "state", "--episode-length", "4", "--keep", "all", "--push-to-hub",
                   "--private", num_episodes=1, repo_id="someone/one_leg_push")
    assert rc == 0
    names = [n for n, _ in fake_hub]
    assert names[0] == "create_repo" and "upload_folder" in names and "upload_card" in names
    create = dict(fake_hub[0][1])
    assert create["repo_id"] == "someone/one_leg_push" and create["repo_type"] == "dataset" and create["private"]
    upload = next(kw for n, kw in fake_hub if n == "upload_folder")
    assert str(upload["folder_path"]) == str(root) and upload["repo_type"] == "dataset"
    assert any(n == "create_tag" and kw.get("tag") == "v3.0" for n, kw in fake_hub)
    out = capsys.readouterr()
    assert FAKE_TOKEN not in out.out + out.err
    assert "pushed to https://huggingface.co/datasets/someone/one_leg_push" in out.err


def test_push_without_a_token_says_how_to_log_in(tmp_path, monkeypatch, fake_hub, capsys):
    monkeypatch.delenv("HF_TOKEN")
    monkeypatch.setattr(huggingface_hub, "get_token", lambda: None)
    rc = run_demos(tmp_path / "p", "--obs-type", "state", "--episode-length", "3", "--keep", "all", "--push-to-hub",
                   num_episodes=1, repo_id="someone/x")
    assert rc == 2
    assert "hf auth login" in capsys.readouterr().err
    assert not [n for n, _ in fake_hub if n == "upload_folder"]
