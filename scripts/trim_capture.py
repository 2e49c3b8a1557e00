"""A capture's first frames as a capture of their own (links to the images), for one-frame runs.

    python scripts/trim_capture.py CAPTURE OUT --frames 1

Writes ``OUT/capture.json`` with ``frames`` set, the head motion and GT strands cut to those
frames, and symbolic links to those frames' images, head mesh, scalp and painted masks (painted masks of
frames outside the cut are dropped). ``dynhair run OUT -o RUN --stages ribbons`` then runs §3
on those frames only.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

import numpy as np


def trim(src: Path, out: Path, frames: int) -> Path:
    doc = json.loads((src / "capture.json").read_text())
    if not 1 <= frames <= int(doc["frames"]):
        raise SystemExit(f"{src}: --frames must be in [1, {doc['frames']}], got {frames}")
    out.mkdir(parents=True, exist_ok=True)
    for v in doc["views"]:
        if "frames" not in v:
            raise SystemExit(f"{src}: view {v['name']} is a video; only image sequences trim")
        for f in range(frames):
            rel = Path(v["frames"] % f)
            (out / rel.parent).mkdir(parents=True, exist_ok=True)
            if not (out / rel).exists():
                os.symlink((src / rel).resolve(), out / rel)
    for name in ("masks", doc["head"]["mesh"], doc["head"].get("scalp_vertices", "")):
        if name and (src / name).exists() and not (out / name).exists():
            os.symlink((src / name).resolve(), out / name)
    doc["frames"] = frames
    if "masks" in doc:
        doc["masks"] = {v: {f: p for f, p in m.items() if int(f) < frames}
                        for v, m in doc["masks"].items()}
        doc["masks"] = {v: m for v, m in doc["masks"].items() if m}
    if doc.get("head_motion"):
        motion = json.loads((src / doc["head_motion"]).read_text())
        motion["frames"] = motion["frames"][:frames]
        (out / doc["head_motion"]).write_text(json.dumps(motion))
    if doc.get("ground_truth"):
        with np.load(src / doc["ground_truth"]) as z:
            arrays = {k: (z[k][:frames] if z[k].ndim and len(z[k]) == len(z["strands"]) else z[k])
                      for k in z.files}
        (out / doc["ground_truth"]).parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(out / doc["ground_truth"], **arrays)
    (out / "capture.json").write_text(json.dumps(doc, indent=1))
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("capture", type=Path)
    ap.add_argument("out", type=Path)
    ap.add_argument("--frames", type=int, default=1)
    a = ap.parse_args()
    print(trim(a.capture, a.out, a.frames))


if __name__ == "__main__":
    main()
