"""core.output_folder: a run's OUT holds one whole run or is unchanged."""

from __future__ import annotations

import os

import pytest

from roomrecon_addon.core.output_folder import check_replaceable, publish, relocated, staged


def test_a_failed_run_leaves_out_unchanged_and_no_staging_folder(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "report.json").write_text("earlier")
    with pytest.raises(RuntimeError):
        with staged(out) as staging:
            (staging / "room.glb").write_bytes(b"half")
            raise RuntimeError("the run failed")
    assert sorted(path.name for path in tmp_path.iterdir()) == ["out"]
    assert [path.name for path in out.iterdir()] == ["report.json"]


def test_a_published_run_replaces_out_whole_with_the_users_permissions(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "report.json").write_text("earlier")
    (out / "room.blend").write_text("earlier")
    with staged(out) as staging:
        (staging / "report.json").write_text("new")
        publish(staging, out)
    assert sorted(path.name for path in tmp_path.iterdir()) == ["out"]
    assert [path.name for path in out.iterdir()] == ["report.json"]
    assert (out / "report.json").read_text() == "new"
    umask = os.umask(0)
    os.umask(umask)
    assert out.stat().st_mode & 0o777 == 0o777 & ~umask


@pytest.mark.parametrize("contents, refused", [({}, False), ({"report.json": "{}"}, False),
                                               ({"notes.txt": "mine"}, True)])
def test_only_a_new_empty_or_earlier_run_folder_may_be_replaced(tmp_path, contents, refused):
    out = tmp_path / "out"
    out.mkdir()
    for name, text in contents.items():
        (out / name).write_text(text)
    if refused:
        with pytest.raises(ValueError, match="not a RoomRecon run's"):
            check_replaceable(out)
    else:
        check_replaceable(out)
    check_replaceable(tmp_path / "new")
    (tmp_path / "file").write_text("")
    with pytest.raises(ValueError, match="is a file"):
        check_replaceable(tmp_path / "file")


def test_report_paths_move_from_the_staging_folder_to_out(tmp_path):
    staging, out = tmp_path / ".out.partial-1", tmp_path / "out"
    document = {"outputs": {"glb": str(staging / "room.glb")},
                "planes": [str(staging / "planes" / "floor.png")],
                "scan": str(tmp_path / "scan"), "similar": str(staging) + "-other", "n": 3}
    assert relocated(document, staging, out) == {
        "outputs": {"glb": str(out / "room.glb")}, "planes": [str(out / "planes" / "floor.png")],
        "scan": str(tmp_path / "scan"), "similar": str(staging) + "-other", "n": 3}
