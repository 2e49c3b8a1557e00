"""Property tests (hypothesis) of every reader of outside files: ``capture.json``, the COLMAP
text files, ``.hair``, ``.data``, ``.tfx``, PLY and the frame headers.

Random bytes, a valid file truncated anywhere and a valid file with bytes overwritten must
each either read or raise the reader's one documented error, whose message names the file —
never another exception (a crash), never more than :data:`TIME_LIMIT_S` seconds (a hang), never
more than :data:`MEMORY_LIMIT` bytes allocated (a size field believed). Examples are bounded
(``max_examples``, small files, no shrinking deadline) so the whole module stays well under
30 s in ``make test``; ``derandomize`` makes every run draw the same examples.
"""

import json
import signal
import struct
import tempfile
import tracemalloc
from contextlib import contextmanager
from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dynhair.capture import load_capture
from dynhair.capture.camera import Camera
from dynhair.capture.colmap import ColmapError, read_colmap_cameras, write_colmap_cameras
from dynhair.capture.testing import make_tiny_capture
from dynhair.capture.views import FrameReadError, read_frame_header
from dynhair.export.cyhair import read_cyhair, write_cyhair
from dynhair.export.ply import read_ply_strands, write_ply_strands
from dynhair.export.tressfx import read_tfx
from dynhair.export.usc import read_usc_data, write_usc_data
from dynhair.strands import StrandSet

TIME_LIMIT_S = 5
MEMORY_LIMIT = 64 * 2**20       # bytes allocated by one read of a file of at most a few kB
EXAMPLES = settings(max_examples=40, deadline=None, derandomize=True, database=None,
                    suppress_health_check=[HealthCheck.too_slow])


@contextmanager
def bounded(what: str):
    """Fail on a read that runs past TIME_LIMIT_S or allocates more than MEMORY_LIMIT."""
    def alarm(signum, frame):
        raise TimeoutError(f"{what}: still reading after {TIME_LIMIT_S} s (a hang)")

    old = signal.signal(signal.SIGALRM, alarm)
    signal.alarm(TIME_LIMIT_S)
    tracemalloc.start()
    try:
        yield
    finally:
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)
    assert peak < MEMORY_LIMIT, f"{what}: {peak / 2**20:.0f} MB allocated (a size field believed?)"


def read_or_clear_error(read, path: Path, errors):
    """``read(path)`` reads, or raises one of ``errors`` naming the file."""
    with bounded(str(path)):
        try:
            read(path)
        except errors as exc:
            assert path.name in str(exc), f"error does not name the file: {exc!r}"
            assert str(exc).strip(), "empty error message"


def _strands(n=5, k=6, seed=0) -> StrandSet:
    rng = np.random.default_rng(seed)
    return StrandSet.from_dense(rng.normal(size=(n, k, 3)).astype(np.float32))


def _sample(write) -> bytes:
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "sample"
        write(p)
        return p.read_bytes()


def _tfx(path):
    pos = np.random.default_rng(0).normal(size=(4, 5, 3)).astype("<f4")
    header = struct.pack("<fII5I32I", 4.0, 4, 5, 160, 0, 0, 0, 0, *[0] * 32)
    w = np.ones((4, 5, 1), "<f4")
    path.write_bytes(header + np.concatenate([pos, w], 2).tobytes())


def _png(path):
    ok, buf = cv2.imencode(".png", np.full((6, 8, 3), 90, np.uint8))
    path.write_bytes(buf.tobytes())


def _jpeg(path):
    ok, buf = cv2.imencode(".jpg", np.full((6, 8, 3), 90, np.uint8))
    path.write_bytes(buf.tobytes())


# reader, its error, a valid sample file's bytes, the suffix the reader expects
READERS = {
    "hair": (lambda p: read_cyhair(p), ValueError,
             _sample(lambda p: write_cyhair(p, _strands())), ".hair"),
    "data": (lambda p: read_usc_data(p), ValueError,
             _sample(lambda p: write_usc_data(p, _strands())), ".data"),
    "ply_binary": (read_ply_strands, ValueError,
                   _sample(lambda p: write_ply_strands(p, _strands(), binary=True)), ".ply"),
    "ply_ascii": (read_ply_strands, ValueError,
                  _sample(lambda p: write_ply_strands(p, _strands(), binary=False)), ".ply"),
    "tfx": (read_tfx, ValueError, _sample(_tfx), ".tfx"),
    "png_header": (read_frame_header, FrameReadError, _sample(_png), ".png"),
    "jpeg_header": (read_frame_header, FrameReadError, _sample(_jpeg), ".jpg"),
}


def _mutations(sample: bytes):
    """Random bytes; the sample truncated; the sample with a few bytes overwritten (size
    fields turned huge, counts negative, ...)."""
    n = len(sample)
    overwrite = st.lists(st.tuples(st.integers(0, n - 1), st.binary(min_size=1, max_size=4)),
                         min_size=1, max_size=4).map(lambda edits: _apply(sample, edits))
    return st.one_of(st.binary(max_size=600), st.integers(0, n).map(lambda k: sample[:k]),
                     overwrite, st.binary(max_size=64).map(lambda b: sample[:16] + b))


def _apply(sample: bytes, edits) -> bytes:
    b = bytearray(sample)
    for at, new in edits:
        b[at:at + len(new)] = new
    return bytes(b)


@pytest.mark.parametrize("name", sorted(READERS))
def test_reader_reads_or_raises_one_clear_error(name, tmp_path_factory):
    read, errors, sample, suffix = READERS[name]
    folder = tmp_path_factory.mktemp(name)
    path = folder / f"file{suffix}"
    path.write_bytes(sample)
    read(path)          # the sample itself reads

    @EXAMPLES
    @given(data=_mutations(sample))
    def check(data):
        path.write_bytes(data)
        read_or_clear_error(read, path, errors)

    check()


def test_exr_header_reads_or_raises_one_clear_error(tmp_path_factory):
    """A minimal scanline EXR header (channels, compression, dataWindow, ...) and offsets."""
    def attr(name, kind, value):
        return name + b"\0" + kind + b"\0" + struct.pack("<i", len(value)) + value

    header = (b"\x76\x2f\x31\x01" + struct.pack("<I", 2)
              + attr(b"compression", b"compression", b"\0")
              + attr(b"dataWindow", b"box2i", struct.pack("<4i", 0, 0, 3, 1))
              + b"\0")
    chunks = b"".join(struct.pack("<ii", y, 4) + b"\0" * 4 for y in range(2))
    start = len(header) + 16
    sample = header + struct.pack("<2Q", start, start + 12) + chunks
    path = tmp_path_factory.mktemp("exr") / "f.exr"
    path.write_bytes(sample)
    assert read_frame_header(path).width == 4

    @EXAMPLES
    @given(data=_mutations(sample))
    def check(data):
        path.write_bytes(data)
        read_or_clear_error(read_frame_header, path, FrameReadError)

    check()


def test_colmap_text_reads_or_raises_one_clear_error(tmp_path_factory):
    folder = tmp_path_factory.mktemp("colmap")
    cams = {f"cam{i:02d}": Camera(K=np.array([[50.0, 0, 32], [0, 50, 24], [0, 0, 1]]),
                                  R=np.eye(3), t=np.array([0.1 * i, 0, 1.0]), width=64, height=48)
            for i in range(2)}
    write_colmap_cameras(folder, cams)
    samples = {n: (folder / n).read_bytes() for n in ("cameras.txt", "images.txt")}
    assert set(read_colmap_cameras(folder)) == set(cams)

    @EXAMPLES
    @given(which=st.sampled_from(sorted(samples)), data=st.data())
    def check(which, data):
        for n, b in samples.items():
            (folder / n).write_bytes(b)
        mutated = data.draw(st.one_of(_mutations(samples[which]), _text_lines(samples[which])))
        (folder / which).write_bytes(mutated)
        with bounded(which):
            try:
                read_colmap_cameras(folder)
            except ColmapError as exc:
                assert ".txt" in str(exc), exc

    check()


def _text_lines(sample: bytes):
    """The text file with one line replaced by random words and numbers."""
    lines = sample.decode().splitlines()
    word = st.one_of(st.integers(-10**12, 10**12).map(str),
                     st.floats(allow_nan=True, allow_infinity=True).map(repr),
                     st.text("abcPINHOLE_.-", max_size=8))
    return st.tuples(st.integers(0, len(lines) - 1), st.lists(word, max_size=12)).map(
        lambda e: "\n".join(lines[:e[0]] + [" ".join(e[1])] + lines[e[0] + 1:]).encode())


def _json_values():
    scalars = st.one_of(st.none(), st.booleans(), st.integers(-10**15, 10**15),
                        st.floats(allow_nan=False), st.text(max_size=12))
    return st.recursive(scalars, lambda inner: st.one_of(
        st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=10), inner, max_size=4)),
        max_leaves=12)


def test_capture_json_reads_or_raises_one_clear_error(tmp_path_factory):
    root = make_tiny_capture(tmp_path_factory.mktemp("capture") / "cap", views=2, frames=2,
                             size=(16, 12), colmap=True)
    doc_path = root / "capture.json"
    sample = doc_path.read_bytes()
    doc = json.loads(sample)
    load_capture(root)
    keys = sorted(doc)

    def replaced(args):
        key, value = args
        d = dict(doc)
        d[key] = value
        return json.dumps(d).encode()

    def in_view(args):
        key, value = args
        d = json.loads(sample)
        d["views"][0][key] = value
        return json.dumps(d).encode()

    view_keys = sorted(doc["views"][0]) + ["camera"]
    docs = st.one_of(_mutations(sample),
                     st.tuples(st.sampled_from(keys), _json_values()).map(replaced),
                     st.tuples(st.sampled_from(view_keys), _json_values()).map(in_view),
                     _json_values().map(lambda v: json.dumps(v).encode()))

    @EXAMPLES
    @given(data=docs)
    def check(data):
        doc_path.write_bytes(data)
        with bounded("capture.json"):
            try:
                load_capture(root)
            except ValueError as exc:     # CaptureError: every problem, each with file and fix
                assert str(exc).strip()

    check()
