"""Bad frames anywhere in a sequence: cheap header checks of every frame, and reads that
refuse a bad frame with one line naming view, frame, file and fix (issue 19, item 1)."""

import os
import struct
import zlib

import cv2
import numpy as np
import pytest

from dynhair.capture import FrameReadError, load_capture, read_image, validate_capture
from dynhair.capture.testing import make_tiny_capture
from dynhair.capture.views import FrameHeader, ImageSequence, read_frame_header


@pytest.fixture
def img():
    return np.random.default_rng(0).integers(0, 256, (24, 32, 3), dtype=np.uint8)


def truncate(path, keep=0.5):
    data = path.read_bytes()
    path.write_bytes(data[:int(len(data) * keep)])


def test_png_and_jpeg_headers(tmp_path, img):
    cv2.imwrite(str(tmp_path / "a.png"), img)
    cv2.imwrite(str(tmp_path / "a.jpg"), img)
    cv2.imwrite(str(tmp_path / "a.tif"), img)
    assert read_frame_header(tmp_path / "a.png") == FrameHeader(32, 24, "PNG", True)
    assert read_frame_header(tmp_path / "a.jpg") == FrameHeader(32, 24, "JPEG", True)
    h = read_frame_header(tmp_path / "a.tif")
    assert (h.width, h.height, h.complete) == (32, 24, False)


@pytest.mark.parametrize("name", ["a.png", "a.jpg"])
def test_truncated_file_is_refused_before_decoding(tmp_path, img, name, capfd):
    cv2.imwrite(str(tmp_path / name), img)
    truncate(tmp_path / name)
    with pytest.raises(FrameReadError, match="truncated"):
        read_frame_header(tmp_path / name)
    with pytest.raises(FrameReadError, match="truncated"):
        read_image(tmp_path / name)  # libjpeg would return a half-grey frame here
    assert capfd.readouterr().err == ""  # no stray libpng / libjpeg line


def test_damaged_png_is_refused_without_libpng_output(tmp_path, img, capfd):
    cv2.imwrite(str(tmp_path / "a.png"), img)
    data = bytearray((tmp_path / "a.png").read_bytes())
    data[len(data) // 2:len(data) // 2 + 40] = bytes(40)
    (tmp_path / "a.png").write_bytes(bytes(data))
    with pytest.raises(FrameReadError, match="corrupt PNG .CRC error in the IDAT chunk"):
        read_image(tmp_path / "a.png")
    assert capfd.readouterr().err == ""


def test_text_file_named_png(tmp_path):
    (tmp_path / "a.png").write_text("hello")
    with pytest.raises(FrameReadError, match="not a PNG file.*hello"):
        read_frame_header(tmp_path / "a.png")
    (tmp_path / "a.bmp").write_text("hello")
    with pytest.raises(FrameReadError, match="not an image"):
        read_frame_header(tmp_path / "a.bmp")
    with pytest.raises(FrameReadError, match="no such file"):
        read_frame_header(tmp_path / "missing.png")


def _exr_scanline(path, w, h, cut=0):
    """A minimal uncompressed one-channel (half) scanline EXR, written by hand."""
    def attr(name, kind, value):
        return name + b"\0" + kind + b"\0" + struct.pack("<i", len(value)) + value
    header = (b"\x76\x2f\x31\x01" + struct.pack("<i", 2)
              + attr(b"channels", b"chlist", b"Y\0" + struct.pack("<iBBBBii", 1, 0, 0, 0, 0, 1, 1) + b"\0")
              + attr(b"compression", b"compression", b"\0")
              + attr(b"dataWindow", b"box2i", struct.pack("<iiii", 0, 0, w - 1, h - 1))
              + attr(b"displayWindow", b"box2i", struct.pack("<iiii", 0, 0, w - 1, h - 1))
              + attr(b"lineOrder", b"lineOrder", b"\0")
              + attr(b"pixelAspectRatio", b"float", struct.pack("<f", 1))
              + attr(b"screenWindowCenter", b"v2f", struct.pack("<ff", 0, 0))
              + attr(b"screenWindowWidth", b"float", struct.pack("<f", 1)) + b"\0")
    start = len(header) + 8 * h
    row = 2 * w
    offsets = [start + y * (8 + row) for y in range(h)]
    body = b"".join(struct.pack("<ii", y, row) + b"\0" * row for y in range(h))
    data = header + struct.pack(f"<{h}Q", *offsets) + body
    path.write_bytes(data[:len(data) - cut])


def test_exr_header_and_truncation(tmp_path):
    _exr_scanline(tmp_path / "a.exr", 7, 5)
    assert read_frame_header(tmp_path / "a.exr") == FrameHeader(7, 5, "EXR", True)
    _exr_scanline(tmp_path / "b.exr", 7, 5, cut=3)
    with pytest.raises(FrameReadError, match="truncated EXR"):
        read_frame_header(tmp_path / "b.exr")


@pytest.fixture
def bad(tmp_path):
    """10 frames; frame 7 of cam01 the wrong size, frame 5 of cam00 truncated."""
    root = make_tiny_capture(tmp_path / "cap", views=2, frames=10)
    cv2.imwrite(str(root / "views/cam01/0007.png"), np.zeros((24, 32, 3), np.uint8))
    truncate(root / "views/cam00/0005.png")
    return root


def test_all_frames_checked(bad):
    assert validate_capture(bad) == []  # first and last frame only: both bad frames pass
    calls = []
    problems = validate_capture(bad, "all", lambda done, total: calls.append((done, total)))
    by_file = {p.file: p for p in problems}
    assert set(by_file) == {"views/cam00/0005.png", "views/cam01/0007.png"}, problems
    assert "truncated" in by_file["views/cam00/0005.png"].message
    assert "32x24 but the camera says 64x48" in by_file["views/cam01/0007.png"].message
    assert "re-render the frame at 64x48" in by_file["views/cam01/0007.png"].fix
    assert calls[-1] == (20, 20)


def test_many_bad_frames_are_summarised(tmp_path):
    root = make_tiny_capture(tmp_path / "cap", views=1, frames=12)
    for t in range(1, 11):
        (root / f"views/cam00/{t:04d}.png").write_text("x")
    problems = validate_capture(root, "all")
    assert len(problems) == 6 and "5 more frames cannot be read (frames 6, 7, 8, 9, 10)" \
        in problems[-1].message


def test_read_refuses_a_bad_frame_naming_view_frame_file_and_fix(bad):
    cap = load_capture(bad)
    with pytest.raises(FrameReadError) as e:
        cap.view("cam01").source.read(7)
    msg = str(e.value)
    assert "view cam01, frame 7" in msg and "0007.png is 32x24, the camera 64x48" in msg
    assert "fix:" in msg and "\n" not in msg
    with pytest.raises(FrameReadError, match=r"view cam00, frame 5: .*0005.png: truncated PNG"):
        cap.view("cam00").source.read(5)
    assert cap.view("cam00").source.read(4).shape == (48, 64, 3)


def test_sequence_without_size_keeps_reading_any_size(tmp_path, img):
    cv2.imwrite(str(tmp_path / "0000.png"), img)
    cv2.imwrite(str(tmp_path / "0001.png"), img[:10])
    seq = ImageSequence(tmp_path / "%04d.png")
    assert seq.read(1).shape == (10, 32, 3)
    with pytest.raises(FrameReadError, match="frame 1: .* is 32x10, the camera 32x24"):
        ImageSequence(tmp_path / "%04d.png", size=(32, 24)).read(1)
    assert os.path.exists(tmp_path / "0001.png")


def test_truncated_mask_is_a_problem_not_a_crash(tmp_path):
    root = make_tiny_capture(tmp_path / "cap", views=1, frames=2)
    truncate(root / "masks/cam00_0000.png")
    (p,) = validate_capture(root)
    assert p.file == "masks/cam00_0000.png" and "cannot be read" in p.message


def test_zlib_is_what_png_uses():  # keep the PNG checks honest: IEND's CRC is fixed
    assert struct.pack(">I", zlib.crc32(b"IEND")) == b"\xaeB`\x82"
