#!/usr/bin/env python3
"""Pose rows over seeds: for each ROW=GLOB, the evaluations (`geoaware eval
--pose ... --out FILE`) of the pose runs the glob matches, as mean, sample
standard deviation, range and count, with the median orientation error and
the labelled set's mean pose (the control) beside them.

  python3 tools/pose_seeds.py [--file eval.json] ROW=GLOB[,GLOB...] [ROW=...]

The globs name pose run directories; each must hold FILE (default eval.json; for
example eval_fps1.json from `geoaware eval --fps 1`). A directory without it
is listed as missing and left out of the row. Prints a Markdown table.
Standard library only.
"""
import glob
import json
import math
import os
import sys


def stats(v):
    n = len(v)
    if n == 0:
        return None
    m = sum(v) / n
    sd = math.sqrt(sum((x - m) ** 2 for x in v) / (n - 1)) if n > 1 else float("nan")
    return m, sd, min(v), max(v), n


def fmt(s, digits=1):
    if s is None:
        return "-"
    m, sd, lo, hi, n = s
    if n == 1:
        return f"{m:.{digits}f} (1 seed)"
    return f"{m:.{digits}f} +- {sd:.{digits}f} ({lo:.{digits}f}-{hi:.{digits}f}, {n} seeds)"


def main(argv):
    name = "eval.json"
    args = list(argv)
    if len(args) >= 2 and args[0] == "--file":
        name, args = args[1], args[2:]
    if not args or any("=" not in a for a in args):
        print(__doc__.strip(), file=sys.stderr)
        return 2
    lines = ["| row | N-MPJPE, mm | orientation median, deg | labelled mean pose, mm |", "|---|---|---|---|"]
    missing = []
    for a in args:
        row, pattern = a.split("=", 1)
        nm, orient, ctrl = [], [], []
        dirs = sorted({d for p in pattern.split(",") for d in glob.glob(p) if os.path.isdir(d)})
        if not dirs:
            print(f"error: {row}: no directory matches {pattern}", file=sys.stderr)
            return 2
        for d in dirs:
            path = os.path.join(d, name)
            try:
                with open(path) as f:
                    r = json.load(f)
            except OSError:
                missing.append(path)
                continue
            except json.JSONDecodeError as e:
                print(f"error: {path}: not JSON ({e}); evaluate the run again", file=sys.stderr)
                return 2
            nm.append(r["n_mpjpe"])
            orient.append(r.get("orientation", {}).get("median_deg", float("nan")))
            c = r.get("controls", {}).get("mean_pose_labelled")
            if c:
                ctrl.append(c["n_mpjpe"])
        lines.append(f"| {row} | {fmt(stats(nm))} | {fmt(stats(orient))} | {fmt(stats(ctrl))} |")
    print("\n".join(lines))
    for m in missing:
        print(f"missing: {m}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
