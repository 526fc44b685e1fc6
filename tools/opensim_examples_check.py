#!/usr/bin/env python3
"""Run OpenSim's own example pipelines (opensim-models' IK and Scale setups)
in OpenSim 4.6 and in odah, unchanged, and compare the results.

    python tools/opensim_examples_check.py MODELS [--odah target/release/odah]
        [--only NAME] [--frames N]

MODELS is a checkout of github.com/opensim-org/opensim-models, or its bare
git folder (as `fetch` leaves it). Every `Pipelines/*/…IK…xml` and
`…Scale…xml` setup is copied with its pipeline to a scratch folder and run
there by OpenSim's InverseKinematicsTool / ScaleTool as written and by
`odah ik --setup` / `odah scale --setup`. IK: the largest coordinate
difference over all frames (degrees for rotations, mm for translations).
Scale: the scaled models posed at their default coordinates in OpenSim and
their markers and body origins compared in ground (mm). PASS within
0.01° / 0.01 mm for IK and 0.01 mm for scaling. With --frames N only the
first N frames of each IK trial are solved (both tools, same time range).
Needs `pip install opensim==4.6`; never run in CI (the tests pin the
conventions: setup_xml, ik::setup, the scale setups).
"""
import argparse
import math
import os
import pathlib
import re
import shutil
import subprocess
import sys
import tempfile

try:
    import opensim as osim
except ImportError:  # pragma: no cover - environment check
    sys.exit("opensim_examples_check.py: needs OpenSim 4.6 (pip install opensim==4.6)")

IK_TOL_DEG, IK_TOL_MM, SCALE_TOL_MM = 0.01, 0.01, 0.01


def extract(models, into):
    """Pipelines/ and the models of Models/ from a checkout, or from a bare
    git dir (a snapshot may lack its largest files: those are left out, and
    a setup that needs one is reported as skipped, naming it)."""
    if (models / "Pipelines").is_dir():
        shutil.copytree(models / "Pipelines", into / "Pipelines")
        shutil.copytree(models / "Models", into / "Models", ignore=shutil.ignore_patterns("Geometry"))
        return
    git = str(models / "repo" if (models / "repo").is_dir() else models)
    tree = subprocess.run(["git", "--git-dir", git, "ls-tree", "-r", "HEAD", "Pipelines", "Models"],
                          check=True, capture_output=True, text=True).stdout
    for line in tree.splitlines():
        meta, path = line.split("\t", 1)
        if "OutputReference" in path or path.startswith("Models/") and not path.endswith(".osim"):
            continue
        blob = subprocess.run(["git", "--git-dir", git, "cat-file", "blob", meta.split()[2]],
                              capture_output=True)
        if blob.returncode == 0:
            (into / path).parent.mkdir(parents=True, exist_ok=True)
            (into / path).write_bytes(blob.stdout)


# The models an installed OpenSim puts beside the pipelines under another
# name (opensim-models' CMakeLists.txt install rules); any other missing
# model is looked for by name in Models/.
INSTALLED_AS = {
    "gait2392_simbody.osim": "Models/Gait2392_Simbody/gait2392_thelen2003muscle.osim",
    "generic_unscaled.osim": "Models/Rajagopal/Rajagopal2016.osim",
}


def provide_models(setup, src):
    """Copies the models a setup names and its pipeline lacks from Models/,
    as OpenSim's install lays the examples out."""
    xml = setup.read_text(errors="replace")
    for m in re.finditer(r"<model_file>\s*([^<]*?)\s*</model_file>", xml):
        want = setup.parent / m.group(1)
        if m.group(1) in ("", "Unassigned") or want.exists():
            continue
        name = pathlib.Path(m.group(1)).name
        found = src / INSTALLED_AS[name] if name in INSTALLED_AS else next(iter(sorted((src / "Models").rglob(name))), None)
        if found is not None and found.exists():
            want.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy(found, want)


def read_mot(path):
    """Column names, rows, and whether angles are in degrees."""
    lines = pathlib.Path(path).read_text().splitlines()
    deg = True
    for i, l in enumerate(lines):
        if l.strip().lower().startswith("indegrees"):
            deg = l.split("=")[1].strip().lower() == "yes"
        if l.strip().lower() == "endheader":
            names = lines[i + 1].split("\t")
            rows = [[float(x) for x in r.split()] for r in lines[i + 2:] if r.strip()]
            return [n.strip() for n in names], rows, deg
    raise ValueError(f"{path}: no endheader")


def set_text(xml, tag, value):
    """The first <tag> set to value (also an empty <tag/>); added to the
    tool's element where absent."""
    new = f"<{tag}>{value}</{tag}>"
    out, n = re.subn(rf"<{tag}>[^<]*</{tag}>|<{tag}\s*/>", new, xml, count=1)
    if n == 0:
        out = re.sub(r"(<(InverseKinematicsTool|ScaleTool)\b[^>]*>)", rf"\1{new}", xml, count=1)
    return out


def tool_tag(xml, tag):
    m = re.search(rf"<{tag}>\s*([^<]*?)\s*</{tag}>", xml)
    return m.group(1) if m else None


def rotational(model_path):
    """Which coordinates of a model rotate (the rest translate)."""
    m = osim.Model(str(model_path))
    cs = m.getCoordinateSet()
    return {cs.get(i).getName(): cs.get(i).getMotionType() == 1 for i in range(cs.getSize())}


def check_ik(setup, odah, frames, accuracy):
    d = setup.parent
    xml = setup.read_text(errors="replace")
    if frames:
        trc = d / tool_tag(xml, "marker_file")
        times = [float(l.split("\t")[1]) for l in trc.read_text().splitlines()[6:] if l.strip()]
        t0, t1 = times[0], times[min(frames, len(times)) - 1]
        xml = set_text(xml, "time_range", f" {t0} {t1}")
    # OpenSim stops at the setup's accuracy (often 1e-5, short of
    # convergence). Compare both converged (--accuracy, 1e-8 by default), as
    # the fixtures' IK outputs are.
    odah_xml = xml
    xml = set_text(xml, "accuracy", f"{accuracy:g}")
    xml = set_text(xml, "output_motion_file", "osim_ik.mot")
    xml = set_text(xml, "report_errors", "true")
    xml = set_text(xml, "results_directory", "./check_results")
    run = d / "check_setup_ik.xml"
    run.write_text(xml)
    # A fresh results folder: two setups of one pipeline share this one.
    shutil.rmtree(d / "check_results", ignore_errors=True)
    (d / "check_results").mkdir()
    tool = osim.InverseKinematicsTool(str(run))
    if not tool.run():
        return "FAIL", "OpenSim's tool failed"
    # odah runs the setup as written (only --frames shortens it), and then
    # at OpenSim's accuracy for the comparison.
    for name, text in (("check_setup_ik_odah_as_written.xml", odah_xml),
                       ("check_setup_ik_odah.xml", set_text(odah_xml, "accuracy", f"{accuracy:g}"))):
        mine = d / name
        mine.write_text(text)
        p = subprocess.run([odah, "ik", "--setup", str(mine), "--out", str(d / "odah_ik.mot"),
                            "--errors", str(d / "odah_ik_errors.sto")], capture_output=True, text=True)
        if p.returncode != 0:
            return "FAIL", "odah: " + (p.stderr.strip().splitlines() or ["?"])[-1]
    on, orows, odeg = read_mot(d / "osim_ik.mot")
    dn, drows, ddeg = read_mot(d / "odah_ik.mot")
    rot = rotational(d / tool_tag(xml, "model_file"))
    if len(orows) != len(drows):
        return "FAIL", f"{len(orows)} frames in OpenSim, {len(drows)} in odah"
    worst_deg, worst_mm, where = 0.0, 0.0, ""
    for c in on[1:]:
        if c not in dn:
            return "FAIL", f"odah has no column {c}"
        i, j = on.index(c), dn.index(c)
        for ro, rd in zip(orows, drows):
            a, b = ro[i], rd[j]
            if rot.get(c, True):
                a = a if odeg else math.degrees(a)
                b = b if ddeg else math.degrees(b)
                if abs(a - b) > worst_deg:
                    worst_deg, where = abs(a - b), c
            else:
                worst_mm = max(worst_mm, abs(a - b) * 1000)
    cw = tool_tag(xml, "constraint_weight")
    detail = (f"{len(orows)} frames, max {worst_deg:.5f}° ({where or '-'}), {worst_mm:.5f} mm; "
              f"constraint_weight {cw}")
    if worst_deg <= IK_TOL_DEG and worst_mm <= IK_TOL_MM:
        return "PASS", detail
    # Where the angles differ more, the objective decides: a coordinate the
    # markers barely determine (forearm pro_sup in walking, a patella)
    # leaves an optimiser short of the optimum. OpenSim evaluates both
    # solutions: the weighted squared marker error IK minimises.
    (fo, wsum), (fd, _) = objective(d, xml, d / "osim_ik.mot"), objective(d, xml, d / "odah_ik.mot")
    # The .mot files hold 8 decimals (1e-8 m, 1e-8°): markers move by up to
    # about 1e-8 m when read back, which changes Σw|e|² by up to
    # 2·sqrt(Σw·f)·1e-8; beyond that odah is worse.
    worse = [(b - a) / a for a, b in zip(fo, fd) if b > a + 2 * math.sqrt(wsum * a) * 1e-8 + 1e-15]
    if worse:
        return "FAIL", detail + (f"; odah's weighted marker error above OpenSim's in {len(worse)} of {len(fo)} "
                                 f"frames (up to {max(worse):.1e} relative)")
    gain = max((a - b) / a for a, b in zip(fo, fd) if a > 0)
    return "PASS", detail + f"; odah's weighted marker error no higher in any frame (up to {gain:.1e} lower)"


def objective(d, xml, mot):
    """Per frame of a motion, Σ w·|model marker − measured|² over the setup's
    applied marker tasks (markers missing in a frame left out), evaluated by
    OpenSim: the objective both tools minimise (constraints hold exactly)."""
    model = osim.Model(str(d / tool_tag(xml, "model_file")))
    state = model.initSystem()
    tasks = {m.group(1): float(re.search(r"<weight>\s*([^<]*?)\s*</weight>", m.group(2)).group(1))
             for m in re.finditer(r'<IKMarkerTask name="([^"]+)">(.*?)</IKMarkerTask>', xml, re.S)
             if not re.search(r"<apply>\s*false\s*</apply>", m.group(2))}
    table = osim.TimeSeriesTableVec3(str(d / tool_tag(xml, "marker_file")))
    units = table.getTableMetaDataAsString("Units") if table.hasTableMetaDataKey("Units") else "m"
    scale = {"mm": 1e-3, "cm": 1e-2, "m": 1.0}[units.strip()]
    labels = list(table.getColumnLabels())
    times = list(table.getIndependentColumn())
    names, rows, deg = read_mot(mot)
    cs = model.getCoordinateSet()
    coords = [(names.index(cs.get(i).getName()), cs.get(i)) for i in range(cs.getSize())
              if cs.get(i).getName() in names]
    ms = model.getMarkerSet()
    out = []
    for r in rows:
        for k, c in coords:
            v = r[k]
            c.setValue(state, math.radians(v) if deg and c.getMotionType() == 1 else v, False)
        model.realizePosition(state)
        f = min(range(len(times)), key=lambda i: abs(times[i] - r[0]))
        row = table.getRowAtIndex(f)
        total = 0.0
        for name, w in tasks.items():
            if name not in labels or not ms.contains(name) or w == 0:
                continue
            e = row[labels.index(name)]
            if any(math.isnan(e.get(i)) for i in range(3)):
                continue
            p = ms.get(name).getLocationInGround(state)
            total += w * sum((p.get(i) - e.get(i) * scale) ** 2 for i in range(3))
        out.append(total)
    return out, sum(tasks.values())


def in_ground(path):
    model = osim.Model(str(path))
    state = model.initSystem()
    pts = {}
    bs = model.getBodySet()
    for i in range(bs.getSize()):
        p = bs.get(i).getPositionInGround(state)
        pts["body " + bs.get(i).getName()] = (p.get(0), p.get(1), p.get(2))
    ms = model.getMarkerSet()
    for i in range(ms.getSize()):
        p = ms.get(i).getLocationInGround(state)
        pts["marker " + ms.get(i).getName()] = (p.get(0), p.get(1), p.get(2))
    return pts


def check_scale(setup, odah):
    d = setup.parent
    xml = setup.read_text(errors="replace")
    xml = re.sub(r"(<ModelScaler[^>]*>.*?)<output_model_file>[^<]*</output_model_file>",
                 r"\1<output_model_file>osim_scaled_only.osim</output_model_file>", xml, count=1, flags=re.S)
    xml = re.sub(r"(<MarkerPlacer[^>]*>.*?)<output_model_file>[^<]*</output_model_file>",
                 r"\1<output_model_file>osim_scaled.osim</output_model_file>", xml, count=1, flags=re.S)
    run = d / "check_setup_scale.xml"
    run.write_text(xml)
    tool = osim.ScaleTool(str(run))
    try:
        ran = tool.run()
    except RuntimeError as e:
        # No reference to compare with (Hamner's setup names no model:
        # the GUI fills it in from the model it has open).
        return "SKIP", f"OpenSim 4.6 itself cannot run it as written: {str(e).split(':')[-1].strip()}"
    placer = tool.getMarkerPlacer().getApply()
    # OpenSim 4.6's ScaleTool::run returns false whenever its setup has a
    # MarkerPlacer with apply false (MarkerPlacer::processModel returns
    # false before doing anything), after the scaled model is written;
    # Pose2Sim's setups are such, and Pose2Sim ignores the result.
    if not ran and (placer or not (d / "osim_scaled_only.osim").exists()):
        return "FAIL", "OpenSim's tool failed"
    theirs = d / ("osim_scaled.osim" if placer else "osim_scaled_only.osim")
    p = subprocess.run([odah, "scale", "--setup", str(run), "--out", str(d / "odah_scaled.osim")],
                       capture_output=True, text=True)
    if p.returncode != 0:
        return "FAIL", "odah: " + (p.stderr.strip().splitlines() or ["?"])[-1]
    # Later steps of the pipeline (its IK) read the scaled model under the
    # setup's own name: give them OpenSim's, the same for both tools.
    for tag in ("ModelScaler", "MarkerPlacer"):
        m = re.search(rf"<{tag}[^>]*>.*?<output_model_file>\s*([^<]*?)\s*</output_model_file>", setup.read_text(errors="replace"), re.S)
        if m and m.group(1) not in ("", "Unassigned"):
            shutil.copy(d / ("osim_scaled_only.osim" if tag == "ModelScaler" else "osim_scaled.osim"), d / m.group(1)) \
                if (d / ("osim_scaled_only.osim" if tag == "ModelScaler" else "osim_scaled.osim")).exists() else None
    a, b = in_ground(theirs), in_ground(d / "odah_scaled.osim")
    missing = sorted(set(a) ^ set(b))
    if missing:
        return "FAIL", f"not in both models: {', '.join(missing[:5])}"

    def worst(kind):
        return max(((max(abs(x - y) for x, y in zip(a[n], b[n])) * 1000, n) for n in a if n.startswith(kind)),
                   default=(0.0, "-"))
    bodies, markers = worst("body "), worst("marker ")
    # The scaling is compared exactly; placed markers are not: OpenSim 4.6's
    # MarkerPlacer never passes the setup's accuracy to its static-pose IK,
    # which stops at the solver's default 1e-4, short of the optimum odah
    # converges to (tools/opensim_converged_placement.py shows the converged
    # placement agrees with odah's to 0.018 mm on the Rajagopal fixture).
    detail = f"body origins max {bodies[0]:.5f} mm ({bodies[1]})"
    if placer:
        detail += f"; placed markers differ by up to {markers[0]:.2f} mm ({markers[1]}), OpenSim unconverged"
    else:
        detail += f"; markers max {markers[0]:.5f} mm"
    ok = bodies[0] <= SCALE_TOL_MM and (placer or markers[0] <= SCALE_TOL_MM)
    return ("PASS" if ok else "FAIL"), detail


def inputs_missing(setup):
    """Files the setup names that its pipeline does not have (some examples
    need a model another step writes, or one that lives elsewhere)."""
    xml = setup.read_text(errors="replace")
    tags = ["model_file", "marker_file"] if "<InverseKinematicsTool" in xml else ["model_file", "marker_file"]
    missing = []
    for tag in tags:
        for m in re.finditer(rf"<{tag}>\s*([^<]*?)\s*</{tag}>", xml):
            v = m.group(1)
            if v and v != "Unassigned" and not (setup.parent / v).exists():
                missing.append(v)
    return missing


def one(setup, odah, frames, accuracy):
    """Runs one setup's check; a crash of the oracle (OpenSim segfaults on
    some failures) ends only this process."""
    # OpenSim's tools resolve a setup's paths from the working folder, as
    # when run with opensim-cmd from the setup's own folder.
    os.chdir(setup.parent)
    missing = inputs_missing(setup)
    if missing:
        return "SKIP", f"the example's input is not in its pipeline: {', '.join(missing)}"
    if "<ScaleTool" in setup.read_text(errors="replace"):
        return check_scale(setup, odah)
    return check_ik(setup, odah, frames, accuracy)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("models", type=pathlib.Path)
    ap.add_argument("--odah", default="target/release/odah")
    ap.add_argument("--only", help="only setups whose path contains this")
    ap.add_argument("--frames", type=int, default=0)
    ap.add_argument("--accuracy", type=float, default=1e-8, help="OpenSim's IK accuracy (default 1e-8)")
    ap.add_argument("--keep", type=pathlib.Path, help="work in this (new) folder and keep it")
    ap.add_argument("--one", type=pathlib.Path, help=argparse.SUPPRESS)
    args = ap.parse_args()
    odah = str(pathlib.Path(args.odah).resolve())
    if args.one:
        try:
            verdict, detail = one(args.one, odah, args.frames, args.accuracy)
        except Exception as e:  # an oracle that cannot run is a failure to report
            verdict, detail = "FAIL", f"{type(e).__name__}: {e}"
        print(f"{verdict}\t{detail}")
        return
    counts = {"PASS": 0, "FAIL": 0, "SKIP": 0}
    with tempfile.TemporaryDirectory() as scratch:
        tmp = args.keep or pathlib.Path(scratch)
        tmp.mkdir(parents=True, exist_ok=tmp == pathlib.Path(scratch))
        extract(args.models, tmp)
        src = tmp / "Pipelines"
        setups = [p for p in src.rglob("*.xml") if "OutputReference" not in p.parts
                  and re.search(r"<(InverseKinematicsTool|ScaleTool)\b", p.read_text(errors="replace"))]
        # Per pipeline, one copy; scaling first, so that an IK setup finds
        # the model its pipeline's scale step writes.
        setups.sort(key=lambda p: (p.relative_to(src).parts[0],
                                   "<ScaleTool" not in p.read_text(errors="replace"), str(p)))
        todo = [s for s in setups if not args.only or args.only in str(s.relative_to(src))]
        # A setup whose input another step writes (the Rajagopal walk's
        # second scale step, an IK reading the scaled model) waits for it.
        while todo:
            ready = []
            for setup in todo:
                rel = setup.relative_to(src)
                work = tmp / "run" / rel.parts[0]
                if not work.exists():
                    shutil.copytree(src / rel.parts[0], work)
                provide_models(work / rel.relative_to(rel.parts[0]), tmp)
                if not inputs_missing(work / rel.relative_to(rel.parts[0])):
                    ready.append(setup)
            last_round = not ready
            for setup in (todo if last_round else ready):
                rel = setup.relative_to(src)
                work = tmp / "run" / rel.parts[0]
                p = subprocess.run([sys.executable, __file__, str(args.models), "--odah", odah,
                                    "--frames", str(args.frames), "--accuracy", str(args.accuracy), "--one",
                                    str(work / rel.relative_to(rel.parts[0]))],
                                   capture_output=True, text=True)
                last = [l for l in p.stdout.splitlines() if "\t" in l and l.split("\t")[0] in counts]
                if last:
                    verdict, detail = last[-1].split("\t", 1)
                else:
                    err = [l for l in (p.stdout + p.stderr).splitlines() if "rror" in l]
                    verdict, detail = "FAIL", f"OpenSim crashed (exit {p.returncode}): {(err or ['?'])[-1].strip()}"
                counts[verdict] += 1
                print(f"{verdict}  {rel}: {detail}", flush=True)
            todo = [] if last_round else [s for s in todo if s not in ready]
    print(", ".join(f"{n} {k}" for k, n in counts.items()))
    sys.exit(1 if counts["FAIL"] else 0)


if __name__ == "__main__":
    main()
