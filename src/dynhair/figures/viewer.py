"""An interactive 3D strand viewer: one self-contained HTML page (three.js inlined, no server,
no CDN) that shows the strands of every frame with a frame slider, play/pause and the fps,
colours by strand id or root → tip, and toggles for the head mesh, the cameras as frusta, the
frame's §3 ribbons and the GT strands.

The page is :func:`viewer_html` of a :class:`ViewerScene`; the scene holds plain arrays (what
:func:`polyline_frames` subsamples from strand frames to keep the page under
:data:`MAX_PAGE_BYTES`). :func:`strand_file_scene` reads any strand file the project writes
(``strands.zarr``, ``.npz``, ``.usd[a|c]``, a ``.hair`` / ``.data`` / ``.ply`` sequence, a
capture's ground truth); a run folder's scene, with the head, cameras and ribbons, is built by
:func:`dynhair.stages.viewer.run_viewer_scene`.

three.js is the npm package ``three`` at :data:`THREE_VERSION`, vendored in
``dynhair/data/three/`` (``three.module.min.js``, ``OrbitControls.js`` and three's MIT
``LICENSE``; ``scripts/fetch_three.sh`` re-fetches them). Chromium refuses module imports
across ``file://`` origins, so both are inlined into one module script: three's single
``export{…}`` clause becomes an object ``THREE``, and OrbitControls reads its names from it.

The page reads options from its URL's ``#`` part (``#frame=5&head=0&color=tip``; also
``slide=K``, which moves the slider to K after the first frame is drawn, as a user would), and
records console errors and uncaught exceptions in ``<pre id="viewer-errors">`` and
``document.title`` (``dynhair viewer: ready frame 5, 0 errors``), which
:mod:`dynhair.figures.browser` reads back in a headless browser.

Examples
--------
>>> import numpy as np
>>> from dynhair.strands import StrandSet
>>> frames = [StrandSet.from_dense(np.zeros((4, 5, 3), np.float32) + t) for t in range(3)]
>>> pf = polyline_frames(frames, max_bytes=10_000)
>>> pf.curves_per_frame.tolist(), int(pf.counts.sum()), pf.ids.tolist()[:4]
([4, 4, 4], 60, [0, 1, 2, 3])
>>> page = viewer_html(ViewerScene(strands=pf, fps=30.0, title="t"))
>>> "dynhair viewer" in page and len(page) < MAX_PAGE_BYTES
True
"""

from __future__ import annotations

import base64
import html
import json
import re
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np

from ..strands import StrandSet

__all__ = ["MAX_PAGE_BYTES", "THREE_VERSION", "PolylineFrames", "ViewerScene", "camera_frusta",
           "layer_budget", "polyline_frames", "read_strand_frames", "strand_file_scene",
           "three_module_source", "viewer_html", "write_viewer"]

#: the npm package ``three`` vendored in ``dynhair/data/three`` (scripts/fetch_three.sh)
THREE_VERSION = "0.170.0"
#: the page stays under this size (bytes); the strands are subsampled to fit
MAX_PAGE_BYTES = 20_000_000
_THREE_BYTES = 760_000          # three.module.min.js + OrbitControls + the page's own code
# raw array bytes of the layers (base64 adds a third): strands, GT strands, ribbons
_LAYER_SHARE = {"strands": 0.55, "gt": 0.25, "ribbons": 0.20}


@dataclass(frozen=True)
class PolylineFrames:
    """Polylines of T frames, concatenated: what the page draws as one line layer.

    positions : (P, 3) float32, world metres, every frame's curves one after another.
    counts : (C,) int64, points of each curve (0 for a strand missing in that frame).
    curves_per_frame : (T,) int64, curves of each frame (they sum to C).
    ids : (C,) int64, each curve's strand id in its source (the same hair has the same id in
        every frame of a dynamic-strands source; the page colours by it).
    total_curves : curves per frame in the source before subsampling (the largest frame).
    point_step : every ``point_step``-th point of a curve was kept (and its last one).
    """

    positions: np.ndarray
    counts: np.ndarray
    curves_per_frame: np.ndarray
    ids: np.ndarray
    total_curves: int
    point_step: int = 1

    @property
    def num_frames(self) -> int:
        return len(self.curves_per_frame)

    @property
    def nbytes(self) -> int:
        """Bytes the page stores for it (float32 points, uint32 counts and ids)."""
        return self.positions.size * 4 + self.counts.size * 8


@dataclass
class ViewerScene:
    """What one viewer page shows; everything but ``strands`` optional.

    strands : the reconstructed (or any) strands, one set per frame.
    gt : GT strands (the capture's ground truth), same frames.
    ribbons : each frame's §3 ribbons (frames without any have no curves).
    head_vertices (V, 3) float32, head_faces (F, 3) int : the head mesh in head coordinates;
    head_R (T, 3, 3), head_t (T, 3) : head → world per frame (identity when None).
    cameras : [(name, (8, 2, 3) float32 segments of the frustum in world metres)].
    fps : frames per second of playback; title : page title; up : world up axis "Z" or "Y".
    notes : lines shown under the viewer (what was subsampled, where the data came from).
    """

    strands: PolylineFrames
    fps: float = 30.0
    title: str = "strands"
    gt: PolylineFrames | None = None
    ribbons: PolylineFrames | None = None
    head_vertices: np.ndarray | None = None
    head_faces: np.ndarray | None = None
    head_R: np.ndarray | None = None
    head_t: np.ndarray | None = None
    cameras: list = field(default_factory=list)
    up: str = "Z"
    notes: list = field(default_factory=list)


def layer_budget(layer: str, present: set[str]) -> int:
    """Raw bytes layer ``layer`` may take, sharing the page with the ``present`` layers."""
    raw = (MAX_PAGE_BYTES - _THREE_BYTES) * 3 // 4 - 1_000_000   # head mesh, frusta, JSON
    share = _LAYER_SHARE[layer] / sum(_LAYER_SHARE[k] for k in present | {layer})
    return int(raw * share)


def polyline_frames(frames, max_bytes: int, min_curves: int = 300, seed: int = 0,
                    same_curves: bool | None = None) -> PolylineFrames:
    """Subsample strand frames to at most ``max_bytes`` (as :attr:`PolylineFrames.nbytes`).

    Parameters
    ----------
    frames : list of StrandSet (or ``(points (P, 3), offsets (C+1,))`` pairs), one per frame.
    max_bytes : the budget.
    min_curves : keep at least this many curves per frame (where there are) and thin the
        points along each curve instead when the budget is tight.
    seed : the random subset of curves (the same ids in every frame).
    same_curves : the frames hold the same curves (curve i is one hair in every frame), so
        the subset is one set of ids; default: whether every frame has as many curves.

    Non-finite points end a curve (what comes after is dropped).
    """
    sets = [f if isinstance(f, StrandSet) else StrandSet(*f) for f in frames]
    if not sets:
        raise ValueError("no frames to show")
    ncurves = np.array([len(s.offsets) - 1 for s in sets], np.int64)
    npoints = np.array([len(s.points) for s in sets], np.int64)
    if same_curves is None:
        same_curves = bool((ncurves == ncurves[0]).all())
    total_bytes = int(npoints.sum()) * 12 + int(ncurves.sum()) * 8
    frac = min(1.0, max_bytes / max(total_bytes, 1))
    mean_curves = max(1.0, float(ncurves.mean()))
    keep_frac = max(frac, min(1.0, min_curves / mean_curves))
    point_step = max(1, int(np.ceil(keep_frac / frac))) if frac < 1 else 1
    rng = np.random.default_rng(seed)
    common = None
    if same_curves and keep_frac < 1:
        n = int(ncurves.max())
        common = np.sort(rng.choice(n, max(1, int(n * keep_frac)), replace=False))
    pos, counts, per_frame, ids = [], [], [], []
    for s, nc in zip(sets, ncurves):
        if common is not None:
            sel = common[common < nc]
        elif keep_frac < 1 and nc:
            sel = np.sort(rng.choice(nc, max(1, int(nc * keep_frac)), replace=False))
        else:
            sel = np.arange(nc)
        p, c = _select_points(s, sel, point_step)
        pos.append(p), counts.append(c), per_frame.append(len(sel)), ids.append(sel)
    return PolylineFrames(np.concatenate(pos).astype(np.float32), np.concatenate(counts),
                          np.asarray(per_frame, np.int64), np.concatenate(ids).astype(np.int64),
                          int(ncurves.max()), point_step)


def _select_points(s: StrandSet, sel: np.ndarray, step: int) -> tuple[np.ndarray, np.ndarray]:
    """Points of the curves ``sel`` of ``s``, every ``step``-th one and each curve's last,
    each curve cut at its first non-finite point: ``(points (P', 3), counts (len(sel),))``."""
    start, stop = s.offsets[sel], s.offsets[sel + 1]
    lengths = stop - start
    if lengths.sum() == 0:
        return np.zeros((0, 3), np.float32), np.zeros(len(sel), np.int64)
    curve = np.repeat(np.arange(len(sel)), lengths)
    local = np.arange(lengths.sum()) - np.repeat(np.cumsum(lengths) - lengths, lengths)
    idx = np.repeat(start, lengths) + local
    pts = s.points[idx]
    bad = ~np.isfinite(pts).all(1)
    # a curve ends at its first bad point
    first_bad = np.full(len(sel), np.iinfo(np.int64).max)
    np.minimum.at(first_bad, curve[bad], local[bad])
    keep = (local < first_bad[curve]) & (
        (local % step == 0) | (local == np.minimum(lengths, first_bad)[curve] - 1))
    counts = np.bincount(curve[keep], minlength=len(sel)).astype(np.int64)
    counts[counts < 2] = 0
    keep &= counts[curve] > 0
    return pts[keep], counts


def camera_frusta(cameras, depth: float) -> list:
    """Each camera's frustum as line segments: ``[(8, 2, 3) float32]`` world metres (4 edges
    from the centre to the image corners at ``depth`` metres, and the image rectangle).

    cameras : objects with ``K (3, 3)``, ``R (3, 3)``, ``t (3,)``, ``width``, ``height``
    (world → camera ``x = R X + t``, OpenCV convention)."""
    out = []
    for cam in cameras:
        K, R, t = (np.asarray(a, np.float64) for a in (cam.K, cam.R, cam.t))
        w, h = cam.width, cam.height
        uv1 = np.array([[-0.5, -0.5, 1], [w - 0.5, -0.5, 1], [w - 0.5, h - 0.5, 1],
                        [-0.5, h - 0.5, 1]])
        rays = uv1 @ np.linalg.inv(K).T
        corners = (rays * depth - t) @ R          # R.T @ (x_cam - t)
        centre = -R.T @ t
        seg = [(centre, c) for c in corners] + [(corners[i], corners[(i + 1) % 4])
                                                for i in range(4)]
        out.append(np.asarray(seg, np.float32))
    return out


# ----------------------------------------------------------------------------- strand files
def _read_sequence(paths: list[Path]) -> tuple[list[StrandSet], str]:
    from ..export.cyhair import read_cyhair
    from ..export.ply import read_ply_strands
    from ..export.usc import read_usc_data

    readers = {".hair": lambda p: read_cyhair(p)[0], ".data": read_usc_data,
               ".ply": read_ply_strands}
    suffix = paths[0].suffix.lower()
    return [readers[suffix](p) for p in paths], suffix


def _sequence_files(src: Path) -> list[Path]:
    """The per-frame files a ``.hair`` / ``.data`` / ``.ply`` source names: the file itself,
    a ``%04d`` pattern, or every such file in a folder (sorted by name)."""
    exts = (".hair", ".data", ".ply")
    if "%" in src.name:
        files, t = [], 0
        while (f := src.parent / (src.name % t)).is_file():
            files.append(f)
            t += 1
        return files
    if src.is_dir():
        return sorted(p for p in src.iterdir() if p.suffix.lower() in exts and p.is_file())
    return [src] if src.suffix.lower() in exts else []


def read_strand_frames(src, fps: float | None = None) -> tuple[list[StrandSet], dict]:
    """The strand frames of one source: a dynamic-strands store or ``.npz``, a capture folder
    or its ``gt/strands.npz`` (ground truth), ``.usd``/``.usda``/``.usdc`` BasisCurves, or a
    ``.hair``, ``.data`` or ``.ply`` sequence (one file, a folder of them, or a ``%04d``
    pattern).

    Returns ``(frames, info)``: one StrandSet per frame, and ``fps`` (``fps`` if given, else
    the source's own, 30 where it has none), ``up`` (``"Z"`` or ``"Y"``), ``kind`` and
    ``notes`` (list of str). Raises FileNotFoundError / ValueError naming the file and what
    to give instead.
    """
    from ..export.sources import open_strands

    src = Path(src)
    suffix = src.suffix.lower()
    notes = []
    if suffix in (".usd", ".usda", ".usdc"):
        from ..export.usd import read_usd_curves

        if not src.is_file():
            raise FileNotFoundError(f"{src}: no such file")
        frames, info = read_usd_curves(src)
        rate = fps or float(info.get("fps") or 30.0)
        up = str(info.get("up_axis") or "Z").upper()
        kind = f"USD BasisCurves {info.get('prim_path')}"
    elif (files := _sequence_files(src)) and not (src / "capture.json").is_file():
        frames, ext = _read_sequence(files)
        rate, up, kind = fps or 30.0, "Z", f"{len(files)} {ext} file(s)"
        if fps is None:
            notes.append(f"{ext} files store no frame rate: playing at 30 fps")
    elif "%" in src.name or (src.is_dir() and not (src / "capture.json").is_file()
                             and suffix != ".zarr" and not (src / "zarr.json").is_file()):
        raise FileNotFoundError(f"{src}: no .hair, .data or .ply files there, and not a strands "
                                "store; give a run folder, a .zarr, .npz, .usdc or .hair sequence")
    else:
        ds, kind = open_strands(src, fps=fps)
        frames = [ds.frame(t) for t in range(ds.num_frames)]
        rate, up = float(ds.fps), "Z"
    return frames, {"fps": rate, "up": up, "kind": kind, "notes": [f"{kind} from {src}", *notes]}


def strand_file_scene(src, fps: float | None = None) -> ViewerScene:
    """A viewer scene of the strands of one source (:func:`read_strand_frames`), alone."""
    frames, info = read_strand_frames(src, fps)
    return ViewerScene(strands=polyline_frames(frames, layer_budget("strands", {"strands"})),
                       fps=info["fps"], title=Path(src).name, up=info["up"],
                       notes=info["notes"])


# ----------------------------------------------------------------------------- the page
def _data_dir():
    return resources.files("dynhair") / "data"


def three_module_source() -> str:
    """three.js (:data:`THREE_VERSION`) and its OrbitControls as one module body that defines
    ``THREE`` (every export of three) and ``OrbitControls``, to inline in a page."""
    folder = _data_dir() / "three"
    three = (folder / "three.module.min.js").read_text(encoding="utf-8")
    orbit = (folder / "OrbitControls.js").read_text(encoding="utf-8")
    m = list(re.finditer(r"export\s*\{([^}]*)\}\s*;?", three))
    if len(m) != 1:
        raise ValueError(f"{folder}/three.module.min.js: expected one export clause, found "
                         f"{len(m)}; re-fetch it with scripts/fetch_three.sh")
    pairs = []
    for item in m[0].group(1).split(","):
        parts = item.split(" as ")
        local, name = parts[0].strip(), parts[-1].strip()
        pairs.append(f"{name}:{local}")
    three_body = three[:m[0].start()] + three[m[0].end():]
    imp = re.match(r"\s*import\s*\{([^}]*)\}\s*from\s*['\"]three['\"]\s*;", orbit)
    if imp is None or "export { OrbitControls };" not in orbit:
        raise ValueError(f"{folder}/OrbitControls.js: not the expected module (import from "
                         "'three', export { OrbitControls }); re-fetch with scripts/fetch_three.sh")
    names = ", ".join(n.strip() for n in imp.group(1).split(",") if n.strip())
    orbit_body = orbit[imp.end():].replace("export { OrbitControls };", "")
    return ("const THREE = (() => {\n" + three_body + "\nreturn {" + ",".join(pairs) + "};\n})();\n"
            "const OrbitControls = (() => {\nconst { " + names + " } = THREE;\n" + orbit_body
            + "\nreturn OrbitControls;\n})();\n")


def _b64(a, dtype) -> str:
    return base64.b64encode(np.ascontiguousarray(a, dtype).tobytes()).decode("ascii")


def _layer(pf: PolylineFrames | None) -> dict | None:
    if pf is None:
        return None
    return {"pos": _b64(pf.positions, "<f4"), "counts": _b64(pf.counts, "<u4"),
            "ids": _b64(pf.ids, "<u4"), "perFrame": pf.curves_per_frame.tolist(),
            "total": pf.total_curves, "step": pf.point_step}


def _scene_json(scene: ViewerScene) -> dict:
    T = scene.strands.num_frames
    head = None
    if scene.head_vertices is not None and scene.head_faces is not None:
        R = np.broadcast_to(np.eye(3), (T, 3, 3)) if scene.head_R is None else scene.head_R
        t = np.zeros((T, 3)) if scene.head_t is None else scene.head_t
        head = {"vertices": _b64(scene.head_vertices, "<f4"), "faces": _b64(scene.head_faces, "<u4"),
                "R": np.round(np.asarray(R, np.float64).reshape(len(R), 9), 6).tolist(),
                "t": np.round(np.asarray(t, np.float64).reshape(len(t), 3), 6).tolist()}
    return {"title": scene.title, "fps": float(scene.fps), "frames": T, "up": scene.up,
            "strands": _layer(scene.strands), "gt": _layer(scene.gt),
            "ribbons": _layer(scene.ribbons), "head": head,
            "cameras": [{"name": n, "seg": _b64(s, "<f4")} for n, s in scene.cameras],
            "notes": list(scene.notes)}


def _layer_note(name: str, pf: PolylineFrames | None) -> str | None:
    if pf is None:
        return None
    shown = int(pf.curves_per_frame.max()) if pf.num_frames else 0
    step = f", every {pf.point_step}th point" if pf.point_step > 1 else ""
    return f"{name}: {shown} of {pf.total_curves} curves per frame{step}"


def viewer_html(scene: ViewerScene, embedded: bool = False) -> str:
    """The viewer page of ``scene``: one HTML file with three.js and the data inlined.

    embedded : laid out to sit in the report's ``<iframe>`` (no page margins)."""
    data = _scene_json(scene)
    kept = [n for n in (_layer_note("strands", scene.strands), _layer_note("GT", scene.gt),
                        _layer_note("ribbons", scene.ribbons)) if n]
    subsampled = any(pf is not None and (pf.point_step > 1 or pf.curves_per_frame.max(initial=0)
                                         < pf.total_curves)
                     for pf in (scene.strands, scene.gt, scene.ribbons))
    limit = f"{MAX_PAGE_BYTES // 1_000_000} MB"
    data["notes"] = data["notes"] + ["; ".join(kept) + (
        f" — subsampled so that the page stays under {limit}" if subsampled
        else f" — all of them (the page stays under {limit}; larger scenes are subsampled)")]
    payload = json.dumps(data, separators=(",", ":")).replace("</", "<\\/")
    template = (_data_dir() / "viewer.html").read_text(encoding="utf-8")
    page = (template.replace("@TITLE@", html.escape(f"dynhair viewer — {scene.title}"))
            .replace("@EMBEDDED@", "embedded" if embedded else "")
            .replace("@THREE_VERSION@", THREE_VERSION)
            .replace("/*@SCENE@*/", payload)
            .replace("/*@THREE@*/", three_module_source()))
    if len(page.encode()) > MAX_PAGE_BYTES:
        raise ValueError(f"viewer page of {len(page) / 1e6:.1f} MB exceeds "
                         f"{MAX_PAGE_BYTES / 1e6:.0f} MB (head mesh too large?)")
    return page


def write_viewer(scene: ViewerScene, path, embedded: bool = False) -> Path:
    """Write :func:`viewer_html` of ``scene`` to ``path`` (atomically) and return it."""
    path = Path(path)
    tmp = path.with_name(path.name + ".partial")
    tmp.write_text(viewer_html(scene, embedded), encoding="utf-8")
    tmp.replace(path)
    return path
