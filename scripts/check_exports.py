#!/usr/bin/env python3
"""Open posefuse's CSV and TRC exports with the consumers' own parsers and check them
against poses.json.

- TRC: Pose2Sim's `read_trc` (Pose2Sim/common.py), the function its filtering, marker
  augmentation and OpenSim steps read .trc files with.
- CSV: Anipose's `compute_angles` (anipose/compute_angles.py), which finds the body parts by
  their `_error` columns, reads `_x/_y/_z` and `fnum`, and computes joint angles.
- C3D: the `c3d` package's Reader (PyPI c3d), every marker of every frame, gaps as invalid.
- viewer.html: headless Chromium (`chromium` on the PATH, or $POSEFUSE_CHROMIUM) loads it at
  its last frame: the page finishes with no script error and shows that frame.
- BVH: the `bvh` package's parser (PyPI bvh) and forward kinematics here (channels Z X Y,
  R = Rz Rx Ry): every bone's direction as poses.json has it (within 0.5 deg), every joint
  within what the bones' constant lengths allow (the sum of their length differences from
  the file's along the chain from the hips, + 1 mm); the residual is printed.

Both packages import heavy dependencies (OpenCV, aniposelib, ...) at module level, so the
functions are taken from the installed packages' source files and run with numpy and pandas.
Setup (PyPI):  pip install numpy pandas c3d==0.6.0 bvh==0.3 && pip install --no-deps pose2sim==0.10.49 anipose==1.1.24
Usage:         python3 scripts/check_exports.py posefuse-out [UP]  (after --export json,csv,trc,c3d,bvh)
UP is the world's up that the run printed (+z, -y, ...); default: the "up" of a summary.json
in the folder (`posefuse reconstruct --json > DIR/summary.json`), else +z. Exit status 0 when every
file reads back to poses.json's values (TRC, C3D, BVH y up: for +z X = x, Y = z, Z = -y).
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


AXES = {"+x": (1, 0, 0), "-x": (-1, 0, 0), "+y": (0, 1, 0), "-y": (0, -1, 0), "+z": (0, 0, 1), "-z": (0, 0, -1)}


def y_up_of(axis):
    """World -> y-up coordinates, as posefuse's up.rs turns them: the shortest arc from the
    world's up onto +Y (z up: X = x, Y = z, Z = -y), for -y a half turn about x."""
    a = np.array(axis, dtype=float) / np.linalg.norm(axis)
    if a[1] < -1 + 1e-12:
        r = np.diag([1.0, -1.0, -1.0])
    else:
        v, c = np.cross(a, [0.0, 1.0, 0.0]), a[1]
        k = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
        r = np.eye(3) + k + k @ k / (1 + c)
    r = np.round(r) if np.allclose(r, np.round(r), atol=1e-9) else r
    return lambda p: tuple(r @ np.array(p, dtype=float))


# BVH joint -> poses.json joint (Hips is the hip centre; Spine and the collars have no length).
BVH_JOINTS = {
    "RightUpLeg": "r_hip", "RightLeg": "r_knee", "RightFoot": "r_ankle",
    "LeftUpLeg": "l_hip", "LeftLeg": "l_knee", "LeftFoot": "l_ankle",
    "Neck": "bottom_head", "Head": "top_head",
    "RightArm": "r_shoulder", "RightForeArm": "r_elbow", "RightHand": "r_wrist",
    "LeftArm": "l_shoulder", "LeftForeArm": "l_elbow", "LeftHand": "l_wrist",
}


def rot(axis, deg):
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return {"X": np.array([[1, 0, 0], [0, c, -s], [0, s, c]]),
            "Y": np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]),
            "Z": np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])}[axis]


def bvh_positions(mocap, names):
    """Per frame, each joint's world position by forward kinematics of the parsed file."""
    parents = {n: (mocap.joint_parent(n).name if mocap.joint_parent(n) is not None else None) for n in names}
    offsets = {n: np.array(mocap.joint_offset(n), dtype=float) for n in names}
    channels = {n: mocap.joint_channels(n) for n in names}
    out = []
    for f in range(mocap.nframes):
        pos, glob = {}, {}
        for n in names:  # parents come first in the file
            values = mocap.frame_joint_channels(f, n, channels[n])
            r = np.eye(3)
            t = np.zeros(3)
            for ch, v in zip(channels[n], values):
                if ch.endswith("rotation"):
                    r = r @ rot(ch[0], float(v))
                else:
                    t["XYZ".index(ch[0])] = float(v)
            p = parents[n]
            if p is None:
                pos[n], glob[n] = t + offsets[n], r
            else:
                pos[n], glob[n] = pos[p] + glob[p] @ offsets[n], glob[p] @ r
        out.append(pos)
    return out, parents, offsets


def check_bvh(path, person_frames, names, y_up):
    from bvh import Bvh
    mocap = Bvh(open(path).read())
    joints = mocap.get_joints_names()
    fk, parents, offsets = bvh_positions(mocap, joints)
    first = min(person_frames)
    index = {n: k for k, n in enumerate(names)}
    errors, worst_dir, ok = [], 0.0, mocap.nframes == max(person_frames) - first + 1
    for i, pos in enumerate(fk):
        j = person_frames.get(first + i)
        if j is None:
            continue
        want = {}
        for b, n in BVH_JOINTS.items():
            if j[index[n]] is not None:
                want[b] = np.array(y_up(j[index[n]][:3]), dtype=float)
        if "RightUpLeg" in want and "LeftUpLeg" in want:
            want["Hips"] = (want["RightUpLeg"] + want["LeftUpLeg"]) / 2
            want["Spine"] = want["Hips"]
        if "Neck" in want:
            want["RightCollar"] = want["LeftCollar"] = want["Neck"]
        for b in joints:
            p = parents[b]
            if p is None or b not in want or p not in want or np.linalg.norm(offsets[b]) == 0:
                continue
            # The bone's direction, and how far its length differs from the file's.
            got_d, want_d = pos[b] - pos[p], want[b] - want[p]
            if np.linalg.norm(want_d) > 1e-6:
                cos = np.dot(got_d, want_d) / np.linalg.norm(got_d) / np.linalg.norm(want_d)
                worst_dir = max(worst_dir, math.degrees(math.acos(min(1.0, max(-1.0, cos)))))
        for b in BVH_JOINTS:
            if b not in want:
                continue
            # What constant lengths allow: the length differences along the chain from the hips.
            allowed, c = 0.0, b
            while parents[c] is not None:
                p = parents[c]
                if c in want and p in want:
                    allowed += abs(np.linalg.norm(want[c] - want[p]) - np.linalg.norm(offsets[c]))
                c = p
            e = np.linalg.norm(pos[b] - want[b])
            errors.append(e)
            ok &= e <= allowed + 1e-3
    ok &= worst_dir < 0.5
    errors.sort()
    print(f"{path}: bvh parser + forward kinematics: {len(joints)} joints, {mocap.nframes} frames, bone directions within {worst_dir:.3f} deg, "
          f"joints {1000 * errors[len(errors) // 2]:.1f} mm (median) / {1000 * errors[-1]:.1f} mm (max) from poses.json, "
          f"{'within' if ok else 'BEYOND'} what constant bone lengths allow")
    return ok


def check_c3d(path, person_frames, names, y_up):
    import c3d
    with open(path, "rb") as h:
        reader = c3d.Reader(h)
        labels = [l.strip() for l in reader.point_labels]
        first = min(person_frames)
        ok = labels == names and reader.frame_count == max(person_frames) - first + 1
        n = 0
        for i, (_, points, _) in enumerate(reader.read_frames()):
            n += 1
            j = person_frames.get(first + i)
            for k in range(len(names)):
                if j is None or j[k] is None:
                    ok &= points[k, 3] == -1
                else:
                    ok &= points[k, 3] >= 0 and np.allclose(points[k, :3], y_up(j[k][:3]), atol=1e-6)
        ok &= n == reader.frame_count
    print(f"{path}: c3d Reader: {len(labels)} markers, {n} frames at {reader.point_rate:.2f} fps, values {'match' if ok else 'DIFFER'}")
    return ok


def check_viewer(path, last_frame):
    import shutil
    import subprocess
    import tempfile
    browser = os.environ.get("POSEFUSE_CHROMIUM") or shutil.which("chromium") or shutil.which("chromium-browser")
    if browser is None:
        print(f"{path}: no Chromium to load it with (install chromium or set POSEFUSE_CHROMIUM)")
        return False
    with tempfile.TemporaryDirectory() as profile:
        # Off the network: a closed machine refuses Chromium's background connections.
        flags = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", f"--user-data-dir={profile}", "--virtual-time-budget=5000", "--dump-dom"]
        dom = subprocess.run([browser, *flags, f"file://{os.path.abspath(path)}#index=999999999"], capture_output=True, text=True, timeout=120).stdout
    ok = 'data-status="ok"' in dom and "data-error" not in dom and f'data-frame="{last_frame}"' in dom
    print(f"{path}: headless Chromium: {'loads, no script error, shows the last frame' if ok else 'FAILED'}")
    return ok


def main(out_dir, up=None):
    summary = os.path.join(out_dir, "summary.json")
    written = json.load(open(summary)).get("up") if os.path.exists(summary) else None
    axis = AXES[up] if up else (written["axis"] if written else AXES["+z"])
    y_up = y_up_of(axis)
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
            want = [math.nan] * 42 if j is None else [v for k in j for v in (y_up(k[:3]) if k is not None else (math.nan,) * 3)]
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
    c3ds = sorted(glob.glob(os.path.join(out_dir, "person_*.c3d")))
    bvhs = sorted(glob.glob(os.path.join(out_dir, "person_*.bvh")))
    for path in c3ds:
        failures += not check_c3d(path, by[int(os.path.basename(path)[7:-4])], names, y_up)
    for path in bvhs:
        failures += not check_bvh(path, by[int(os.path.basename(path)[7:-4])], names, y_up)
    viewer = os.path.join(out_dir, "viewer.html")
    if os.path.exists(viewer):
        failures += not check_viewer(viewer, max(fr["frame"] for fr in poses["frames"]))
    if not (trcs or c3ds or bvhs or os.path.exists(csv) or os.path.exists(viewer)):
        sys.exit(f"no exports in {out_dir}: run posefuse reconstruct --export json,csv,trc,c3d,bvh")
    sys.exit(1 if failures else 0)


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "posefuse-out", sys.argv[2] if len(sys.argv) > 2 else None)
