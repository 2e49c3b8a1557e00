"""Tests for dynhair.synth.conditions: the motion benchmark's condition captures."""

import pytest

from dynhair.synth import get_preset
from dynhair.synth.conditions import BASE_CONFIG, CONDITIONS, build_condition_captures


def test_every_condition_is_a_valid_capture_config_and_wind_changes_only_the_motion():
    cfgs = {name: get_preset("demo").with_overrides(**{**BASE_CONFIG, **over}).to_dict()
            for name, over in CONDITIONS.items()}
    differ = {k for k in cfgs["clean"] if cfgs["clean"][k] != cfgs["wind"][k]}
    assert differ == {"motion", "wind", "hair_friction"}
    assert cfgs["wind"]["motion"] == "still" and cfgs["wind"]["wind"] > 0


def test_unknown_condition_is_refused(tmp_path):
    with pytest.raises(ValueError, match="unknown condition"):
        build_condition_captures(tmp_path, ["fog"])
