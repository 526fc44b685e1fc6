#!/usr/bin/env python3
"""Reference forward kinematics from the real OpenSim (PyPI `opensim==4.6`).

Writes tests/data/opensim_fk_<name>.json for tests/opensim_fk.rs: for each model,
N seeded random configurations (independent coordinates uniform in their range, huge
ranges cut to +-pi rad / +-1 m; locked coordinates get random values too,
which OpenSim ignores -- "q_set" is what was set, "q" what OpenSim holds;
coupled coordinates set through OpenSim's own coupler function and scale
factor, then checked against the constraint error Simbody reports), and
for each configuration every coordinate value, every body origin in ground,
every marker in ground and every joint centre (child frame origin) in ground,
all with repr() precision.

Usage:
    python -m venv venv && venv/bin/pip install opensim==4.6
    venv/bin/python tools/opensim_fk_reference.py [--fixtures DIR] [-n 100]
DIR defaults to $ODAH_FIXTURES or ../shared/fixtures next to the repository.
"""
import argparse
import json
import math
import os
import random
import sys

import opensim as osim

osim.Logger.removeFileSink()
osim.Logger.setLevelString("error")

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)


def vec3(v):
    return [v.get(0), v.get(1), v.get(2)]


def reference(path, n, seed, with_joints):
    model = osim.Model(path)
    state = model.initSystem()
    cs = model.getCoordinateSet()
    coords = [cs.get(i) for i in range(cs.getSize())]
    names = [c.getName() for c in coords]
    couplers = []
    for i in range(model.getConstraintSet().getSize()):
        c = model.getConstraintSet().get(i)
        cc = osim.CoordinateCouplerConstraint.safeDownCast(c)
        if cc is None or not cc.isEnforced(state):
            continue
        ind = cc.getIndependentCoordinateNames()
        couplers.append((ind.get(0), cc.getDependentCoordinateName(), cc.getFunction(),
                         osim.PropertyHelper.getValueDouble(cc.getPropertyByName("scale_factor"))))
    dependents = {d for _, d, _, _ in couplers}
    rng = random.Random(seed)
    bodies = [b for b in model.getBodySet()]
    markers = [m for m in model.getMarkerSet()]
    joints = [j for j in model.getJointSet()]
    out = {
        "model": os.path.basename(path),
        "opensim_version": osim.GetVersionAndDate(),
        "seed": seed,
        "coordinates": names,
        "bodies": [b.getName() for b in bodies],
        "markers": [m.getName() for m in markers],
        "joints": [j.getName() for j in joints] if with_joints else [],
        "configs": [],
    }
    max_qerr = 0.0
    for _ in range(n):
        values = {}
        for c in coords:
            if c.getName() in dependents:
                continue
            lo, hi = c.getRangeMin(), c.getRangeMax()
            cap = math.pi if c.getMotionType() != 2 else 1.0
            lo, hi = max(lo, -cap), min(hi, cap)
            values[c.getName()] = rng.uniform(lo, hi)
        # Couplers in dependency order (a chain settles after len() passes).
        for _ in range(max(1, len(couplers))):
            for ind, dep, fn, scale in couplers:
                if ind in values:
                    x = osim.Vector(1, values[ind])
                    values[dep] = scale * fn.calcValue(x)
        for c in coords:
            c.setValue(state, values[c.getName()], False)
        model.realizePosition(state)
        qerr = state.getQErr()
        for i in range(qerr.size()):
            max_qerr = max(max_qerr, abs(qerr.get(i)))
        cfg = {
            # What was set (locked coordinates too: OpenSim ignores those)...
            "q_set": [values[c.getName()] for c in coords],
            # ...and what OpenSim holds afterwards.
            "q": [c.getValue(state) for c in coords],
            "bodies": [vec3(b.getPositionInGround(state)) for b in bodies],
            "markers": [vec3(m.getLocationInGround(state)) for m in markers],
        }
        if with_joints:
            cfg["joints"] = [vec3(j.getChildFrame().getPositionInGround(state)) for j in joints]
        out["configs"].append(cfg)
    out["max_constraint_error"] = max_qerr
    return out


def function_samples(path):
    """Value and first derivative of every CustomJoint axis function and coupler
    function of the model, on a grid reaching past the data range (to pin
    down OpenSim's extrapolation)."""
    model = osim.Model(path)
    model.initSystem()
    xs = [-2.0 + 0.05 * i for i in range(81)] + [-1.0, 1.0, -0.6, 0.5]
    out = []

    def sample(label, fn):
        vals, ders = [], []
        for x in xs:
            v = osim.Vector(1, x)
            vals.append(fn.calcValue(v))
            d = osim.StdVectorInt()
            d.append(0)
            ders.append(fn.calcDerivative(d, v))
        out.append({"label": label, "type": fn.getConcreteClassName(), "x": xs, "value": vals, "derivative": ders})

    for j in model.getJointSet():
        cj = osim.CustomJoint.safeDownCast(j)
        if cj is None:
            continue
        st = cj.getSpatialTransform()
        for k in range(6):
            sample(f"{j.getName()}/{k}", st.getTransformAxis(k).get_function())
    for i in range(model.getConstraintSet().getSize()):
        cc = osim.CoordinateCouplerConstraint.safeDownCast(model.getConstraintSet().get(i))
        if cc is not None:
            sample(f"coupler/{cc.getName()}", cc.getFunction())
    return out


def check_written(directory):
    """Loads models written by odah's .osim writer (see the test
    write_models_for_opensim_check) and compares OpenSim's FK of them with the
    stored references: proves OpenSim 4.6 opens odah's output unchanged."""
    worst = 0.0
    for ref_name in sorted(os.listdir(os.path.join(REPO, "tests", "data"))):
        if not (ref_name.startswith("opensim_fk_") and ref_name.endswith(".json")):
            continue
        name = ref_name[len("opensim_fk_"):-len(".json")]
        path = os.path.join(directory, name + ".osim")
        if not os.path.exists(path):
            print(f"{name}: no written model, skipped")
            continue
        with open(os.path.join(REPO, "tests", "data", ref_name)) as f:
            ref = json.load(f)
        model = osim.Model(path)
        state = model.initSystem()
        cs = model.getCoordinateSet()
        err = 0.0
        for cfg in ref["configs"]:
            for cname, v in zip(ref["coordinates"], cfg["q"]):
                cs.get(cname).setValue(state, v, False)
            model.realizePosition(state)
            for bname, p in zip(ref["bodies"], cfg["bodies"]):
                got = vec3(model.getBodySet().get(bname).getPositionInGround(state))
                err = max(err, max(abs(a - b) for a, b in zip(got, p)))
            for mname, p in zip(ref["markers"], cfg["markers"]):
                got = vec3(model.getMarkerSet().get(mname).getLocationInGround(state))
                err = max(err, max(abs(a - b) for a, b in zip(got, p)))
        print(f"{name}: OpenSim FK of odah-written model vs reference: max diff {err:.3e} m over {len(ref['configs'])} configurations")
        worst = max(worst, err)
    # Tables odah wrote must load in OpenSim with the same values.
    data = os.path.join(REPO, "tests", "data")
    if os.path.exists(os.path.join(directory, "table.trc")):
        a = osim.TimeSeriesTableVec3(os.path.join(directory, "table.trc"))
        b = osim.TimeSeriesTableVec3(os.path.join(data, "opensim_written.trc"))
        same = a.getNumRows() == b.getNumRows() and all(
            (math.isnan(x) and math.isnan(y)) or x == y
            for i in range(a.getNumRows()) for j in range(a.getNumColumns()) for k in range(3)
            for x, y in [(a.getRowAtIndex(i)[j].get(k), b.getRowAtIndex(i)[j].get(k))])
        print(f"table.trc: OpenSim reads odah's TRC with identical values: {same}")
        worst = worst if same else 1.0
    for tab in ["table.sto", "ik.mot"]:
        p = os.path.join(directory, tab)
        if os.path.exists(p):
            t = osim.TimeSeriesTable(p)
            print(f"{tab}: OpenSim reads odah's table: {t.getNumRows()} rows x {t.getNumColumns()} columns")
    return worst


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--fixtures", default=os.environ.get("ODAH_FIXTURES", os.path.join(REPO, "..", "shared", "fixtures")))
    ap.add_argument("-n", type=int, default=100)
    ap.add_argument("--seed", type=int, default=20161)
    ap.add_argument("--check-written", metavar="DIR", help="only check models odah wrote into DIR")
    args = ap.parse_args()
    if args.check_written:
        worst = check_written(args.check_written)
        sys.exit(0 if worst <= 1e-9 else 1)
    raj = os.path.join(args.fixtures, "opensim", "rajagopal")
    todo = [
        ("all_joints", os.path.join(REPO, "tests", "data", "all_joints.osim"), True),
        ("v3_model", os.path.join(REPO, "tests", "data", "v3_model.osim"), True),
        ("pose2sim_simple", os.path.join(REPO, "tests", "data", "pose2sim", "Model_Pose2Sim_simple.osim"), True),
        ("rajagopal_generic", os.path.join(raj, "generic_unscaled.osim"), False),
        ("rajagopal_scaled", os.path.join(raj, "opensim-4.6", "subject_scaled_walk.osim"), False),
    ]
    fs = function_samples(todo[0][1])
    dst = os.path.join(REPO, "tests", "data", "opensim_functions.json")
    with open(dst, "w") as f:
        json.dump(fs, f, separators=(",", ":"))
    print(f"{dst}: {len(fs)} functions")
    for name, path, joints in todo:
        if not os.path.exists(path):
            sys.exit(f"model not found: {path}")
        ref = reference(path, args.n, args.seed, joints)
        dst = os.path.join(REPO, "tests", "data", f"opensim_fk_{name}.json")
        with open(dst, "w") as f:
            json.dump(ref, f, separators=(",", ":"))
        print(f"{dst}: {len(ref['configs'])} configurations, max constraint error {ref['max_constraint_error']:.2e}, {os.path.getsize(dst)} bytes")


if __name__ == "__main__":
    main()
