#!/usr/bin/env python3
"""Open posefuse's CSV and TRC exports with the consumers' own parsers and check them
against poses.json.

- TRC: Pose2Sim's `read_trc` (Pose2Sim/common.py), the function its filtering, marker
  augmentation and OpenSim steps read .trc files with.
- CSV: Anipose's `compute_angles` (anipose/compute_angles.py), which finds the body parts by
  their `_error` columns, reads `_x/_y/_z` and `fnum`, and computes joint angles.

Both packages import heavy dependencies (OpenCV, aniposelib, ...) at module level, so the
functions are taken from the installed packages' source files and run with numpy and pandas.
Setup (PyPI):  pip install numpy pandas && pip install --no-deps pose2sim==0.10.49 anipose==1.1.24
Usage:         python3 scripts/check_exports.py posefuse-out      (after --export json,csv,trc)
Exit status 0 when every file reads back to poses.json's values (TRC: X = x, Y = z, Z = -y).
"""
import ast
import glob
import importlib.util
import json
import math
import os
import sys

import numpy as np
import pandas as pd


def functions_from(package, module, names):
    """The named top-level functions of an installed package's module, without importing it."""
    spec = importlib.util.find_spec(package)
    if spec is None:
        sys.exit(f"{package} is not installed: pip install --no-deps {package}")
    path = os.path.join(spec.submodule_search_locations[0], module)
    tree = ast.parse(open(path, encoding="utf-8").read())
    keep = [n for n in tree.body if isinstance(n, ast.FunctionDef) and (names is None or n.name in names)]
    ns = {"np": np, "pd": pd, "os": os}
    exec(compile(ast.Module(body=keep, type_ignores=[]), path, "exec"), ns)
    return ns


def main(out_dir):
    poses = json.load(open(os.path.join(out_dir, "poses.json")))
    names = poses["joint_names"]
    by = {}
    for fr in poses["frames"]:
        for p in fr["people"]:
            by.setdefault(p["id"], {})[fr["frame"]] = p["joints"]
    failures = 0

    read_trc = functions_from("Pose2Sim", "common.py", {"read_trc"})["read_trc"]
    trcs = sorted(glob.glob(os.path.join(out_dir, "person_*.trc")))
    for path in trcs:
        person = int(os.path.basename(path)[len("person_"):-len(".trc")])
        data, frames_col, time_col, markers, header = read_trc(path)
        frames = sorted(by[person])
        first = frames[0]
        ok = markers == names and len(data) == frames[-1] - first + 1
        for i in range(len(data)):
            j = by[person].get(first + i)
            row = data.iloc[i].to_numpy(dtype=float)
            want = [math.nan] * 42 if j is None else [v for k in j for v in (k[0], k[2], -k[1])]
            if not np.allclose(row, want, atol=1e-6, equal_nan=True):
                ok = False
        print(f"{path}: Pose2Sim read_trc: {len(markers)} markers, {len(data)} frames, values {'match' if ok else 'DIFFER'}")
        failures += not ok

    angles = functions_from("anipose", "compute_angles.py", None)
    csv = os.path.join(out_dir, "poses.csv")
    if os.path.exists(csv):
        data = pd.read_csv(csv)
        ok = True
        for person in sorted(by):
            one = os.path.join(out_dir, f".person_{person}.csv")
            data[data["person"] == person].to_csv(one, index=False)
            out = os.path.join(out_dir, f".angles_{person}.csv")
            config = {"angles": {"knee_r": ["r_hip", "r_knee", "r_ankle"], "elbow_l": ["l_shoulder", "l_elbow", "l_wrist"]}}
            angles["compute_angles"](config, one, out)
            got = pd.read_csv(out)
            os.remove(one)
            os.remove(out)
            rows = data[data["person"] == person]
            for _, r in rows.iterrows():
                j = by[person].get(int(r["fnum"]))
                if j is None:
                    ok &= all(math.isnan(r[f"{n}_x"]) for n in names)
                    continue
                for k, n in enumerate(names):
                    ok &= abs(r[f"{n}_x"] - j[k][0]) < 1e-6 and abs(r[f"{n}_y"] - j[k][1]) < 1e-6 and abs(r[f"{n}_z"] - j[k][2]) < 1e-6
            ok &= len(got) == len(rows) and got["knee_r"].dropna().between(0, 180).all()
            print(f"{csv}: Anipose compute_angles, person {person}: {len(got)} frames, knee_r median {got['knee_r'].median():.1f} deg")
        print(f"{csv}: values {'match' if ok else 'DIFFER'} poses.json")
        failures += not ok
    if not trcs and not os.path.exists(csv):
        sys.exit(f"no exports in {out_dir}: run posefuse reconstruct --export json,csv,trc")
    sys.exit(1 if failures else 0)


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "posefuse-out")
