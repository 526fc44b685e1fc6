#!/usr/bin/env python3
"""Run the two-view network's own testing scripts (Lin et al. 2024,
github.com/zylinilyz/3D-Kinematics-Estimation-with-Biomechanical-Model,
testing_scripts/) on an odah two-view export, unchanged.

    python tools/two_view_scripts_check.py EXPORT REPO

EXPORT is the folder given to `odah render --two-view` (the pipeline's
`stage3/two_view`), holding ODAH/. REPO is a checkout of the network's
repository or its bare git folder (as `fetch` leaves it). The scripts run
from a scratch copy of the repository whose data/test_data/ODAH is EXPORT's:

1. 0_prepare_test_data.py as published, with EXPORT as its --data_dir: it
   lists the clips, derives subject and action from their names, pairs the
   views and cuts every video into 60 fps frames. Its person segmenter
   (YOLOv8m-seg) downloads weights from GitHub, which this machine cannot
   reach; a stand-in `ultralytics` module (a frame-difference mask) is put
   first on the path, so the crops are not a detector's, but every name,
   path and frame count is the script's own.
2. 1_test_datasets_seq.py needs the trained network, which the repository
   does not ship; its outputs are made from the truth in the layout its own
   writer uses (ik_mot_files_<exp>/<subject>/<action>/ik_<chunk>_radians.mot,
   64 frames a chunk, and unit osim_scales_<chunk>_scaled.npy).
3. 2_combine_mot_scale_point.py as published: it pairs each action with its
   truth file by name and writes final_out_<exp>/<subject>/ik_<action>_radians.mot.

PASS when every clip odah wrote is read as an action of its own, with both
views' frames, and the combined output of every action equals its truth.
Needs numpy, opencv-python-headless and torch (never run in CI; the test
`mp4_videos_repeat_bit_for_bit_when_ffmpeg_is_installed` parses the export
as these scripts do).
"""
import argparse
import pathlib
import shutil
import subprocess
import sys
import tempfile

import numpy as np

STANDIN = '''
"""Stand-in for ultralytics' YOLO segmenter (its weights cannot be fetched
here): the person mask is where a frame differs from its clip's first."""
import numpy as np


class _T:
    def __init__(self, data, **kw):
        self.data = data
        self.__dict__.update(kw)

    def cpu(self):
        return self

    def numpy(self):
        return self


class _Result:
    def __init__(self, mask):
        ys, xs = np.nonzero(mask)
        box = [xs.min(), ys.min(), xs.max() + 1, ys.max() + 1, 0.9, 0.0] if len(xs) else [0, 0, 1, 1, 0.9, 0.0]
        self.boxes = _T(np.array([box], dtype=np.float32))
        self.masks = _T(mask[None].astype(np.float32), orig_shape=mask.shape)
        self.names = {0: "person"}


class YOLO:
    def __init__(self, weights):
        self.first = None

    def predict(self, image, verbose=False):
        img = np.asarray(image, dtype=np.int16)
        if self.first is None:
            self.first = img
        mask = (np.abs(img - self.first).max(axis=2) > 24).astype(np.float32)
        if mask.sum() == 0:
            mask[:] = 1.0
        return [_Result(mask)]
'''

OPS = '''
def scale_image(masks, shape):
    return masks
'''


def repo_files(repo, into):
    """The repository's scripts and src/ into a scratch checkout."""
    if (repo / "testing_scripts").is_dir():
        shutil.copytree(repo, into, ignore=shutil.ignore_patterns(".git", "data"))
        return
    git = str(repo / "repo" if (repo / "repo").is_dir() else repo)
    names = subprocess.run(["git", "--git-dir", git, "ls-tree", "-r", "--name-only", "HEAD", "testing_scripts", "src"],
                           check=True, capture_output=True, text=True).stdout.split()
    for n in names:
        blob = subprocess.run(["git", "--git-dir", git, "show", f"HEAD:{n}"], capture_output=True)
        if blob.returncode == 0:
            (into / n).parent.mkdir(parents=True, exist_ok=True)
            (into / n).write_bytes(blob.stdout)


def read_mot(path):
    lines = pathlib.Path(path).read_text().splitlines()
    h = next(i for i, l in enumerate(lines) if l.startswith("time\t"))
    names = lines[h].split("\t")
    rows = np.array([[float(x) for x in l.split("\t")] for l in lines[h + 1:] if l.strip()])
    return names, rows


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("export", type=pathlib.Path)
    ap.add_argument("repo", type=pathlib.Path)
    args = ap.parse_args()
    export = args.export.resolve()
    clips = sorted((export / "ODAH" / "video").glob("*/*_front.mp4"))
    if not clips:
        sys.exit(f"no ODAH/video/*/*_front.mp4 under {export}")
    failures = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = pathlib.Path(tmp)
        repo = tmp / "repo"
        repo_files(args.repo, repo)
        (repo / "data" / "test_data").mkdir(parents=True)
        (repo / "data" / "test_data" / "ODAH").symlink_to(export / "ODAH")
        stub = tmp / "stub"
        (stub / "ultralytics" / "yolo" / "utils").mkdir(parents=True)
        (stub / "ultralytics" / "__init__.py").write_text(STANDIN)
        (stub / "ultralytics" / "yolo" / "__init__.py").write_text("")
        (stub / "ultralytics" / "yolo" / "utils" / "__init__.py").write_text("")
        (stub / "ultralytics" / "yolo" / "utils" / "ops.py").write_text(OPS)
        env = {"PYTHONPATH": str(stub), "PATH": "/usr/bin:/bin"}

        # 1. The data preparation, as published.
        prep = tmp / "prep"
        p = subprocess.run([sys.executable, "testing_scripts/0_prepare_test_data.py", "--data_dir", str(export),
                            "--out_dir", str(prep)], cwd=repo, env=env, capture_output=True, text=True)
        if p.returncode != 0:
            sys.exit(f"FAIL 0_prepare_test_data.py: {p.stderr.strip().splitlines()[-1]}")
        import cv2
        actions = {}
        for clip in clips:
            subject, name = clip.parent.name, clip.name
            action = name.split("_")[0]  # as the scripts do
            if (subject, action) in actions:
                failures.append(f"{name} read as action {action} again")
            actions[(subject, action)] = clip
            cap = cv2.VideoCapture(str(clip))
            n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
            for view in ("view0", "view1"):
                got = len(list((prep / "ODAH" / "images" / subject / action / view).glob("frame_*_org.png")))
                if got != n:
                    failures.append(f"{subject}/{action}/{view}: {got} frames, the video has {n}")
        print(f"0_prepare_test_data.py: {len(clips)} clips, {len(actions)} actions, "
              f"{sum(1 for _ in prep.rglob('frame_*_org.png'))} frames cut")

        # 2. The network's outputs, from the truth, where its writer puts them.
        out = repo / "test_outputs" / "ODAH"
        for (subject, action) in actions:
            names, rows = read_mot(export / "ODAH" / "ik_groundtruth_sync_final" / subject / f"ik_{action}_radians.mot")
            for exp in ("spatial", "spatialtemporal"):
                for ch in range(0, (len(rows) + 63) // 64):
                    chunk = rows[ch * 64:(ch + 1) * 64]
                    d = out / f"ik_mot_files_{exp}" / subject / action
                    d.mkdir(parents=True, exist_ok=True)
                    head = "\n".join(["Results", "version=1", f"nRows={len(chunk)}", f"nColumns={len(names)}",
                                      "inDegrees=no", "endheader", "\t".join(names)])
                    body = "\n".join("\t".join(str(v) for v in r) for r in chunk)
                    (d / f"ik_{ch}_radians.mot").write_text(head + "\n" + body + "\n")
                    s = out / f"osim_model_{exp}" / subject / action
                    s.mkdir(parents=True, exist_ok=True)
                    np.save(s / f"osim_scales_{ch}_scaled.npy", np.ones((len(chunk), 22, 3), dtype=np.float32))

        # 3. The combination, as published.
        p = subprocess.run([sys.executable, "testing_scripts/2_combine_mot_scale_point.py"], cwd=repo, env=env,
                           capture_output=True, text=True)
        if p.returncode != 0:
            sys.exit(f"FAIL 2_combine_mot_scale_point.py: {p.stderr.strip().splitlines()[-1]}")
        worst = 0.0
        for (subject, action) in actions:
            gn, gt = read_mot(export / "ODAH" / "ik_groundtruth_sync_final" / subject / f"ik_{action}_radians.mot")
            f = out / "final_out_spatialtemporal" / subject / f"ik_{action}_radians.mot"
            if not f.exists():
                failures.append(f"2_combine wrote no {f.name} for {subject}")
                continue
            fn, fr = read_mot(f)
            cols = [fn.index(c) for c in gn[1:]]
            if fr.shape[0] != gt.shape[0]:
                failures.append(f"{subject}/{action}: {fr.shape[0]} combined frames, {gt.shape[0]} true")
                continue
            worst = max(worst, float(np.abs(fr[:, cols] - gt[:, 1:]).max()))
        print(f"2_combine_mot_scale_point.py: {len(actions)} actions combined, largest difference to the truth "
              f"{worst:.2e} rad")
    for f in failures:
        print("  " + f)
    print("PASS" if not failures and worst < 1e-9 else "FAIL")
    sys.exit(0 if not failures and worst < 1e-9 else 1)


if __name__ == "__main__":
    main()
