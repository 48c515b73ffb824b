"""`juicer-view --save`: the .rrd file it writes reads back with rerun's own reader, with every view in it."""

from __future__ import annotations

import pytest
from rerun.experimental import RrdReader

from lerobot_juicer.augment.features import ACTION_GROUPS, STATE_GROUPS
from lerobot_juicer.viz.cli import main as view_main
from tests.augment.conftest import pixel_dataset, expert_dataset  # noqa: F401  (shared session fixtures)

PARTS = ["square_table_top", "square_table_leg1", "square_table_leg2", "square_table_leg3", "square_table_leg4"]


def _entities(path) -> dict[str, int]:
    reader = RrdReader(path)
    assert len(reader.recordings()) == 1
    rows: dict[str, int] = {}
    for chunk in reader.stream():
        rows[chunk.entity_path] = rows.get(chunk.entity_path, 0) + chunk.num_rows
    return rows


def _assert_views(rows: dict[str, int], cameras: bool) -> None:
    expected = ["/world/ee", "/world/target", "/markers/bottleneck", "/events"]
    expected += [f"/world/parts/{p}" for p in PARTS] + [f"/world/parts/{p}/boxes" for p in PARTS]
    expected += [f"/state/{g}" for g, _ in STATE_GROUPS] + [f"/action/{g}" for g, _ in ACTION_GROUPS]
    if cameras:
        expected += ["/cameras/front", "/cameras/wrist"]
    missing = [e for e in expected if e not in rows]
    assert not missing, f"missing entities {missing}; have {sorted(rows)}"
    assert ("/cameras/front" in rows) == cameras


def test_save_dataset_episode_reads_back(pixel_dataset, tmp_path):  # noqa: F811
    out = tmp_path / "ep1.rrd"
    assert view_main(["--repo-id", "local/one_leg_pixels", "--root", str(pixel_dataset), "--episode", "1",
                      "--save", str(out), "--jpeg-quality", "50"]) == 0
    rows = _entities(out)
    _assert_views(rows, cameras=True)
    assert rows["/cameras/front"] >= 12 and rows["/world/parts/square_table_leg4"] >= 12  # one per frame


def test_save_expert_dataset_marks_the_bottleneck(expert_dataset, tmp_path):  # noqa: F811
    out = tmp_path / "expert.rrd"
    assert view_main(["--repo-id", "local/one_leg_expert", "--root", str(expert_dataset), "--episode", "0",
                      "--save", str(out)]) == 0
    _assert_views(_entities(out), cameras=False)
    texts = []
    for chunk in RrdReader(out).stream():
        if chunk.entity_path == "/events":
            batch = chunk.to_record_batch()
            for name in batch.schema.names:
                if name.endswith("TextLog:text"):
                    texts += [str(v) for v in batch.column(name).to_pylist()]
    joined = " ".join(texts)
    assert "bottleneck at frame" in joined and "source=scripted" in joined and "success=True" in joined


def test_save_live_expert_rollout(tmp_path):
    out = tmp_path / "live.rrd"
    assert view_main(["--task", "one_leg", "--expert", "--seed", "1", "--episode-length", "6", "--image-height", "48",
                      "--image-width", "64", "--save", str(out)]) == 0
    rows = _entities(out)
    _assert_views(rows, cameras=True)
    assert rows["/cameras/wrist"] >= 6


def test_bad_arguments_are_named(pixel_dataset, tmp_path, capsys):  # noqa: F811
    with pytest.raises(SystemExit, match="out of range"):
        view_main(["--repo-id", "local/one_leg_pixels", "--root", str(pixel_dataset), "--episode", "7",
                   "--save", str(tmp_path / "x.rrd")])
    with pytest.raises(SystemExit):
        view_main(["--repo-id", "local/x"])
    assert "--episode" in capsys.readouterr().err
    with pytest.raises(SystemExit, match="no dataset"):
        view_main(["--repo-id", "local/x", "--root", str(tmp_path / "nope"), "--episode", "0"])
