#!/usr/bin/env python3
"""Run Pose2Sim's own triangulation on odah's 2D labels and compare its TRC
with odah's 3D labels.

    python tools/pose2sim_check.py LABELS [--rigs-per-setup 1]

The longest clips of each set-up are taken. LABELS is an `odah cameras` output (the pipeline's stage3/<S>/labels): its
rig folders <trial>/setup<N>/rig<K>/ hold calibration.toml (Pose2Sim's
format and Z-up world), labels.npz and labels.json. For each rig taken, a
Pose2Sim project is made in a scratch folder, as a user would lay it out:

- calibration/Calib_odah.toml: the rig's calibration.toml, unchanged;
- pose/camNN_json/camNN_FFFFFF.json: OpenPose-style files, one person whose
  pose_keypoints_2d are odah's 2D labels of the skeleton's markers and joint
  centres (likelihood 1 inside the image, 0 outside), cameras in the
  calibration's order;
- Config.toml: a CUSTOM skeleton naming those points, no interpolation.

`Pose2Sim.triangulation()` runs in the project as published; its TRC
(pose-3d/*.trc, after its zup2yup) is compared point by point with
labels.npz's opensim_markers_3d / opensim_joints_3d, in OpenSim's frame,
wherever at least two cameras see the point. PASS when every rig agrees to
0.1 mm; the largest difference per set-up is printed.

Needs pose2sim (tried with 0.10.49; `pip install pose2sim`), never run in
CI: the test `cameras_write_calibrations_that_reproject_the_labels` pins the
Z-up world without it.
"""
import argparse
import json
import os
import pathlib
import shutil
import sys
import tempfile

import numpy as np

CONFIG = """[project]
project_dir = '.'
multi_person = false
frame_rate = {fps}
frame_range = 'all'

[pose]
pose_model = 'CUSTOM'

[triangulation]
reproj_error_threshold_triangulation = 15
likelihood_threshold_triangulation = 0.3
min_cameras_for_triangulation = 2
handle_LR_swap = false
undistort_points = false
interpolation = 'none'
interp_if_gap_smaller_than = 0
remove_incomplete_frames = false
sections_to_keep = 'all'
min_chunk_size = 1
fill_large_gaps_with = 'nan'
show_interp_indices = false
make_c3d = false

[pose.CUSTOM]
name = "root"
id = "None"
{children}
"""


def read_trc(path):
    lines = pathlib.Path(path).read_text().splitlines()
    names = [n for n in lines[3].split("\t")[2:] if n]
    rows = [l.split("\t") for l in lines[5:] if l.strip()]
    frames = np.array([int(float(r[0])) for r in rows])
    vals = np.array([[float(x) if x not in ("", "nan") else np.nan for x in r[2:2 + 3 * len(names)]]
                     for r in rows])
    return names, frames, vals.reshape(len(rows), len(names), 3)


def check_rig(rig, work):
    from Pose2Sim import Pose2Sim  # noqa: imported late so --help works without it

    npz = np.load(rig / "labels.npz")
    meta = json.loads((rig / "labels.json").read_text())
    cams = json.loads((rig / "cameras.json").read_text())["cameras"]
    names = meta["opensim_markers"] + meta["opensim_joints"]
    pts2 = np.concatenate([npz["opensim_markers_2d"], npz["opensim_joints_2d"]], axis=2).astype(np.float64)
    pts3 = np.concatenate([npz["opensim_markers_3d"], npz["opensim_joints_3d"]], axis=1)
    nc, nf, npt, _ = pts2.shape
    proj = work / rig.relative_to(rig.parents[2]).as_posix().replace("/", "_")
    shutil.rmtree(proj, ignore_errors=True)
    (proj / "calibration").mkdir(parents=True)
    shutil.copy(rig / "calibration.toml", proj / "calibration" / "Calib_odah.toml")
    seen = np.zeros((nf, npt), dtype=int)
    for c in range(nc):
        w, h = cams[c]["width"], cams[c]["height"]
        d = proj / "pose" / f"cam{c + 1:02d}_json"
        d.mkdir(parents=True)
        for f in range(nf):
            kp = []
            for k in range(npt):
                u, v = pts2[c, f, k]
                inside = np.isfinite(u) and np.isfinite(v) and 0 <= u <= w and 0 <= v <= h
                seen[f, k] += inside
                kp += [float(u), float(v), 1.0] if inside else [0.0, 0.0, 0.0]
            (d / f"cam{c + 1:02d}_{f:06d}.json").write_text(
                json.dumps({"version": 1.3, "people": [{"person_id": [-1], "pose_keypoints_2d": kp}]}))
    children = "".join(f'  [[pose.CUSTOM.children]]\n  name = "{n}"\n  id = {i}\n' for i, n in enumerate(names))
    fps = cams[0].get("fps", 240)
    (proj / "Config.toml").write_text(CONFIG.format(fps=int(round(fps)), children=children))
    cwd = os.getcwd()
    os.chdir(proj)
    try:
        Pose2Sim.triangulation()
    finally:
        os.chdir(cwd)
    trcs = sorted((proj / "pose-3d").glob("*.trc"))
    if not trcs:
        return None, 0, "no TRC written"
    tnames, frames, q = read_trc(trcs[0])
    order = [tnames.index(n) for n in names]
    q = q[:, order]
    # Pose2Sim numbers TRC rows from the first frame it kept; json frame f is row f - frames[0] + ...
    f_idx = frames - frames.min()
    want = pts3[f_idx]
    mask = (seen[f_idx] >= 2) & np.isfinite(q).all(axis=2)
    diff = np.linalg.norm(q - want, axis=2)[mask]
    return (float(diff.max()) if diff.size else None), int(mask.sum()), f"{len(trcs)} TRC, {len(frames)} rows"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("labels", type=pathlib.Path)
    ap.add_argument("--rigs-per-setup", type=int, default=1)
    a = ap.parse_args()
    import logging
    logging.disable(logging.CRITICAL)
    os.environ.setdefault("TQDM_DISABLE", "1")
    rigs = sorted(p.parent for p in a.labels.glob("*/setup*/rig*/calibration.toml"))
    if not rigs:
        print(f"FAIL: no rig folders (*/setup*/rig*/calibration.toml) under {a.labels}")
        return 1
    # The longest clips of each set-up first (a rig at the trial's end may
    # see the skater for a frame or two).
    length = {r: np.load(r / "labels.npz")["frames"].shape[0] for r in rigs}
    rigs.sort(key=lambda r: (r.parent.name, -length[r], str(r)))
    taken, per = [], {}
    for r in rigs:
        s = r.parent.name
        if per.get(s, 0) < a.rigs_per_setup:
            per[s] = per.get(s, 0) + 1
            taken.append(r)
    work = pathlib.Path(tempfile.mkdtemp(prefix="odah-pose2sim-"))
    ok = True
    worst = {}
    for r in taken:
        d, n, note = check_rig(r, work)
        good = d is not None and n > 0 and d < 1e-4
        ok &= good
        s = r.parent.name
        if d is not None:
            worst[s] = max(worst.get(s, 0.0), d)
        print(f"{r.relative_to(a.labels)}: {n} points seen by 2+ cameras, largest difference "
              f"{'-' if d is None else f'{d * 1000:.4f} mm'} ({note}) {'ok' if good else 'FAIL'}")
    for s, d in sorted(worst.items()):
        print(f"{s}: Pose2Sim's TRC against odah's 3D labels, largest {d * 1000:.4f} mm")
    print("PASS" if ok else "FAIL")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
