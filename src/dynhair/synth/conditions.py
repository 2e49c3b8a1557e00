"""Synthetic captures that differ in one imaging condition, for the motion-path benchmark.

Same seed, same hair, same motion; only the condition changes, so that a difference in the
scores (:func:`dynhair.evaluate.motion_bench.motion_benchmark`) is the condition's.

Conditions (:data:`CONDITIONS`), each a set of :class:`dynhair.synth.SynthConfig` overrides:

* ``clean`` — no sensor noise, no motion blur (one sample per frame);
* ``noise`` — sensor noise σ = 0.03 of full scale;
* ``blur`` — motion blur: the shutter open 95 % of the frame interval, 5 sub-frame samples
  (100 % makes a frame's last sample coincide with the next frame's first, which the
  simulator rejects as non-increasing times);
* ``aliasing`` — the camera keeps every 4th simulated frame (``frame_step = 4``): hair
  moves several of its widths per frame;
* ``wind`` — ``clean`` imaging, but a still head in a 10 m/s gusty wind with hair–hair
  friction (the "coherent wind" of the §4.2 benchmark) instead of the head shake:
  neighbouring strands flutter differently, and the tips move a pixel or more per frame
  while the roots hardly move.
"""

from __future__ import annotations

import json
from pathlib import Path

from .capture import make_capture
from .presets import get_preset

__all__ = ["BASE_CONFIG", "CONDITIONS", "QUICK_CONFIG", "build_condition_captures"]

# straight_long: long hair that swings with the head shake (the wavy and curly styles of
# the current simulator are stiffer to integrate; any style can be passed as an override)
BASE_CONFIG = {"views": 4, "width": 320, "height": 240, "frames": 24, "strands": 3000,
               "hairstyle": "straight_long", "motion": "shake", "masks": 1}
QUICK_CONFIG = {**BASE_CONFIG, "views": 2, "width": 160, "height": 120, "frames": 8,
                "strands": 600}
_CLEAN = {"noise": 0.0, "shutter": 0.0, "blur_samples": 1}   # no noise, no motion blur
CONDITIONS: dict[str, dict] = {
    "clean": _CLEAN,
    "noise": {"noise": 0.03, "shutter": 0.0, "blur_samples": 1},
    "blur": {"noise": 0.0, "shutter": 0.95, "blur_samples": 5},
    "aliasing": {**_CLEAN, "frame_step": 4},
    "wind": {**_CLEAN, "motion": "still", "wind": 10.0, "hair_friction": 50.0},
}


def build_condition_captures(workdir, conditions=None, quick: bool = False, seed: int = 0,
                             preset: str = "demo", **overrides) -> dict[str, Path]:
    """Synthetic captures, one per condition, under ``workdir/<condition>``.

    A capture already there with the same config and seed is reused (``synth.json``).

    Parameters
    ----------
    workdir : folder for the captures.
    conditions : names of :data:`CONDITIONS` (default all).
    quick : tiny captures (2 views, 160×120, 8 frames, 600 strands) for smoke runs.
    seed : int, the same for every condition.
    preset : the :mod:`dynhair.synth.presets` preset the overrides apply to.
    **overrides : more SynthConfig fields for every condition (e.g. ``strands=5000``).

    Returns
    -------
    ``{condition: capture folder}``.
    """
    conditions = list(CONDITIONS) if conditions is None else list(conditions)
    unknown = sorted(set(conditions) - set(CONDITIONS))
    if unknown:
        raise ValueError(f"unknown condition(s) {unknown}; use {sorted(CONDITIONS)}")
    workdir = Path(workdir)
    out = {}
    for name in conditions:
        cfg = {**(QUICK_CONFIG if quick else BASE_CONFIG), **CONDITIONS[name], **overrides}
        want = get_preset(preset).with_overrides(**cfg).to_dict()
        root = workdir / name
        meta = root / "synth.json"
        if meta.exists():
            have = json.loads(meta.read_text())
            if have.get("config") == want and have.get("seed") == seed:
                out[name] = root
                continue
        out[name] = make_capture(root, preset=preset, seed=seed, progress=False,
                                 overwrite=True, **cfg)
    return out
