"""Pipeline stages of §3's preprocessing: chessboard corners, head tracking, hair masks,
scalp roots, and the readers of what they write.

Thin wrappers: each reads its inputs from the capture or upstream folders, calls the array
functions of :mod:`dynhair.preprocess.head_tracking`, :mod:`dynhair.preprocess.background`,
:mod:`dynhair.preprocess.scalp`, and writes plain files a user can open without dynhair.

Outputs under ``RUN/``::

    chessboard/<view>_f<frame>/corners.npy     (M, 2) float32 px, NaN when not found
    head_tracking/capture/head_track.npz       R (T,3,3), t (T,3) head→world, rms_px, num_views, ok
    hair_classifier/capture/classifier.npz     the trained GMM pair as arrays (no pickle)
    hair_classifier/capture/trained_on.json    [[view, frame], ...] painted masks it learnt from
    hair_masks/<view>_f<frame>/mask.png        8-bit hair mask (255 = hair)
    scalp_roots/capture/roots.npz              roots (N,3), normals (N,3) head coords, face_index (N,)

Readers: :func:`read_corners`, :func:`read_head_track` (→ :class:`HeadTrack`),
:func:`read_classifier`, :func:`read_trained_on`, :func:`read_mask`, :func:`read_roots`
(→ :class:`ScalpRoots`), and :class:`PreprocessRun`, all of them over one run folder (what
:func:`dynhair.evaluate.preprocess.evaluate_preprocessing` takes).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dynhair.pipeline.stage import Item, Stage

__all__ = ["CHESSBOARD", "HAIR_CLASSIFIER", "HAIR_MASKS", "HEAD_TRACKING", "SCALP_ROOTS",
           "ChessboardConfig", "HairClassifierConfig", "HairMaskConfig", "HeadTrack",
           "HeadTrackingConfig", "PreprocessRun", "ScalpRoots", "ScalpRootsConfig",
           "has_head_track", "preprocess_stages", "read_classifier", "read_corners", "read_head_track",
           "read_mask", "read_roots", "read_trained_on"]

# the stages' names (their folders under RUN/)
CHESSBOARD, HEAD_TRACKING, HAIR_CLASSIFIER = "chessboard", "head_tracking", "hair_classifier"
HAIR_MASKS, SCALP_ROOTS = "hair_masks", "scalp_roots"


@dataclass(frozen=True)
class ChessboardConfig:
    """``scales``: image upsampling factors tried by the detector (small boards need ×2)."""

    scales: tuple = (1.0,)


@dataclass(frozen=True)
class HeadTrackingConfig:
    """``source``: ``"auto"`` uses the chessboard when the capture has one, else the given
    ``head_motion.json``; ``"chessboard"`` or ``"given"`` force one. ``smooth_sigma``: Gaussian
    temporal smoothing of the tracked pose, frames. 1 frame by default: each frame's pose is
    measured on its own, and that noise is what §5's roots (held on the tracked head) inherit
    — a point 10 cm from the head's centre has a second temporal difference of 0.68–0.82 mm
    per frame unsmoothed against 0.07–0.23 mm at σ = 1 (GT 0.01–0.12: synthetic standard 60
    and 6 frames, blender_dev), for the same median pose error (0.12° / 0.31 mm → 0.11° /
    0.26 mm on the 60-frame standard capture, 0.43° → 0.46° on blender_dev); σ = 2 starts to
    cost rotation accuracy (0.19°, 0.55°)."""

    source: str = "auto"
    min_corner_views: int = 2
    smooth_sigma: float = 1.0


@dataclass(frozen=True)
class HairClassifierConfig:
    """``holdout_views``: painted masks of these views are not used for training (so they
    can score the classifier, see :func:`dynhair.evaluate.preprocess.evaluate_hair_masks`)."""

    n_components: int = 5
    texture: bool = True
    seed: int = 0
    holdout_views: tuple = ()


@dataclass(frozen=True)
class HairMaskConfig:
    threshold: float = 0.5
    cleanup: bool = True


@dataclass(frozen=True)
class ScalpRootsConfig:
    """The paper's 30k–50k roots, uniform over the scalp."""

    num_roots: int = 30000
    seed: int = 0


def detect_corners(item: Item, config: ChessboardConfig, ctx, out: Path) -> None:
    from dynhair.preprocess.head_tracking import detect_chessboard

    cap = ctx.capture()
    board = cap.chessboard
    m = int(np.prod(board["inner_corners"])) if board else 0
    corners = np.full((m, 2), np.nan, np.float32)
    if board:
        found = detect_chessboard(cap.view(item.view).source.read(item.frame),
                                  tuple(board["inner_corners"]), scales=tuple(config.scales))
        if found is not None and len(found) == m:
            corners = found.astype(np.float32)
    np.save(out / "corners.npy", corners)


def track_head_stage(item: Item, config: HeadTrackingConfig, ctx, out: Path) -> None:
    from dynhair.preprocess.head_tracking import check_head_inputs, track_head_images

    cap = ctx.capture()
    source = check_head_inputs(cap.chessboard, cap.head_motion)  # raises if neither
    if config.source == "given" or (config.source == "auto" and cap.chessboard is None):
        if cap.head_motion is None:
            raise ValueError(f"{cap.root / 'capture.json'}: head_tracking source='given' but "
                             "the capture has no head_motion; use source='chessboard'")
        R, t = cap.head_motion.R, cap.head_motion.t
        T = len(R)
        np.savez(out / "head_track.npz", R=R, t=t, rms_px=np.full(T, np.nan),
                 num_views=np.zeros(T, int), ok=np.ones(T, bool), source="given")
        return
    if cap.chessboard is None:
        raise ValueError(f"{cap.root / 'capture.json'}: head_tracking source='chessboard' but "
                         f"the capture has no chessboard (found: {source})")
    views = cap.view_names
    detections = [np.stack([np.load(ctx.input(CHESSBOARD, Item(view=v, frame=f)) / "corners.npy")
                            for f in range(cap.num_frames)]) for v in views]

    class _Frames:  # lazy: only the frames the model fit asks for are decoded
        def __len__(self):
            return cap.num_frames

        def __getitem__(self, f):
            return [cap.view(v).source.read(f) for v in views]

    board = cap.chessboard
    track = track_head_images(_Frames(), [cap.view(v).camera for v in views],
                              np.asarray(board["corners_head"], np.float64),
                              tuple(board["inner_corners"]), detections=detections,
                              min_corner_views=config.min_corner_views,
                              smooth_sigma=config.smooth_sigma)
    np.savez(out / "head_track.npz", R=track.R, t=track.t, rms_px=track.rms_px,
             num_views=track.num_views, ok=track.ok, source="chessboard")


def train_classifier_stage(item: Item, config: HairClassifierConfig, ctx, out: Path) -> None:
    from dynhair.preprocess.background import (
        check_painted_masks,
        save_classifier,
        train_hair_classifier,
    )

    cap = ctx.capture()
    masks = {v: m for v, m in cap.masks.items() if v not in config.holdout_views}
    painted = check_painted_masks(masks)
    images = [cap.view(v).source.read(f) for v, f, _ in painted]
    masks = [cap.load_mask(v, f) for v, f, _ in painted]
    clf = train_hair_classifier(images, masks, n_components=config.n_components,
                                seed=config.seed, texture=config.texture)
    save_classifier(clf, out / "classifier.npz")
    (out / "trained_on.json").write_text(json.dumps([[v, f] for v, f, _ in painted]))


def segment_stage(item: Item, config: HairMaskConfig, ctx, out: Path) -> None:
    import cv2

    from dynhair.preprocess.background import load_classifier, segment_hair

    clf = load_classifier(ctx.input(HAIR_CLASSIFIER) / "classifier.npz")
    image = ctx.capture().view(item.view).source.read(item.frame)
    mask = segment_hair(image, clf, threshold=config.threshold, cleanup=config.cleanup)
    cv2.imwrite(str(out / "mask.png"), mask.astype(np.uint8) * 255)


def scalp_roots_stage(item: Item, config: ScalpRootsConfig, ctx, out: Path) -> None:
    from dynhair.preprocess.scalp import sample_scalp_roots

    head = ctx.capture().head
    roots, normals, face = sample_scalp_roots(head.vertices, head.faces, head.scalp_vertices,
                                              config.num_roots, seed=config.seed)
    np.savez(out / "roots.npz", roots=roots, normals=normals, face_index=face)


def preprocess_stages(hair_classifier: HairClassifierConfig = HairClassifierConfig()) -> list[Stage]:
    """The §3 preprocessing stages (default configs unless given)."""
    return [
        # the head pose is fitted and smoothed over the whole sequence whatever --frames
        # says, so the frame items that read it are shared between frame ranges
        Stage(CHESSBOARD, detect_corners, ChessboardConfig(), outputs=("corners.npy",),
              granularity="view_frame", whole_capture=True),
        Stage(HEAD_TRACKING, track_head_stage, HeadTrackingConfig(), inputs=(CHESSBOARD,),
              outputs=("head_track.npz",), granularity="capture", whole_capture=True),
        Stage(HAIR_CLASSIFIER, train_classifier_stage, hair_classifier,
              outputs=("classifier.npz",), granularity="capture", whole_capture=True,
              version=2),
        Stage(HAIR_MASKS, segment_stage, HairMaskConfig(), inputs=(HAIR_CLASSIFIER,),
              outputs=("mask.png",), granularity="view_frame"),
        Stage(SCALP_ROOTS, scalp_roots_stage, ScalpRootsConfig(), outputs=("roots.npz",),
              granularity="capture", whole_capture=True),
    ]


# ----------------------------------------------------------------------------- readers
@dataclass(frozen=True)
class HeadTrack:
    """The ``head_tracking`` stage's result.

    Attributes
    ----------
    R : (T, 3, 3) float64 head → world rotations.
    t : (T, 3) float64 head → world translations, metres.
    rms_px : (T,) float64 reprojection error of the board, pixels (NaN: not measured).
    num_views : (T,) int views whose corners were used.
    ok : (T,) bool frames measured (the others interpolated).
    source : ``"chessboard"`` or ``"given"``.
    """

    R: np.ndarray
    t: np.ndarray
    rms_px: np.ndarray
    num_views: np.ndarray
    ok: np.ndarray
    source: str


@dataclass(frozen=True)
class ScalpRoots:
    """The ``scalp_roots`` stage's result: ``roots (N, 3)``, ``normals (N, 3)`` in head
    coordinates (metres), ``face_index (N,)`` of the head mesh."""

    roots: np.ndarray
    normals: np.ndarray
    face_index: np.ndarray


def _item_file(run, stage: str, item: Item, name: str) -> Path:
    path = Path(run) / stage / item.name / name
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no output of stage {stage!r} here; run "
                                f"`dynhair run CAPTURE -o {run}` first")
    return path


def read_corners(run, view: str, frame: int) -> np.ndarray:
    """Chessboard corners of ``view`` at ``frame``: (M, 2) float32 pixels, NaN if not found."""
    return np.load(_item_file(run, CHESSBOARD, Item(view=view, frame=int(frame)), "corners.npy"))


def load_head_track(folder) -> HeadTrack:
    """The ``head_tracking`` result in its item folder (what ``ctx.input("head_tracking")``
    gives a downstream stage)."""
    with np.load(Path(folder) / "head_track.npz") as z:
        return HeadTrack(z["R"], z["t"], z["rms_px"], z["num_views"], z["ok"], str(z["source"]))


def read_head_track(run) -> HeadTrack:
    """The tracked head motion of the run (:class:`HeadTrack`)."""
    return load_head_track(_item_file(run, HEAD_TRACKING, Item(), "head_track.npz").parent)


def has_head_track(run) -> bool:
    """Whether the ``head_tracking`` stage has written its result in ``run``."""
    return (Path(run) / HEAD_TRACKING / Item().name / "head_track.npz").is_file()


def read_classifier(run):
    """The trained hair/background classifier (:class:`~dynhair.preprocess.background.HairClassifier`,
    read from plain arrays: no pickles, so an untrusted run folder is safe to read)."""
    from dynhair.preprocess.background import load_classifier

    return load_classifier(_item_file(run, HAIR_CLASSIFIER, Item(), "classifier.npz"))


def read_trained_on(run) -> list[tuple[str, int]]:
    """The (view, frame) painted masks the hair classifier was trained on."""
    doc = json.loads(_item_file(run, HAIR_CLASSIFIER, Item(), "trained_on.json").read_text())
    return [(str(v), int(f)) for v, f in doc]


def load_mask(folder) -> np.ndarray:
    """The hair mask in a ``hair_masks`` item folder: (H, W) bool."""
    import cv2

    path = Path(folder) / "mask.png"
    img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise OSError(f"{path}: not a readable mask image; rerun the hair_masks stage "
                      "(`dynhair run CAPTURE -o RUN --stages hair_masks --force`)")
    return img > 127


def read_mask(run, view: str, frame: int) -> np.ndarray:
    """The predicted hair mask of ``view`` at ``frame``: (H, W) bool."""
    return load_mask(_item_file(run, HAIR_MASKS, Item(view=view, frame=int(frame)),
                                "mask.png").parent)


def load_roots(folder) -> ScalpRoots:
    """The ``scalp_roots`` result in its item folder (:class:`ScalpRoots`)."""
    with np.load(Path(folder) / "roots.npz") as z:
        return ScalpRoots(z["roots"], z["normals"], z["face_index"])


def read_roots(run) -> ScalpRoots:
    """The sampled scalp roots of the run (:class:`ScalpRoots`)."""
    return load_roots(_item_file(run, SCALP_ROOTS, Item(), "roots.npz").parent)


class PreprocessRun:
    """The preprocessing outputs of one run folder, read on demand (the
    :class:`dynhair.evaluate.preprocess.PreprocessOutputs` the scores take)."""

    def __init__(self, run):
        self.run = Path(run)

    def head_track(self) -> HeadTrack:
        return read_head_track(self.run)

    def corners(self, view: str, frame: int) -> np.ndarray:
        return read_corners(self.run, view, frame)

    def mask(self, view: str, frame: int) -> np.ndarray:
        return read_mask(self.run, view, frame)

    def trained_on(self) -> list[tuple[str, int]]:
        return read_trained_on(self.run)
