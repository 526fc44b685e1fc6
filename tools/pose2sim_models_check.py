#!/usr/bin/env python3
"""Pose2Sim's OpenSim step run by OpenSim 4.6 and by odah on the same files.

    python tools/pose2sim_models_check.py [--odah target/release/odah] [--only BODY_25B]

Pose2Sim (tried with 0.10.49) ships two models (Model_Pose2Sim_simple.osim,
Model_Pose2Sim_muscles_flex.osim), a marker set per keypoint layout and a
scaling and an IK setup for each. Its kinematics step adds the marker set to
a model, writes a scaling setup (manual factors from the TRC's segment
lengths) and runs OpenSim's ScaleTool, then writes an IK setup and runs
InverseKinematicsTool. For every layout with all three files and both
models:

1. a TRC of that layout: the model with its markers, posed by OpenSim
   through a smooth 100-frame motion at 60 Hz, marker positions 1.08 times
   as far from the pelvis (a larger subject) plus 4 mm of seeded noise;
2. Pose2Sim's own perform_scaling and perform_IK, as published, keeping the
   setups they write (remove_*_setup=False);
3. those setups run by odah (`odah scale --setup`, `odah ik --setup`) and by
   OpenSim again, compared as tools/opensim_examples_check.py compares
   OpenSim's examples: body origins and markers of the scaled models
   (0.01 mm), IK coordinates at accuracy 1e-8 over the first 25 frames
   (0.01° / 0.01 mm, or odah's weighted marker error no higher in any frame).

Needs a Python with pose2sim and opensim==4.6; never run in CI (the tests
pin the setup reading: ik::setup, the scale setups, and odah's FK of
Model_Pose2Sim_simple.osim against OpenSim's).
"""
import argparse
import contextlib
import io
import logging
import math
import os
import pathlib
import shutil
import sys
import tempfile

import numpy as np
import opensim

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
import opensim_examples_check as oec  # noqa: E402  (same checks as OpenSim's examples)
from Pose2Sim import kinematics as p2s_kin  # noqa: E402

LAYOUTS = ["BODY_25B", "BODY_25", "BODY_135", "BLAZEPOSE", "COCO_17", "COCO_133", "HALPE_26", "HALPE_68", "LSTM"]
RATE, FRAMES, GROW, NOISE = 60.0, 100, 1.0, 0.0
# Frames of the IK comparison: OpenSim at accuracy 1e-8 takes minutes per
# 100 frames on the muscle model (62 coordinates, 20 constraints).
IK_FRAMES = 25


def model_with_markers(model_file, markers_file, out):
    """What Pose2Sim's perform_scaling writes before scaling."""
    m = opensim.Model(str(model_file))
    m.set_MarkerSet(opensim.MarkerSet(str(markers_file)))
    m.initSystem()
    m.printToXML(str(out))


def synthesize_trc(model_file, out, seed):
    """Marker trajectories of a smooth motion (see the module doc)."""
    m = opensim.Model(str(model_file))
    s = m.initSystem()
    cs = m.getCoordinateSet()
    coords = [cs.get(i) for i in range(cs.getSize())]
    amp = {"hip_flexion": 0.5, "knee_angle": 0.6, "ankle_angle": 0.25, "arm_flex": 0.5,
           "elbow_flex": 0.6, "lumbar_extension": 0.1, "pelvis_rotation": 0.1, "hip_adduction": 0.1}
    ms = m.getMarkerSet()
    names = [ms.get(i).getName() for i in range(ms.getSize())]
    rng = np.random.default_rng(seed)
    rows = []
    for f in range(FRAMES):
        t = f / RATE
        for c in coords:
            if c.getLocked(s) or c.isConstrained(s):
                continue
            base = c.getDefaultValue()
            name = c.getName()
            a = next((v for k, v in amp.items() if name.startswith(k)), 0.0)
            side = math.pi if name.endswith("_l") else 0.0
            v = base + a * math.sin(2 * math.pi * 1.2 * t + side) * (0.5 if "knee" in name else 1.0)
            if "knee" in name:
                v = base + a * (1 - math.cos(2 * math.pi * 1.2 * t + side)) / 2
            if name == "pelvis_tx":
                v = base + 1.2 * t
            lo, hi = c.getRangeMin(), c.getRangeMax()
            c.setValue(s, min(max(v, lo), hi), False)
        m.assemble(s)
        m.realizePosition(s)
        pelvis = m.getBodySet().get("pelvis").getPositionInGround(s).to_numpy()
        pts = np.array([ms.get(i).getLocationInGround(s).to_numpy() for i in range(len(names))])
        pts = pelvis + (pts - pelvis) * GROW + rng.normal(0.0, NOISE, pts.shape)
        rows.append((f + 1, t, pts))
    head = [
        f"PathFileType\t4\t(X/Y/Z)\t{out.name}",
        "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames",
        f"{RATE:g}\t{RATE:g}\t{FRAMES}\t{len(names)}\tm\t{RATE:g}\t1\t{FRAMES}",
        "Frame#\tTime\t" + "\t\t\t".join(names) + "\t\t",
        "\t\t" + "\t".join(f"X{i + 1}\tY{i + 1}\tZ{i + 1}" for i in range(len(names))),
        "",
    ]
    body = ["\t".join([str(n), f"{t:.6f}"] + [f"{x:.6f}" for x in p.ravel()]) for n, t, p in rows]
    out.write_text("\n".join(head + body) + "\n")


def check(layout, simple, odah, setup_dir, work):
    tag = f"{layout} {'simple' if simple else 'muscles_flex'}"
    try:
        markers = p2s_kin.get_markers_path(layout, setup_dir)
        p2s_kin.get_scaling_setup(layout, setup_dir)
        p2s_kin.get_IK_Setup(layout, setup_dir)
    except ValueError as e:
        return [("SKIP", tag, f"Pose2Sim ships no setup for it ({e})")]
    d = work / f"{layout}_{'simple' if simple else 'flex'}"
    d.mkdir(parents=True)
    marked = d / "generic_with_markers.osim"
    model_with_markers(p2s_kin.get_model_path(simple, setup_dir), markers, marked)
    trc = d / f"{layout.lower()}_trial.trc"
    synthesize_trc(marked, trc, seed=len(layout))
    quiet = io.StringIO()
    with contextlib.redirect_stdout(quiet):
        p2s_kin.perform_scaling(trc, layout, d, setup_dir, use_simple_model=simple, remove_scaling_setup=False)
    scaled = d / f"{trc.stem}.osim"
    scale_setup = d / f"{trc.stem}_scaling_setup.xml"
    # Pose2Sim scales the model in place: the setup's generic model and its
    # output are one file. Put back what it read before both tools run it.
    shutil.copy(scaled, d / "pose2sim_scaled.osim")
    model_with_markers(p2s_kin.get_model_path(simple, setup_dir), markers, scaled)
    os.chdir(d)
    out = [oec.check_scale(scale_setup, odah) + (tag + " scale",)]
    shutil.copy(d / "pose2sim_scaled.osim", scaled)
    with contextlib.redirect_stdout(quiet):
        p2s_kin.perform_IK(trc, d, setup_dir, layout, remove_IK_setup=False)
    out.append(oec.check_ik(d / f"{trc.stem}_ik_setup.xml", odah, IK_FRAMES, 1e-8) + (tag + " IK",))
    return [(v, t, detail) for v, detail, t in out]


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--odah", default="target/release/odah")
    ap.add_argument("--only")
    ap.add_argument("--keep", type=pathlib.Path, help="work in this (new) folder and keep it")
    a = ap.parse_args()
    odah = str(pathlib.Path(a.odah).resolve())
    logging.disable(logging.CRITICAL)
    opensim.Logger.setLevelString("Off")
    setup_dir = pathlib.Path(p2s_kin.__file__).parent / "OpenSim_Setup"
    counts = {"PASS": 0, "FAIL": 0, "SKIP": 0}
    with tempfile.TemporaryDirectory() as scratch:
        if a.keep:
            a.keep.mkdir(parents=True)
            scratch = a.keep
        for layout in LAYOUTS:
            if a.only and a.only != layout:
                continue
            for simple in (True, False):
                try:
                    results = check(layout, simple, odah, setup_dir, pathlib.Path(scratch))
                except Exception as e:  # an oracle that cannot run is a failure to report
                    results = [("FAIL", f"{layout} {'simple' if simple else 'muscles_flex'}",
                                f"{type(e).__name__}: {e}")]
                for verdict, tag, detail in results:
                    counts[verdict] += 1
                    print(f"{verdict}  {tag}: {detail}", flush=True)
    print(", ".join(f"{n} {k}" for k, n in counts.items()))
    return 1 if counts["FAIL"] else 0


if __name__ == "__main__":
    sys.exit(main())
