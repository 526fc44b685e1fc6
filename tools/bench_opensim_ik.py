#!/usr/bin/env python3
"""Baseline for `odah bench ik`: OpenSim 4.6's own InverseKinematicsTool.

Runs the IK setup with the given model, marker file and accuracy, writes the
.mot (so odah compares angles in the same run) and prints `s <seconds>` for the
tool's run() alone. Needs `pip install opensim==4.6` (never installed in CI).
"""
import argparse
import os
import time

import opensim as osim


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--setup", required=True)
    ap.add_argument("--model", required=True)
    ap.add_argument("--trc", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--accuracy", type=float, required=True)
    a = ap.parse_args()
    osim.Logger.removeFileSink()
    osim.Logger.setLevelString("error")
    out_dir = os.path.dirname(os.path.abspath(a.out))
    os.makedirs(out_dir, exist_ok=True)  # OpenSim 4.6 silently fails without it
    tool = osim.InverseKinematicsTool(os.path.abspath(a.setup))
    tool.set_model_file(os.path.abspath(a.model))
    tool.setMarkerDataFileName(os.path.abspath(a.trc))
    tool.setOutputMotionFileName(os.path.abspath(a.out))
    tool.setResultsDir(out_dir)
    tool.set_accuracy(a.accuracy)
    t = time.perf_counter()
    ok = tool.run()
    dt = time.perf_counter() - t
    if not ok or not os.path.exists(a.out):
        raise SystemExit("OpenSim IK failed")
    print("s", dt)


if __name__ == "__main__":
    main()
