#!/usr/bin/env python3
"""Clip lengths and per-frame camera checks of `odah cameras` outputs.

    python3 tools/tracking_check.py LABELS [LABELS ...]

Each LABELS is a folder `odah cameras` wrote (or a pipeline's
stage3/<subject>/labels), static (`rigKK`) or tracking (`trackKK`) rigs.
Prints, per set-up and rig kind, a Markdown table: clips, frames at 240 fps
and at 60 fps (every 4th frame, as the two-view export keeps them: mean,
min, max), the share of clips of at least 64 frames at 60 fps; and for
tracking rigs, checked independently of odah's own code: the worst
reprojection of the 3D labels through cameras.json's per-frame K, R, t
against the 2D labels, the same through the per-frame Pose2Sim calibration
(Rodrigues vector in Pose2Sim's Z-up world), the head's fastest turn and
hardest acceleration read back from R, and how far the pelvis
(`ground_pelvis`) strays from its place. Needs numpy; never run in CI (the
tests in tests/fit.rs pin the same conventions).
"""
import json
import pathlib
import sys
import tomllib

import numpy as np


def rodrigues(v):
    v = np.asarray(v, float)
    th = np.linalg.norm(v)
    if th < 1e-15:
        return np.eye(3)
    k = v / th
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(th) * kx + (1 - np.cos(th)) * kx @ kx


def project(K, R, t, X):
    c = X @ R.T + t
    return np.stack([K[0, 0] * c[:, 0] / c[:, 2] + K[0, 2], K[1, 1] * c[:, 1] / c[:, 2] + K[1, 2]], 1)


def check_rig(rig):
    cj = json.loads((rig / "cameras.json").read_text())
    lj = json.loads((rig / "labels.json").read_text())
    z = np.load(rig / "labels.npz")
    a, b = cj["frames"]
    out = {"setup": cj["setup"], "frames": b - a, "tracking": rig.name.startswith("track")}
    if not out["tracking"]:
        return out
    p2, p3 = z["opensim_markers_2d"].astype(float), z["opensim_markers_3d"]
    j2 = z["opensim_joints_2d"].astype(float)
    pel = lj["opensim_joints"].index("ground_pelvis")
    fps = cj["cameras"][0]["fps"]
    place = cj["tracking"]["place"]
    worst = worst_p2s = 0.0
    speed = accel = 0.0
    offsets = []
    for ci, cam in enumerate(cj["cameras"]):
        K = np.array(cam["K_per_frame"])
        R = np.array(cam["R_per_frame"])
        t = np.array(cam["t_per_frame"])
        for f in range(b - a):
            worst = max(worst, np.abs(project(K[f], R[f], t[f], p3[f]) - p2[ci, f]).max())
        want = np.array([place[0] * cam["width"], place[1] * cam["height"]])
        offsets.append(np.linalg.norm(j2[ci, :, pel] - want, axis=1))
        # The head's angles from the optical axis (R's third row).
        ax = R[:, 2, :]
        pan = np.unwrap(np.arctan2(ax[:, 2], ax[:, 0]))
        tilt = np.arctan2(ax[:, 1], np.hypot(ax[:, 0], ax[:, 2]))
        for ang in (pan, tilt):
            v = np.diff(ang) * fps
            speed = max(speed, np.abs(v).max(initial=0))
            accel = max(accel, np.abs(np.diff(v) * fps).max(initial=0))
        for f in range(b - a):
            cal = tomllib.loads((rig / "calibration" / f"{a + f:05d}.toml").read_text())[cam["name"]]
            Rz = rodrigues(cal["rotation"])
            Kz = np.array(cal["matrix"])
            Xz = p3[f][:, [2, 0, 1]]
            worst_p2s = max(worst_p2s, np.abs(project(Kz, Rz, np.array(cal["translation"]), Xz) - p2[ci, f]).max())
    off = np.concatenate(offsets)
    out.update(
        reproj=worst,
        pose2sim=worst_p2s,
        speed=np.degrees(speed),
        accel=np.degrees(accel),
        off_mean=off.mean(),
        off_max=off.max(),
    )
    return out


def main():
    rows = []
    for root in sys.argv[1:]:
        for rig in sorted(pathlib.Path(root).glob("*/setup*/*")):
            if (rig / "cameras.json").is_file():
                rows.append(check_rig(rig))
    print("| set-up | rigs | clips | frames at 240 fps: mean (min–max) | at 60 fps | ≥ 64 at 60 fps "
          "| reprojection (px) | Pose2Sim (px) | head °/s, °/s² | pelvis from place (px): mean, max |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for s in sorted({r["setup"] for r in rows}):
        for kind in (False, True):
            rs = [r for r in rows if r["setup"] == s and r["tracking"] == kind]
            if not rs:
                continue
            n = np.array([r["frames"] for r in rs])
            n60 = -(-n // 4)
            line = (f"| {s} | {'tracking' if kind else 'static'} | {len(rs)} | {n.mean():.0f} ({n.min()}–{n.max()}) "
                    f"| {n60.mean():.0f} ({n60.min()}–{n60.max()}) | {100 * (n60 >= 64).mean():.0f} % |")
            if kind:
                line += (f" {max(r['reproj'] for r in rs):.1e} | {max(r['pose2sim'] for r in rs):.1e} "
                         f"| {max(r['speed'] for r in rs):.0f}, {max(r['accel'] for r in rs):.0f} "
                         f"| {np.mean([r['off_mean'] for r in rs]):.1f}, {max(r['off_max'] for r in rs):.1f} |")
            else:
                line += " – | – | – | – |"
            print(line)


if __name__ == "__main__":
    main()
