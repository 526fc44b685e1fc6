#!/usr/bin/env python3
"""Converged reference for ScaleTool marker placement, from the real OpenSim 4.6.

OpenSim 4.6's MarkerPlacer::processModel solves one frame of inverse
kinematics (the static pose) and then moves every non-fixed model marker onto
its experimental position.  It never calls InverseKinematicsSolver::setAccuracy,
so the AssemblySolver default accuracy (1e-4) is used and the static-pose
solve stops well short of the optimum (the arm coordinates are tens of degrees
off).  This script re-runs MarkerPlacer::processModel step by step through the
Python API, identical except that setAccuracy(--accuracy) is called, and writes
the converged static pose, its objective and the placed markers as JSON.

The emulation, per step, exactly as MarkerPlacer::processModel does it:
  1. read the setup's static trial (marker_file), average it over the setup's
     time_range (clipped to the data) into one row at the range's start, in
     the model's length units;
  2. model.deleteUnusedMarkers(<the trial's marker names>);
  3. MarkersReference(<that row>, <IKTaskSet::createMarkerWeightSet weights>),
     no coordinate references, InverseKinematicsSolver(..., constraint weight
     inf), setAccuracy(accuracy) (skipped when accuracy is None: OpenSim's own
     behaviour), assemble() starting from the model's default pose at time t0;
  4. move each non-fixed marker with (non-NaN) data onto its averaged
     experimental position, expressed in the marker's parent frame.

The two steps are the fixture's two ScaleTool setups:
  step1  Scale/scale_setup_walk_scaleOnly.xml.  Pre-placement model: OpenSim's
         own ScaleTool run with the MarkerPlacer switched off (GenericModelMaker
         + ModelScaler on generic_unscaled.osim), written to a temporary file.
  step2  Scale/scale_setup_walk.xml.  Its model_file (subject_scaled_walk.osim)
         was, in OpenSim's run, the step-1 output, i.e. the fixture's
         opensim-4.6/subject_scaled_walk_step1_scaleOnly.osim; its ModelScaler
         has no scaling order, so placement is done on that model directly.

Self-check: the emulation is also run at accuracy None (OpenSim's default) and
its placed markers must equal OpenSim's own ScaleTool output
(opensim-4.6/subject_scaled_walk_step1_scaleOnly.osim, resp.
opensim-4.6/subject_scaled_walk.osim) within 1e-9 m; the script fails if not.

Output JSON (keys sorted, floats with repr precision):
  {"opensim_version": ..., "accuracy": ...,
   "step1"/"step2": {"setup": <setup path relative to the fixtures dir>,
       "objective": sum w |p_i(q) - m_i|^2 (m^2) over the applied IKTaskSet
                    markers at the averaged frame,
       "pose": {coordinate: value (rad or m), every coordinate},
       "markers": {marker: {"body": <base body of the parent frame>,
                            "location": [x, y, z] in the parent frame, as the
                            .osim stores it}, every marker of the placed model}}}

Nothing is written inside the fixtures dir (read-only shared data): the
fixtures are copied into a tempfile.mkdtemp() dir, OpenSim runs there, and the
dir is removed at the end.

Usage (PyPI `opensim==4.6`):
    python tools/opensim_converged_placement.py [--fixtures DIR]
        [--accuracy 1e-10] [--out tests/data/opensim_placement_converged.json]
DIR defaults to $ODAH_FIXTURES/opensim/rajagopal if ODAH_FIXTURES is set, else
../shared/fixtures/opensim/rajagopal next to the repository.
"""
import argparse
import json
import math
import os
import shutil
import sys
import tempfile

import opensim as osim

osim.Logger.removeFileSink()  # no opensim.log in the working directory
osim.Logger.setLevelString("error")

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)

STEPS = {
    "step1": {
        "setup": "Scale/scale_setup_walk_scaleOnly.xml",
        "model": None,  # OpenSim's ModelScaler output, made by prescale_step1()
        "opensim_output": "opensim-4.6/subject_scaled_walk_step1_scaleOnly.osim",
    },
    "step2": {
        "setup": "Scale/scale_setup_walk.xml",
        "model": "opensim-4.6/subject_scaled_walk_step1_scaleOnly.osim",
        "opensim_output": "opensim-4.6/subject_scaled_walk.osim",
    },
}
SELF_CHECK_TOL_M = 1e-9


def default_fixtures():
    env = os.environ.get("ODAH_FIXTURES")
    if env:
        return os.path.join(env, "opensim", "rajagopal")
    return os.path.join(os.path.dirname(REPO), "shared", "fixtures", "opensim", "rajagopal")


def copy_tree_writable(src, dst):
    """Copy a directory tree without its (read-only) permission bits."""
    for root, _dirs, files in os.walk(src):
        out = os.path.join(dst, os.path.relpath(root, src))
        os.makedirs(out, exist_ok=True)
        for f in files:
            shutil.copyfile(os.path.join(root, f), os.path.join(out, f))


def snapshot(d):
    """{relative path: (size, mtime_ns)} of every file under d."""
    snap = {}
    for root, _dirs, files in os.walk(d):
        for f in files:
            p = os.path.join(root, f)
            st = os.stat(p)
            snap[os.path.relpath(p, d)] = (st.st_size, st.st_mtime_ns)
    return snap


class Setup:
    """A ScaleTool setup file and the MarkerPlacer settings the emulation uses.
    The ScaleTool is kept alive: its getters return references into it."""

    def __init__(self, path):
        self.path = path
        self.dir = os.path.dirname(path)
        self.tool = osim.ScaleTool(path)
        mp = self.tool.getMarkerPlacer()
        assert mp.getApply(), f"{path}: MarkerPlacer not applied"
        self.marker_file = os.path.join(self.dir, str(mp.getMarkerFileName()))
        tr = mp.getTimeRange()
        self.time_range = (tr.get(0), tr.get(1))
        # Parts of MarkerPlacer::processModel the emulation leaves out must be
        # unused by the setup.
        assert str(mp.getCoordinateFileName()).strip() in ("", "Unassigned"), \
            f"{path}: coordinate_file is set; not emulated"
        assert mp.getMoveModelMarkers(), f"{path}: move_model_markers is off"
        assert mp.getMaxMarkerMovement() < 0, f"{path}: max_marker_movement set; not emulated"
        tasks = mp.getIKTaskSet()
        for i in range(tasks.getSize()):
            t = tasks.get(i)
            assert osim.IKCoordinateTask.safeDownCast(t) is None or not t.getApply(), \
                f"{path}: applied IKCoordinateTask {t.getName()}; not emulated"
        # IKTaskSet::createMarkerWeightSet: one MarkerWeight per applied IKMarkerTask.
        self.weight_set = osim.SetMarkerWeights()
        tasks.createMarkerWeightSet(self.weight_set)
        self.weights = {self.weight_set.get(i).getName(): self.weight_set.get(i).getWeight()
                        for i in range(self.weight_set.getSize())}

    def averaged_static(self, model):
        """MarkerPlacer's static-pose table: the trial averaged over the time
        range (clipped to the data), one row at the range's start, in model
        length units.  Returns (table, {marker: (x, y, z)}, t0)."""
        t = osim.TimeSeriesTableVec3(self.marker_file)
        times = t.getIndependentColumn()
        t0 = max(self.time_range[0], times[0])
        t1 = min(self.time_range[1], times[len(times) - 1])
        avg = t.averageRow(t0, t1)
        f = osim.Units(t.getTableMetaDataAsString("Units")).convertTo(model.getLengthUnits())
        labels = t.getColumnLabels()
        row = osim.RowVectorVec3(avg.ncol())
        exp = {}
        for i in range(avg.ncol()):
            v = avg[i]
            row[i] = osim.Vec3(v[0] * f, v[1] * f, v[2] * f)
            exp[labels[i]] = (row[i][0], row[i][1], row[i][2])
        out = osim.TimeSeriesTableVec3()
        out.setColumnLabels(labels)
        out.appendRow(t0, row)
        out.addTableMetaDataString("Units", model.getLengthUnits().getAbbreviation())
        return out, exp, t0


def prescale_step1(setup_path, tmp):
    """OpenSim's ScaleTool with the MarkerPlacer off: the step-1 model after
    GenericModelMaker + ModelScaler, before marker placement."""
    tool = osim.ScaleTool(setup_path)
    tool.getMarkerPlacer().setApply(False)
    out = os.path.join(tmp, "step1_prescaled.osim")
    tool.getModelScaler().setOutputModelFileName(out)
    tool.getModelScaler().setOutputScaleFileName(os.path.join(tmp, "step1_scaleset.xml"))
    # OpenSim 4.6's ScaleTool::run() returns false whenever the MarkerPlacer is
    # off, after the ModelScaler has written its model: judge by the file.
    tool.run()
    if not os.path.isfile(out):
        sys.exit(f"ScaleTool (ModelScaler only) wrote no model for {setup_path}")
    return out


def finite(v):
    return not any(math.isnan(x) for x in v)


def place(setup, model_path, accuracy):
    """Emulated MarkerPlacer::processModel.  Returns (objective, solver's own
    objective, pose, markers, number of markers moved, markers in use)."""
    model = osim.Model(model_path)
    table, exp, t0 = setup.averaged_static(model)
    names = osim.ArrayStr()
    for n in exp:
        names.append(n)
    model.deleteUnusedMarkers(names)
    s = model.initSystem()
    s.setTime(t0)
    mref = osim.MarkersReference(table, setup.weight_set)
    ik = osim.InverseKinematicsSolver(model, mref, osim.SimTKArrayCoordinateReference(),
                                      float("inf"))
    if accuracy is not None:
        ik.setAccuracy(accuracy)
    ik.assemble(s)
    model.realizePosition(s)

    # Objective at the solved pose, over the applied IKTaskSet markers with data.
    ms = model.updMarkerSet()
    obj = 0.0
    for name, w in setup.weights.items():
        if w <= 0 or name not in exp or not ms.contains(name) or not finite(exp[name]):
            continue
        p = ms.get(name).getLocationInGround(s)
        obj += w * sum((p[k] - exp[name][k]) ** 2 for k in range(3))
    # The solver's own view, as a cross-check.
    nm = ik.getNumMarkersInUse()
    sq = osim.SimTKArrayDouble(nm, 0.0)
    ik.computeCurrentSquaredMarkerErrors(sq)
    obj_solver = sum(setup.weights[ik.getMarkerNameForIndex(i)] * sq.getElt(i) for i in range(nm))

    cs = model.getCoordinateSet()
    pose = {cs.get(i).getName(): cs.get(i).getValue(s) for i in range(cs.getSize())}

    # MarkerPlacer::moveModelMarkersToPose.
    moved = 0
    for i in range(ms.getSize()):
        m = ms.get(i)
        if m.get_fixed() or m.getName() not in exp or not finite(exp[m.getName()]):
            continue
        loc = model.getGround().findStationLocationInAnotherFrame(
            s, osim.Vec3(*exp[m.getName()]), m.getParentFrame())
        m.set_location(loc)
        moved += 1
    return obj, obj_solver, pose, markers_of(model), moved, nm


def markers_of(model):
    """{marker: {"body", "location", "frame_class"}}; "frame_class" is the
    parent frame's concrete class (dropped before the JSON is written)."""
    out = {}
    ms = model.getMarkerSet()
    for i in range(ms.getSize()):
        m = ms.get(i)
        pf = m.getParentFrame()
        loc = m.get_location()
        out[m.getName()] = {
            "body": pf.findBaseFrame().getName(),
            "location": [float(loc[0]), float(loc[1]), float(loc[2])],
            "frame_class": pf.getConcreteClassName(),
        }
    return out


def self_check(markers, reference_path):
    """Max distance (m) between the placed markers and an .osim's markers;
    marker names and bodies must agree."""
    ref = markers_of(osim.Model(reference_path))
    assert set(markers) == set(ref), \
        f"marker sets differ: {sorted(set(markers) ^ set(ref))}"
    worst, worst_name = 0.0, None
    for n, m in markers.items():
        assert m["body"] == ref[n]["body"], f"{n}: body {m['body']} vs {ref[n]['body']}"
        d = math.sqrt(sum((a - b) ** 2 for a, b in zip(m["location"], ref[n]["location"])))
        if d >= worst:
            worst, worst_name = d, n
    return worst, worst_name, len(ref)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--fixtures", default=default_fixtures(),
                    help="Rajagopal fixture dir (default: %(default)s)")
    ap.add_argument("--accuracy", type=float, default=1e-10,
                    help="InverseKinematicsSolver accuracy (default: %(default)g)")
    ap.add_argument("--out", default=os.path.join(REPO, "tests", "data",
                                                  "opensim_placement_converged.json"))
    args = ap.parse_args()
    fixtures = os.path.abspath(args.fixtures)
    if not os.path.isfile(os.path.join(fixtures, STEPS["step1"]["setup"])):
        sys.exit(f"no Rajagopal fixtures in {fixtures}")

    before = snapshot(fixtures)
    tmp = tempfile.mkdtemp(prefix="opensim_placement_")
    result = {"opensim_version": osim.GetVersionAndDate(), "accuracy": args.accuracy}
    checks = []
    try:
        work = os.path.join(tmp, "rajagopal")
        copy_tree_writable(fixtures, work)
        for step, spec in STEPS.items():
            setup = Setup(os.path.join(work, spec["setup"]))
            model_path = (prescale_step1(setup.path, tmp) if spec["model"] is None
                          else os.path.join(work, spec["model"]))

            # Self-check: OpenSim's default accuracy reproduces OpenSim's output.
            obj_d, _, _, mk_d, _, _ = place(setup, model_path, None)
            err, err_name, n_ref = self_check(mk_d, os.path.join(work, spec["opensim_output"]))
            ok = err <= SELF_CHECK_TOL_M
            checks.append(ok)
            print(f"{step}: self-check, accuracy default vs {spec['opensim_output']}: "
                  f"{n_ref} markers, max |d| {err:.3e} m ({err_name}) -> "
                  f"{'ok' if ok else 'FAILED'} (tol {SELF_CHECK_TOL_M:g} m); "
                  f"objective at OpenSim's pose {obj_d:.6f} m^2")

            obj, obj_solver, pose, markers, moved, n_used = place(setup, model_path, args.accuracy)
            assert abs(obj - obj_solver) <= 1e-12 * max(1.0, obj), (obj, obj_solver)
            offset = sorted(n for n, m in markers.items() if m["frame_class"] != "Body")
            for m in markers.values():
                del m["frame_class"]
            print(f"{step}: {spec['setup']}, accuracy {args.accuracy:g}: objective "
                  f"{obj:.6f} m^2 (solver's own {obj_solver:.6f}), {n_used} markers in use, "
                  f"{moved} of {len(markers)} markers moved, {len(pose)} coordinates"
                  + (f"; markers on non-Body frames: {offset}" if offset else
                     "; all markers on bodies"))
            result[step] = {"setup": spec["setup"], "objective": obj,
                            "pose": pose, "markers": markers}
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    assert snapshot(fixtures) == before, "the fixtures dir changed"
    if not all(checks):
        sys.exit("self-check failed: the emulation does not reproduce OpenSim's MarkerPlacer")

    for v in [result["accuracy"]] + [x for st in STEPS for x in
                                     [result[st]["objective"], *result[st]["pose"].values(),
                                      *(c for m in result[st]["markers"].values()
                                        for c in m["location"])]]:
        assert isinstance(v, float) and math.isfinite(v), v
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    with open(args.out, "w") as f:
        json.dump(result, f, indent=1, sort_keys=True, allow_nan=False)
        f.write("\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
