"""Per-frame §5.2 strands grown from GT ribbons, scored against GT (issue 17 item 9).

Usage: python scripts/spacetime_ceiling.py CAPTURE [--frames 0:6] [--roots scalp|gt]
       [--root-dirs geodesic|gt] [--ribbons gt|all] [--distance diffusion|euclidean]
       [--d-bound 0.01] [--num-roots N] [--json OUT]
Prints F1 at 3 mm / 30° (signed, recall over the hair two views see) per frame.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from dynhair.evaluate.strands import per_frame_ceiling
from dynhair.spacetime.frame import GrowParams


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("capture")
    ap.add_argument("--frames", default=None, help="a:b")
    ap.add_argument("--roots", default="scalp")
    ap.add_argument("--root-dirs", default="geodesic")
    ap.add_argument("--ribbons", default="gt")
    ap.add_argument("--distance", default="diffusion")
    ap.add_argument("--d-bound", type=float, default=0.010)
    ap.add_argument("--max-turn", type=float, default=90.0)
    ap.add_argument("--band", type=float, default=0.015)
    ap.add_argument("--num-roots", type=int, default=None)
    ap.add_argument("--max-points", type=int, default=100)
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    frames = None
    if a.frames:
        lo, hi = (int(x) for x in a.frames.split(":"))
        frames = range(lo, hi)
    params = GrowParams(distance_method=a.distance, d_bound_m=a.d_bound,
                        max_turn_deg=a.max_turn, band_m=a.band, max_points=a.max_points)
    t0 = time.perf_counter()
    r = per_frame_ceiling(a.capture, frames, roots=a.roots, root_dirs=a.root_dirs,
                          ribbons=a.ribbons, num_roots=a.num_roots, params=params)
    for f in r["frames"]:
        s = f["seconds"]
        print(f"frame {f['frame']:3d}  F1 seen 3mm signed {f['f1_seen_3mm']:.3f}  unsigned "
              f"{f['f1_seen_3mm_unsigned']:.3f}  all {f['f1_all_3mm']:.3f}  corrected "
              f"{f.get('f1_seen_3mm_corrected', float('nan')):.3f}  grown {f['grown']} "
              f"mean pts {f['mean_valid']:.1f}  ribbon pts {f['ribbon_points']}  s: "
              + " ".join(f"{k} {v:.2f}" for k, v in s.items()))
    f1 = [f["f1_seen_3mm"] for f in r["frames"]]
    print(f"mean F1 seen 3mm {np.mean(f1):.3f}; root dir error "
          f"{r.get('root_dir_error_deg', float('nan')):.1f} deg; peak RSS "
          f"{r['peak_rss_mb']:.0f} MB; {time.perf_counter() - t0:.0f} s")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(r, fh, indent=1)


if __name__ == "__main__":
    main()
