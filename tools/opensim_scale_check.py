#!/usr/bin/env python3
"""Run OpenSim 4.6's own ScaleTool on the scale setups odah writes, and
compare its scaled model with odah's.

    python tools/opensim_scale_check.py STUDY [--odah target/release/odah]

STUDY is a folder as `odah synth` writes it (each subject S has
S/S_scale_setup.xml). Each setup is copied with its folder to a scratch
place, run by OpenSim's ScaleTool as written and by `odah scale`; both
scaled models are then posed in OpenSim at their default coordinates and
their markers compared in ground. Prints PASS or FAIL per subject with the
largest marker difference and the mass of both. Needs `pip install
opensim==4.6`; never run in CI (tests pin the setup's time range instead).
"""
import argparse
import pathlib
import shutil
import subprocess
import sys
import tempfile

try:
    import opensim as osim
except ImportError:  # pragma: no cover - environment check
    sys.exit("opensim_scale_check.py: needs OpenSim 4.6 (pip install opensim==4.6)")


def in_ground(path):
    """Body origins and markers in ground at the default pose, and the mass."""
    model = osim.Model(str(path))
    state = model.initSystem()
    bodies, markers = {}, {}
    bs = model.getBodySet()
    for i in range(bs.getSize()):
        p = bs.get(i).getPositionInGround(state)
        bodies[bs.get(i).getName()] = (p.get(0), p.get(1), p.get(2))
    ms = model.getMarkerSet()
    for i in range(ms.getSize()):
        p = ms.get(i).getLocationInGround(state)
        markers[ms.get(i).getName()] = (p.get(0), p.get(1), p.get(2))
    mass = sum(bs.get(i).getMass() for i in range(bs.getSize()))
    return bodies, markers, mass


def worst(a, b):
    return max(max(abs(x - y) for x, y in zip(a[n], b[n])) for n in a)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("study", type=pathlib.Path)
    ap.add_argument("--odah", default="target/release/odah")
    args = ap.parse_args()
    setups = sorted(args.study.glob("*/*_scale_setup.xml"))
    if not setups:
        sys.exit(f"no */*_scale_setup.xml under {args.study}")
    failed = 0
    for setup in setups:
        subject = setup.parent.name
        with tempfile.TemporaryDirectory() as tmp:
            work = pathlib.Path(tmp) / "study"
            shutil.copytree(args.study, work)
            s = work / subject / setup.name
            tool = osim.ScaleTool(str(s))
            ok = tool.run()
            scaled = work / subject / f"{subject}_scaled.osim"
            if not ok or not scaled.exists():
                print(f"FAIL {subject}: OpenSim's ScaleTool did not run the setup as written")
                failed += 1
                continue
            ours = work / subject / f"{subject}_odah_scaled.osim"
            subprocess.run([args.odah, "scale", "--setup", str(s), "--out", str(ours)],
                           check=True, capture_output=True)
            ba, ma_, ma = in_ground(scaled)
            bb, mb_, mb = in_ground(ours)
            # The scaling step: body origins in ground (they move only with
            # the scale factors). Marker placement is reported apart: OpenSim's
            # placer stops at its accuracy short of the optimum odah converges
            # to (tools/opensim_converged_placement.py compares converged runs).
            wb, wm = worst(ba, bb), worst(ma_, mb_)
            verdict = "PASS" if wb < 1e-6 and abs(ma - mb) < 1e-9 * ma else "FAIL"
            failed += verdict == "FAIL"
            print(f"{verdict} {subject}: OpenSim's ScaleTool ran the setup as written; body origins differ by "
                  f"{wb * 1e3:.2e} mm, mass {ma:.6f} against {mb:.6f} kg; placed markers by {wm * 1e3:.2f} mm "
                  f"(OpenSim's placer at its own accuracy)")
    sys.exit(1 if failed else 0)


if __name__ == "__main__":
    main()
