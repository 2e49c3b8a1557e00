"""Score a run's §3 oriented points and ribbons against the capture's GT, frame by frame.

    PYTHONPATH=src python scripts/score_run.py CAPTURE RUN [--out OUT.json]

Prints per frame precision / located recall (of the GT hair two views see) at 3 mm / 30° of the
``hair_points`` and the ``ribbons`` stages (:func:`dynhair.stages.ribbons.evaluate_run_ribbons`),
the ribbons' direction right and the linking ratio (ribbons located recall ÷ points located
recall), and the seconds per item each §3 stage recorded.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from dynhair.stages import read_item_count, read_item_seconds
from dynhair.stages.ribbons import evaluate_run_ribbons

KEYS = ("p@3mm", "located_r@3mm", "r@3mm", "signed_p@3mm", "direction_right")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("capture")
    ap.add_argument("run")
    ap.add_argument("--out", default=None)
    a = ap.parse_args()
    rows = evaluate_run_ribbons(a.capture, a.run)
    out = {"capture": a.capture, "run": a.run, "frames": []}
    for r in rows:
        fr = {"frame": r["frame"]}
        for kind in ("points", "ribbons"):
            if r.get(kind):
                fr[kind] = {k: round(float(r[kind][k]), 4) for k in KEYS if k in r[kind]}
        if fr.get("points") and fr.get("ribbons") and fr["points"]["located_r@3mm"] > 0:
            fr["linking_ratio"] = round(fr["ribbons"]["located_r@3mm"]
                                        / fr["points"]["located_r@3mm"], 3)
        out["frames"].append(fr)
    out["seconds_per_item"] = {
        s: round(read_item_seconds(a.run, s) / max(read_item_count(a.run, s), 1), 3)
        for s in ("hair_orientation", "hair_depth", "hair_points", "ribbons")}
    text = json.dumps(out, indent=1)
    if a.out:
        Path(a.out).write_text(text)
    print(text)


if __name__ == "__main__":
    main()
