"""Every numeric setting has a unit and a valid range, in one place (core/settings.py): batch
mode refuses a value outside it with one line naming the setting, and the N-panel's property
cannot be dragged past it."""

from __future__ import annotations

import dataclasses
import json
import math

import pytest

from roomrecon_addon.core.errors import ScanFormatError
from roomrecon_addon.core.settings import UNITS, Settings, load_settings


def numeric_fields():
    """(section name, field) of every numeric setting."""
    settings = Settings()
    for section, attribute in Settings.SECTIONS.items():
        for field in dataclasses.fields(getattr(settings, attribute)):
            if field.type in (int, float, "int", "float"):
                yield section, field


def test_every_number_has_a_unit_and_a_range_that_holds_its_default():
    fields = list(numeric_fields())
    assert len(fields) >= 35
    for section, field in fields:
        limits, unit = field.metadata["limits"], field.metadata["unit"]
        assert limits is not None and limits[0] < limits[1], (section, field.name)
        assert unit in UNITS, (section, field.name)
        assert limits[0] <= field.default <= limits[1], (section, field.name)
        if "(m)" in field.metadata["help"] or field.name.endswith("_m"):
            assert unit == "m", (section, field.name)
        if "degrees" in field.metadata["help"] or field.name.endswith("_deg"):
            assert unit == "deg", (section, field.name)


@pytest.mark.parametrize("section, key, value, message", [
    ("mesh", "voxel_size", -1, "mesh.voxel_size must be between 0.002 and 0.2 m, got -1"),
    ("mesh", "simplify_ratio", 7, "mesh.simplify_ratio must be between 0.01 and 1, got 7"),
    ("mesh", "floor_grid", -3, "mesh.floor_grid must be between 2 and 200, got -3"),
    ("capture", "max_distance", 0, "capture.max_distance must be between 0.3 and 50 m"),
    ("texturing", "max_angle_deg", 120.0, "between 1 and 89 degrees, got 120.0"),
    ("plane2image", "pixels_per_metre", 10 ** 400, "got an integer of 401 digits"),
])
def test_a_setting_out_of_range_is_refused_naming_it(tmp_path, section, key, value, message):
    path = tmp_path / "settings.json"
    path.write_text(json.dumps({section: {key: value}}))
    with pytest.raises(ScanFormatError, match=message.replace(".", r"\.")):
        load_settings(path)


def test_a_setting_that_is_not_a_finite_number_is_refused(tmp_path):
    path = tmp_path / "settings.json"
    path.write_text('{"mesh": {"depth_max": NaN}}')
    with pytest.raises(ScanFormatError, match=r"mesh\.depth_max must be between .*, got nan"):
        load_settings(path)


def test_the_n_panel_properties_carry_the_units_limits_and_a_tooltip(addon):
    """Every registered RoomRecon property has a tooltip; a length shows as a length; a
    number cannot be set past the range batch mode enforces."""
    import bpy

    groups = {"mesh": "mesh", "capture": "capture", "texturing": "texturing",
              "plane2image": "plane2image"}
    props = bpy.context.scene.roomrecon
    for group in [props, *(getattr(props, name) for name in groups.values()),
                  bpy.context.scene.roomrecon_post_texturing]:
        for prop in group.bl_rna.properties:
            if prop.identifier in ("rna_type", "name") or prop.type == "POINTER":
                continue
            assert prop.description, (group.bl_rna.identifier, prop.identifier)
    for section, field in numeric_fields():
        if section not in groups:
            continue
        prop = getattr(props, groups[section]).bl_rna.properties[field.name]
        low, high = field.metadata["limits"]
        assert math.isclose(prop.hard_min, low, rel_tol=1e-6, abs_tol=1e-6), field.name
        assert math.isclose(prop.hard_max, high, rel_tol=1e-6, abs_tol=1e-6), field.name
        if field.metadata["unit"] == "m":
            assert prop.unit == "LENGTH", field.name
        assert not prop.name.endswith((" M", " Deg", " Px")), prop.name


def test_batch_mode_exits_2_with_one_line_naming_the_setting(tmp_path, small_sample_scan):
    import subprocess
    import sys

    from conftest import REPO

    config = tmp_path / "settings.json"
    config.write_text(json.dumps({"mesh": {"voxel_size": -1}}))
    result = subprocess.run([sys.executable, str(REPO / "batch" / "run.py"), "--scan",
                             str(small_sample_scan), "--out", str(tmp_path / "out"),
                             "--config", str(config)], capture_output=True, text=True,
                            cwd=REPO, timeout=300)
    assert result.returncode == 2
    assert result.stderr.strip().splitlines()[-1] == (
        f"error: {config}: setting mesh.voxel_size must be between 0.002 and 0.2 m, got -1")
    assert not (tmp_path / "out").exists()


def _setting_values():
    """Any JSON value a settings.json may hold for one setting, the awkward ones included."""
    from hypothesis import strategies as st

    scalars = st.one_of(st.none(), st.booleans(), st.integers(), st.integers(-10**400, 10**400),
                        st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=8))
    return st.recursive(scalars, lambda inner: st.lists(inner, max_size=3) |
                        st.dictionaries(st.text(max_size=4), inner, max_size=3), max_leaves=5)


def _settings_documents():
    """settings.json documents over the real sections and keys (and some unknown ones)."""
    from hypothesis import strategies as st

    known = [(section, field.name) for section, attribute in Settings.SECTIONS.items()
             for field in dataclasses.fields(getattr(Settings(), attribute))]
    keys = st.one_of(st.sampled_from(known), st.tuples(st.text(max_size=6), st.text(max_size=6)))
    return st.lists(st.tuples(keys, _setting_values()), max_size=4).map(_nested)


def _nested(pairs) -> dict:
    document: dict = {}
    for (section, key), value in pairs:
        document.setdefault(section, {})[key] = value
    return document


def test_any_settings_document_is_taken_within_range_or_refused_naming_the_setting(tmp_path):
    """Fuzzed: a settings.json either loads, every number within its limits, or is refused
    with ScanFormatError naming settings.json and the section or setting; nothing else."""
    from hypothesis import HealthCheck, given, settings as fuzz_settings

    path = tmp_path / "settings.json"

    @fuzz_settings(max_examples=300, derandomize=True, database=None, deadline=None,
                   suppress_health_check=[HealthCheck.too_slow])
    @given(_settings_documents())
    def loads_or_refuses(document):
        path.write_text(json.dumps(document, allow_nan=True))
        try:
            loaded = load_settings(path)
        except ScanFormatError as error:
            message = str(error)
            assert message.startswith(f"{path}: ") and "\n" not in message
            assert "section" in message or "setting" in message, message
            return
        for section, attribute in Settings.SECTIONS.items():
            for field in dataclasses.fields(getattr(loaded, attribute)):
                value = getattr(getattr(loaded, attribute), field.name)
                limits = field.metadata.get("limits")
                if limits is not None:
                    assert limits[0] <= value <= limits[1], (section, field.name, value)

    loads_or_refuses()
