"""Image sequences and videos: exact random access, sequential decode, slices."""

import pickle

import cv2
import numpy as np
import pytest

from dynhair.capture import (
    FrameReadError,
    FrameSource,
    ImageSequence,
    VideoFile,
    open_frames,
    write_video,
)

W, H = 64, 48


def coded_frame(i: int) -> np.ndarray:
    """Frame whose index is written as 8 black/white bands: survives lossy coding."""
    a = np.zeros((H, W, 3), np.uint8)
    for b in range(8):
        if (i >> b) & 1:
            a[:, b * W // 8:(b + 1) * W // 8] = 255
    a[:, :, 1] = np.linspace(0, 255, W, dtype=np.uint8)  # some texture for the encoder
    return a


def decode_index(a: np.ndarray) -> int:
    bands = [a[4:-4, b * W // 8 + 2:(b + 1) * W // 8 - 2, 0].mean() for b in range(8)]
    return sum(1 << b for b, v in enumerate(bands) if v > 128)


@pytest.fixture(scope="module")
def lossy_mp4(tmp_path_factory):
    path = tmp_path_factory.mktemp("v") / "coded.mp4"
    assert write_video(path, (coded_frame(i) for i in range(45)), fps=120, gop=10) == 45
    return path


@pytest.fixture(scope="module")
def random_frames():
    return np.random.default_rng(1).integers(0, 256, (23, H, W, 3), dtype=np.uint8)


@pytest.mark.parametrize("suffix", [".mkv", ".mp4"])
def test_lossless_video_is_exact(tmp_path, random_frames, suffix):
    path = tmp_path / f"v{suffix}"
    write_video(path, random_frames, fps=30, lossless=True, gop=5)
    v = VideoFile(path)
    assert v.num_frames == 23 and v.size == (W, H)
    assert isinstance(v, FrameSource)
    order = [22, 0, 7, 8, 9, 3, 22, 21, 11, 4]  # jumps back, forward, last frame, non-keyframes
    for t in order:
        np.testing.assert_array_equal(v.read(t), random_frames[t])
    np.testing.assert_array_equal(np.stack(list(v.iter_frames(5, 23))), random_frames[5:])


def test_lossy_mp4_seeks_exactly(lossy_mp4):
    v = VideoFile(lossy_mp4)
    assert v.num_frames == 45
    keys = set(v.keyframes.tolist())
    assert 0 in keys and len(keys) < 45  # has non-keyframes
    import av

    with av.open(str(lossy_mp4)) as c:
        pts = [p.pts for p in c.demux(c.streams.video[0]) if p.size]
    assert pts != sorted(pts)  # B-frames: decode order differs from presentation order
    rng = np.random.default_rng(0)
    order = list(rng.permutation(45)) + [44, 44, 0, 43, 1, 2]
    got = [decode_index(v.read(int(t))) for t in order]
    assert got == [int(t) for t in order]
    assert [decode_index(f) for f in v.iter_frames(30, 45)] == list(range(30, 45))


def test_video_pickles_for_workers(lossy_mp4):
    v = VideoFile(lossy_mp4)
    v.read(3)
    w = pickle.loads(pickle.dumps(v))
    assert decode_index(w.read(17)) == 17 and w.num_frames == 45


def test_video_slices_match_frames(tmp_path, random_frames):
    path = tmp_path / "v.mkv"
    write_video(path, random_frames, fps=30, lossless=True)
    v = open_frames(path)
    assert isinstance(v, VideoFile)
    np.testing.assert_array_equal(v.read_slice(17, 2, 20), random_frames[2:20, 17])
    np.testing.assert_array_equal(v.read_slice(63, axis="col"), random_frames[:, :, 63])
    with pytest.raises(IndexError):
        v.read_slice(H, 0, 5)
    with pytest.raises(IndexError):
        v.read(23)


def test_image_sequence(tmp_path, random_frames):
    (tmp_path / "seq").mkdir()
    for t, img in enumerate(random_frames[:6]):
        cv2.imwrite(str(tmp_path / "seq" / f"f{t:03d}.png"), img[:, :, ::-1])
    seq = open_frames(tmp_path / "seq" / "f%03d.png")
    assert isinstance(seq, ImageSequence) and seq.num_frames == 6 and seq.size == (W, H)
    np.testing.assert_array_equal(seq.read(4), random_frames[4])
    np.testing.assert_array_equal(seq.read_slice(5, 1, 4), random_frames[1:4, 5])
    np.testing.assert_array_equal(seq.read_slice(9, axis="col"), random_frames[:6, :, 9])


def test_image_pixel_types(tmp_path):
    rgb = np.random.default_rng(2).integers(0, 256, (5, 7, 3), dtype=np.uint8)
    cv2.imwrite(str(tmp_path / "a16.png"), (rgb.astype(np.uint16) * 257)[:, :, ::-1])
    bgra = np.concatenate([rgb[:, :, ::-1], np.full((5, 7, 1), 7, np.uint8)], axis=2)
    cv2.imwrite(str(tmp_path / "a4.png"), bgra)
    cv2.imwrite(str(tmp_path / "g.png"), rgb[:, :, 0])
    from dynhair.capture import read_image

    np.testing.assert_array_equal(read_image(tmp_path / "a16.png"), rgb)
    np.testing.assert_array_equal(read_image(tmp_path / "a4.png"), rgb)
    np.testing.assert_array_equal(read_image(tmp_path / "g.png"), np.repeat(rgb[:, :, :1], 3, 2))
    with pytest.raises(FrameReadError, match="cannot read image"):
        read_image(tmp_path / "missing.png")


def test_write_video_pads_odd_sizes(tmp_path):
    frames = np.full((3, 11, 13, 3), 128, np.uint8)
    write_video(tmp_path / "odd.mp4", frames, fps=24)
    v = VideoFile(tmp_path / "odd.mp4")
    assert v.size == (14, 12) and v.num_frames == 3
    assert abs(int(v.read(2)[5, 5, 1]) - 128) <= 3


def test_write_video_rejects_bad_input(tmp_path):
    with pytest.raises(ValueError, match="uint8"):
        write_video(tmp_path / "x.mp4", [np.zeros((4, 4, 3), np.float32)], fps=24)
    with pytest.raises(ValueError, match="suffix"):
        write_video(tmp_path / "x.gif", [np.zeros((4, 4, 3), np.uint8)], fps=24)
    with pytest.raises(ValueError, match="no frames"):
        write_video(tmp_path / "x.mp4", [], fps=24)
    assert not list(tmp_path.iterdir())  # nothing half-written left behind


def test_corrupt_video_raises_frame_read_error(tmp_path):
    (tmp_path / "bad.mp4").write_bytes(b"\x00\x00\x00\x18ftypmp42" + b"\x00" * 100)
    with pytest.raises(FrameReadError, match="bad.mp4"):
        VideoFile(tmp_path / "bad.mp4").num_frames
    with pytest.raises(FrameReadError, match="no such video"):
        VideoFile(tmp_path / "none.mp4").read(0)
