"""Streaming slices and the on-disk SliceVolume: same pixels as the frames, bounded memory."""

import tracemalloc

import numpy as np
import pytest

from dynhair.capture import (
    SliceVolume,
    VideoFile,
    iter_col_slices,
    iter_row_slices,
    load_capture,
    write_video,
)
from dynhair.capture.testing import make_tiny_capture


def _video(path, T, h=96, w=64, seed=0):
    frames = np.random.default_rng(seed).integers(0, 256, (T, h, w, 3), dtype=np.uint8)
    write_video(path, frames, fps=120, lossless=True, gop=16)
    return frames


def test_row_and_col_bands_equal_frames(tmp_path):
    frames = _video(tmp_path / "v.mkv", 12, h=20, w=14)
    v = VideoFile(tmp_path / "v.mkv")
    seen = 0
    for y0, block in iter_row_slices(v, 6, 2, 10):
        np.testing.assert_array_equal(block, frames[2:10, y0:y0 + 6])
        seen += block.shape[1]
    assert seen == 20
    cols = list(iter_col_slices(v, 5))
    assert [x0 for x0, _ in cols] == [0, 5, 10]
    np.testing.assert_array_equal(np.concatenate([b for _, b in cols], axis=2), frames)


def test_slices_of_image_sequence(tmp_path):
    cap = load_capture(make_tiny_capture(tmp_path, views=1, frames=6))
    src = cap.views[0].source
    frames = np.stack(list(src.iter_frames()))
    for y0, block in iter_row_slices(src, 16, 1, 5):
        np.testing.assert_array_equal(block, frames[1:5, y0:y0 + 16])
    vol = SliceVolume.build(src, tmp_path / "vol.zarr", t_chunk=4, layouts=("row",))
    assert vol.layouts == ("row",)
    np.testing.assert_array_equal(vol.col(3), frames[:, :, 3])  # falls back to the row layout


def test_slice_volume_reads(tmp_path):
    frames = _video(tmp_path / "v.mkv", 21, h=30, w=20)
    vol = SliceVolume.build(VideoFile(tmp_path / "v.mkv"), tmp_path / "vol.zarr", t_chunk=8)
    vol = SliceVolume.open(tmp_path / "vol.zarr")  # reopens from disk
    assert vol.num_frames == 21 and vol.size == (20, 30) and vol.layouts == ("row", "col")
    np.testing.assert_array_equal(vol.row(29), frames[:, 29])
    np.testing.assert_array_equal(vol.row(7, 5, 13), frames[5:13, 7])
    np.testing.assert_array_equal(vol.col(19, 3), frames[3:, :, 19])
    np.testing.assert_array_equal(vol.rows(4, 11, 0, 9), frames[:9, 4:11])
    np.testing.assert_array_equal(vol.read(20), frames[20])
    np.testing.assert_array_equal(vol.read_slice(2, axis="col"), frames[:, :, 2])
    with pytest.raises(IndexError):
        vol.row(30)
    with pytest.raises(FileExistsError):
        SliceVolume.build(VideoFile(tmp_path / "v.mkv"), tmp_path / "vol.zarr")
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


def _peak(fn) -> int:
    tracemalloc.start()
    try:
        fn()
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def test_memory_scales_with_band_not_frames(tmp_path):
    """Peak allocation of streaming and of building the cache is bounded by the band /
    chunk, not by the number of frames: 4x the frames may not cost 4x the memory."""
    h, w, band, tc = 48, 64, 4, 16
    peaks = {}
    for T in (30, 120):
        _video(tmp_path / f"v{T}.mkv", T, h=h, w=w)
        v = VideoFile(tmp_path / f"v{T}.mkv")
        v.num_frames  # index built outside the measurement
        full = T * h * w * 3
        if T == 30:  # warm up lazy imports (zarr, codecs) outside the measurement
            SliceVolume.build(v, tmp_path / "warm.zarr", t_chunk=tc, row_chunk=16)

        def stream():
            for _, block in iter_row_slices(v, band):
                pass

        peaks[T] = (_peak(stream), _peak(lambda: SliceVolume.build(
            v, tmp_path / f"{T}.zarr", t_chunk=tc, row_chunk=16)))
        block = T * band * w * 3
        # the loop keeps one block while the next is filled: two blocks plus a few frames
        assert peaks[T][0] < 2 * block + 100_000, (T, peaks[T], block)
        assert peaks[T][0] < full / 4
    # streaming grows by the band blocks only; the cache build hardly at all
    assert peaks[120][0] - peaks[30][0] < 3 * 90 * band * w * 3
    assert peaks[120][1] < 1.5 * peaks[30][1] + 100_000
    assert peaks[120][1] < 120 * h * w * 3 * 0.75  # zarr has ~0.6 MB of fixed overhead
