"""MotionPaths container and its on-disk format (readable with numpy alone)."""

import json
import subprocess
import sys

import numpy as np
import pytest

from dynhair.motion.paths import MotionPaths


def sample_paths():
    return MotionPaths.from_lists([(3, 0, [1.0, 2.0, 3.5]), (5, 1, [7.0, 7.25]), (3, 2, [9.0, 8.0, 7.0, 6.0])],
                                  width=20, height=10, num_frames=6)


def test_container_basics():
    p = sample_paths()
    assert p.num_paths == 3 and p.num_samples == 9
    assert p.lengths().tolist() == [3, 2, 4]
    assert p.start_frames().tolist() == [0, 1, 2]
    assert p.image_xy()[3].tolist() == [7.0, 5.0]
    offsets, t, x = p.on_slice(3)
    assert offsets.tolist() == [0, 3, 7] and t.tolist() == [0, 1, 2, 2, 3, 4, 5]


def test_save_load_roundtrip(tmp_path):
    p = sample_paths()
    q = MotionPaths.load(p.save(tmp_path / "v" / "paths.npz"))
    for name in ("path", "slice", "t", "x", "confidence"):
        a, b = getattr(p, name), getattr(q, name)
        assert a.dtype == b.dtype and np.array_equal(a, b)
    assert (q.direction, q.width, q.height, q.num_frames) == ("horizontal", 20, 10, 6)


def test_file_is_readable_with_numpy_alone(tmp_path):
    f = sample_paths().save(tmp_path / "paths.npz")
    code = (
        "import json, sys, numpy as np\n"
        f"d = np.load({str(f)!r}, allow_pickle=False)\n"
        "n = {len(d[k]) for k in ('path', 'slice', 't', 'x', 'confidence')}\n"
        "print(json.dumps({'lengths': sorted(n), 'direction': str(d['direction']),"
        " 'size': [int(d['width']), int(d['height']), int(d['num_frames'])],"
        " 'dtypes': [str(d[k].dtype) for k in ('path', 'slice', 't', 'x', 'confidence')],"
        " 'dynhair': any(m.startswith('dynhair') for m in sys.modules)}))\n"
    )
    out = json.loads(subprocess.run([sys.executable, "-c", code], check=True, capture_output=True,
                                    text=True).stdout)
    assert out == {"lengths": [9], "direction": "horizontal", "size": [20, 10, 6],
                   "dtypes": ["int64", "int32", "int32", "float32", "float32"], "dynhair": False}


def test_bad_inputs_are_explained(tmp_path):
    with pytest.raises(ValueError, match="equal"):
        MotionPaths(np.zeros(3), np.zeros(2), np.zeros(3), np.zeros(3), np.zeros(3))
    with pytest.raises(ValueError, match="consecutive"):
        MotionPaths(np.zeros(2), np.zeros(2), np.array([0, 2]), np.zeros(2), np.zeros(2))
    with pytest.raises(ValueError, match="grouped"):
        MotionPaths(np.array([1, 0]), np.zeros(2), np.zeros(2), np.zeros(2), np.zeros(2))
    with pytest.raises(FileNotFoundError, match="no motion-path file"):
        MotionPaths.load(tmp_path / "nope.npz")
    np.savez(tmp_path / "bad.npz", path=np.zeros(2))
    with pytest.raises(ValueError, match="missing arrays"):
        MotionPaths.load(tmp_path / "bad.npz")


def test_concatenate_renumbers():
    a, b = sample_paths(), sample_paths()
    c = MotionPaths.concatenate([a, b], width=20, height=10, num_frames=6)
    assert c.num_paths == 6 and np.array_equal(np.unique(c.path), np.arange(6))
