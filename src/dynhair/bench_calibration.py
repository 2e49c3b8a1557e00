"""The rig calibration section of BENCHMARKS.md (issue 31): ``dynhair calibrate`` on synthetic
board recordings with known cameras, with and without the joint bundle adjustment.

Each recording is ``dynhair synth --preset calibration`` (a ChArUco board through the rig);
the errors are :func:`dynhair.calibrate.compare.compare_cameras`'s, after one similarity of
the whole rig. CPU seconds are the process's own (detection threads included).
"""

from __future__ import annotations

import time
from pathlib import Path

#: recordings of the section: name → (synth overrides, what it is)
RECORDINGS = {
    "rig21": ({}, "the paper's 21-view rig, 640×480, 72 poses"),
    "demo6": ({"views": 6, "width": 320, "height": 240, "frames": 150},
              "the demo preset's 6 views, 320×240, 150 poses"),
}
QUICK = {"rig8": ({"views": 8, "frames": 40}, "8 of the rig's views, 640×480, 40 poses")}


def calibration_rows(recording: Path, bundle: bool = True) -> tuple[dict, float]:
    """(errors of :func:`compare_cameras` plus ``rms_px``, CPU seconds) of calibrating one
    synthetic recording whose ``capture.json`` holds the true cameras."""
    from .calibrate import calibrate_recording
    from .calibrate.compare import compare_cameras, read_cameras

    t0 = time.process_time()
    cal = calibrate_recording(recording, bundle=bundle, progress=False)
    cpu = time.process_time() - t0
    cmp = compare_cameras(cal.names, cal.cameras, *read_cameras(recording / "capture.json"))
    return {**cmp, "rms_px": float(cal.report["rms_px"])}, cpu


def calibration_section(work: Path, quick: bool = False) -> list[str]:
    """The ``## Rig calibration`` section: per recording, median / max of the focal, rotation
    and centre errors and the RMS, with the joint adjustment and OpenCV per camera."""
    from .synth import make_capture

    lines = ["## Rig calibration (`dynhair calibrate`, issue 31)", "",
             "Synthetic ChArUco recordings "
             "(`dynhair synth OUT --preset calibration [--views N --size WxH --frames T]`) "
             "calibrated by `dynhair calibrate OUT -o cameras.json --truth OUT/capture.json "
             "[--no-bundle]`; errors after one similarity of the whole rig, median / max. Bar: "
             "focal ≤ 0.5 %, rotation ≤ 0.3°, centre ≤ 3 mm (median ≤ 1 mm), RMS ≤ 0.3 px. "
             "The issue's independent reference (OpenCV detection + scipy bundle adjustment on "
             "a path-traced 21-view recording): focal 0.12 / 0.42 %, rotation ≤ 0.29°, centre "
             "1.06 / 3.3 mm, RMS 0.215 px.", "",
             "| recording | solve | focal % | rotation ° | centre mm | RMS px | CPU s |",
             "|---|---|---|---|---|---|---|"]
    for name, (overrides, what) in (QUICK if quick else RECORDINGS).items():
        rec = Path(work) / "calibration" / name
        if not (rec / "capture.json").exists():
            make_capture(rec, preset="calibration", seed=0, progress=False, **overrides)
        for bundle in (True, False):
            try:
                e, cpu = calibration_rows(rec, bundle)
            except Exception as exc:                 # say why, keep the rest of the section
                lines.append(f"| {what} | {'joint' if bundle else 'per camera'} | not run: "
                             f"{' '.join(str(exc).split())[:200]} | | | | |")
                continue
            lines.append(
                f"| {what} | {'joint adjustment' if bundle else 'OpenCV per camera'} | "
                f"{e['focal_pct']['median']:.3f} / {e['focal_pct']['max']:.3f} | "
                f"{e['rotation_deg']['median']:.3f} / {e['rotation_deg']['max']:.3f} | "
                f"{e['centre_mm']['median']:.2f} / {e['centre_mm']['max']:.2f} | "
                f"{e['rms_px']:.3f} | {cpu:.1f} |")
    return [*lines, ""]
