"""batch/panel_mockup.py draws the N-panel as text from the panels' own draw() code, before
and after import and after Process Mesh, and the README shows what it draws."""

from __future__ import annotations

import subprocess
import sys

import pytest

from conftest import REPO

pytest.importorskip("bpy")
pytest.importorskip("open3d")


def test_the_mockup_script_draws_every_panel_in_each_state_and_the_readme_shows_it(
        small_sample_scan):
    run = subprocess.run([sys.executable, str(REPO / "batch" / "panel_mockup.py"), "--scan",
                          str(small_sample_scan)], capture_output=True, text=True, cwd=REPO,
                         timeout=600)
    assert run.returncode == 0, run.stderr
    mockup = run.stdout
    states = mockup.split("\n\n")
    assert [state.splitlines()[0] for state in states] == [
        "## Before import", "## After import (Mesh Processing unfolded)",
        "## After Process Mesh (Capture Plan unfolded)"]
    for state in states:
        for heading in ("RoomRecon", "Import", "Mesh Processing", "Capture Plan", "Texturing",
                        "Plane2Image", "Post-Texturing", "Export"):
            assert f" {heading} " in state or state.count(f" {heading}\n"), (heading, state)
    assert "[ Run All ] (greyed)" in states[0] and "[ Run All ]\n" in states[1]
    assert "▸ Fusion" in states[1] and "Floor 0 m, ceiling 2.6 m" in states[1]
    assert "▸ Mesh Processing ✓" in states[2] and "Camera Height: 1.5 m" in states[2]
    assert "Info:" not in mockup  # the operators' reports go to stderr
    assert mockup.strip() in (REPO / "README.md").read_text(encoding="utf-8")
