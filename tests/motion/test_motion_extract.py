"""dynhair.motion.extract: the motion paths of a whole view, streamed band by band."""

import numpy as np
import pytest

from dynhair.capture import load_capture
from dynhair.capture.testing import make_tiny_capture
from dynhair.motion.extract import MotionPathsConfig, extract_view_paths


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    # every view is a random texture moving 1 px per frame to the right
    return make_tiny_capture(tmp_path_factory.mktemp("cap"), views=2, frames=8, size=(64, 48))


def test_band_streaming_gives_the_same_paths_as_one_band(tiny):
    source = load_capture(tiny).view("cam00").source
    whole = extract_view_paths(source, MotionPathsConfig())
    banded = extract_view_paths(source, MotionPathsConfig(memory_mb=1, slice_volume="never"))
    tiny_bands = extract_view_paths(source, MotionPathsConfig(memory_mb=1, slice_volume="always"))
    for other in (banded, tiny_bands):
        assert np.array_equal(whole.x, other.x) and np.array_equal(whole.slice, other.slice)


def test_config_is_checked():
    with pytest.raises(ValueError, match="direction"):
        MotionPathsConfig(direction="diagonal")
    with pytest.raises(ValueError, match="sigma"):
        MotionPathsConfig(sigma=1.5)
