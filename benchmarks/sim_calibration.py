"""Calibration of the simulation displacement (issue 13, item 3) on ground-truth grasps.

    python benchmarks/sim_calibration.py [--data grab synthetic] [--limit N] [--json OUT.json]

For each data set's test split: GraspTTA's simulation displacement (``clickdiff_lite.simulation``: MuJoCo, CoACD
parts, 35 steps of 1/240 s, gravity 9.8 m/s^2 along -z) of every ground-truth grasp (mean / std / median, % < 3 cm),
of the same hands moved 2 cm away from the object (the object must fall: about 10.7 cm), the seconds per grasp and
the CoACD time per object (the first run decomposes; later runs read the cache under ``cache_dir()/coacd``).
The literature's GRAB ground truth with real MANO is 2.04 +- 3.17 cm; our hand is the stand-in unless
``CLICKDIFF_MANO_DIR`` is set, so the numbers may differ: this reports, it does not tune.

Frames: GRAB's GrabNet-format frames are object-centred but keep GRAB's world orientation (z up: the frying pan's
template up axis maps to world +z at 0.95 on average over the test frames, the wine glass's at 0.87), so gravity is
-z. The synthetic grasps are in the library object's frame (z up, objects standing); the generator approaches from
any direction, so "down" there is a convention.

One thread (torch, BLAS); run it under ``nice`` on a shared machine.
"""
from __future__ import annotations

import argparse
import json
import os
import sys

os.environ.setdefault("OMP_NUM_THREADS", "1")


def main(argv=None) -> int:
    from clickdiff_lite.simulation import calibrate, format_calibration

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", nargs="+", choices=("grab", "synthetic"), default=["grab", "synthetic"])
    p.add_argument("--limit", type=int, default=None, help="at most this many grasps per object")
    p.add_argument("--json", default=None)
    a = p.parse_args(argv)
    out = {}
    for data in a.data:
        if data == "grab":
            from clickdiff_lite.paths import grab_dir

            if grab_dir() is None:
                print("grab: no GRAB data (../shared/data/grab_subset or CLICKDIFF_GRAB_DIR): skipped")
                continue
        r = calibrate(data, "test", limit=a.limit, progress=sys.stderr.isatty())
        out[data] = r
        print(format_calibration(r), flush=True)
    if a.json:
        with open(a.json, "w") as f:
            json.dump(out, f, indent=1, default=float)
    return 0


if __name__ == "__main__":
    sys.exit(main())
