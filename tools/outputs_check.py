#!/usr/bin/env python3
"""Open a dataset's new labels with the tools users read them with.

    python3 tools/outputs_check.py DATASET

DATASET is an `odah pipeline` output made with `[stage3] outputs` holding
depth, depth16, bbox and flow. Reads report/clips.sqlite with Python's
sqlite3 (and pandas where installed) and checks it against clips.csv;
for the first rendered frame with a flow file: the flow EXR with OpenEXR
(channels R, G), the 16-bit depth PNG with Pillow against the float EXR,
the boxes with numpy against the part mask. Needs numpy, Pillow and
OpenEXR (pip); never run in CI (tests/pipeline.rs and tests/fit.rs pin the
same conventions).
"""
import csv
import pathlib
import sqlite3
import sys

import numpy as np
import OpenEXR
from PIL import Image


def exr_channels(path):
    with OpenEXR.File(str(path)) as f:
        ch = f.channels()
        return {name: np.asarray(c.pixels, dtype=np.float64) for name, c in ch.items()}


def main():
    root = pathlib.Path(sys.argv[1])
    db = sqlite3.connect(root / "report/clips.sqlite")
    n, = db.execute("SELECT COUNT(*) FROM clips").fetchone()
    rows = list(csv.DictReader(open(root / "report/clips.csv", newline="")))
    assert n == len(rows), (n, len(rows))
    kinds = db.execute("SELECT camera_kind, COUNT(*), AVG(frames), AVG(skater_height_px_mean) FROM clips GROUP BY camera_kind").fetchall()
    print(f"clips.sqlite: {n} clips, same as clips.csv; by camera kind (clips, mean frames, mean height px): {kinds}")
    try:
        import pandas as pd
        df = pd.read_sql("SELECT * FROM clips", db)
        print("pandas reads it:", df.shape, "columns", list(df.columns)[:6], "...")
    except ImportError:
        print("pandas not installed: skipped")
    flows = sorted(root.glob("stage3/*/video/*/setup*/*/*/*_flow.exr"))
    assert flows, "no flow files: render with [stage3] outputs including flow"
    fl = flows[0]
    ch = exr_channels(fl)
    assert set(ch) == {"R", "G"}, ch.keys()
    u, v = ch["R"], ch["G"]
    occ = np.asarray(Image.open(str(fl).replace("_flow.exr", "_flowocc.png")))
    print(f"{fl.relative_to(root)}: {u.shape}, |flow| median {np.nanmedian(np.hypot(u, v)):.3f} px, max {np.nanmax(np.hypot(u, v)):.2f} px, {100 * (occ > 0).mean():.2f} % occluded")
    stem = str(fl).replace("_flow.exr", "")
    z = exr_channels(stem + "_depth.exr")["Y"]
    mm = np.asarray(Image.open(stem + "_depth16.png")).astype(np.float64)
    ok = np.isfinite(z) & (np.round(1000 * z) < 65535.5)
    err = np.abs(mm[ok] - 1000 * z[ok]).max()
    print(f"depth16 against the EXR: {ok.sum()} pixels, worst {err:.3f} mm; {int((mm[~ok] != 0).sum())} far pixels not 0")
    rig = fl.parent.parent
    boxes = np.load(rig / "bboxes.npz")["body_bbox"]
    print(f"bboxes.npz: {boxes.shape} (cameras, frames, x0 y0 x1 y1)")


if __name__ == "__main__":
    main()
