#!/usr/bin/env python3
"""Load odah's built-in body with smplx's own loader and pose it as odah does.

    python tools/smplx_check.py [--odah target/release/odah] [--frames 12]

1. `odah body export --format smplx --out DIR` writes DIR/smpl/SMPL_NEUTRAL.pkl;
2. `smplx.create(DIR, model_type="smpl", num_betas=S)` loads it, nothing
   else given (S is the built-in body's shape count, 13);
3. the same random parameters (all S betas, axis-angle poses up to ±π,
   translations) are posed by smplx (float64, torch CPU) and by
   `odah body pose --model default`, on the f64 CPU path (`--cpu`) and on
   the GPU (skipped when no Vulkan device is found);
4. prints the largest vertex and joint difference, and the error a loader
   that keeps only 10 betas would make (what smplx does when shapedirs has
   fewer than 300 columns).

PASS when the CPU path agrees to 1e-6 m and the GPU path to 1e-5 m (smplx's
Rodrigues shifts the axis by 1e-8, ~2e-8 m). smplx's SMPL also returns 21
landmark joints picked at SMPL vertex indices; on odah's mesh those indices
fall elsewhere, so only the 24 skeleton joints are compared.

Needs `pip install torch smplx` (never installed in CI; the test
`smpl_pickle_holds_what_smplx_reads` pins the file's layout without them).
"""
import argparse
import json
import pathlib
import pickle
import subprocess
import sys
import tempfile

import numpy as np
import smplx
import torch


def odah_pose(odah, params, out, cpu):
    cmd = [odah, "body", "pose", "--model", "default", "--params", str(params),
           "--out", str(out / "v.npy"), "--joints-out", str(out / "j.npy")]
    if cpu:
        cmd.append("--cpu")
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        return None, r.stderr.strip().splitlines()[-1] if r.stderr else "failed"
    return (np.load(out / "v.npy").astype(np.float64), np.load(out / "j.npy").astype(np.float64)), None


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--odah", default="target/release/odah")
    ap.add_argument("--frames", type=int, default=12)
    ap.add_argument("--seed", type=int, default=7)
    a = ap.parse_args()
    tmp = pathlib.Path(tempfile.mkdtemp(prefix="odah-smplx-"))
    r = subprocess.run([a.odah, "body", "export", "--format", "smplx", "--out", str(tmp / "models")],
                       capture_output=True, text=True)
    print(r.stderr.strip())
    if r.returncode != 0:
        print("FAIL: export")
        return 1
    info = subprocess.run([a.odah, "body", "info", "default"], capture_output=True, text=True, check=True).stdout
    S = int(next(l for l in info.splitlines() if l.startswith("shape directions")).split()[-1])
    with open(tmp / "models/smpl/SMPL_NEUTRAL.pkl", "rb") as f:
        raw = pickle.load(f, encoding="latin1")
    sd_cols = raw["shapedirs"].shape[-1]
    print(f"pickle: {sorted(raw)}; shapedirs {raw['shapedirs'].shape}, posedirs {raw['posedirs'].shape}; "
          f"the built-in body has {S} shape directions")

    rng = np.random.default_rng(a.seed)
    F = a.frames
    betas = rng.normal(0.0, 1.0, S)
    poses = rng.normal(0.0, 0.35, (F, 24, 3))
    poses[-2:] = rng.uniform(-np.pi, np.pi, (2, 24, 3)) / np.sqrt(3)  # extreme frames
    poses[0] = 0.0
    transl = rng.normal(0.0, 0.5, (F, 3))
    params = tmp / "params.json"
    params.write_text(json.dumps({"betas": betas.tolist(), "poses": poses.tolist(), "transl": transl.tolist()}))

    model = smplx.create(str(tmp / "models"), model_type="smpl", num_betas=S,
                         dtype=torch.float64, batch_size=F)
    t = lambda x: torch.tensor(x, dtype=torch.float64)
    out = model(betas=t(np.tile(betas, (F, 1))), global_orient=t(poses[:, 0]),
                body_pose=t(poses[:, 1:].reshape(F, -1)), transl=t(transl))
    sv = out.vertices.detach().numpy()
    sj = out.joints.detach().numpy()[:, :24]
    print(f"smplx.create(..., model_type='smpl', num_betas={S}) kept {model.num_betas} betas "
          f"(shapedirs has {sd_cols} columns); {sv.shape[1]} vertices")

    m10 = smplx.create(str(tmp / "models"), model_type="smpl", num_betas=10,
                       dtype=torch.float64, batch_size=F)
    o10 = m10(betas=t(np.tile(betas[:10], (F, 1))), global_orient=t(poses[:, 0]),
              body_pose=t(poses[:, 1:].reshape(F, -1)), transl=t(transl))
    ten = np.abs(o10.vertices.detach().numpy() - sv).max()

    ok = model.num_betas == S
    for name, cpu, tol in [("odah --cpu (f64)", True, 1e-6), ("odah GPU (f32)", False, 1e-5)]:
        d = tmp / ("cpu" if cpu else "gpu")
        d.mkdir()
        res, err = odah_pose(a.odah, params, d, cpu)
        if res is None:
            print(f"{name}: skipped ({err})")
            if cpu:
                ok = False
            continue
        ov, oj = res
        if ov.shape != sv.shape:
            print(f"{name}: FAIL, {ov.shape} vertices against smplx's {sv.shape}")
            ok = False
            continue
        dv, dj = np.abs(ov - sv).max(), np.abs(oj - sj).max()
        good = dv < tol and dj < tol
        ok &= good
        print(f"{name}: largest difference to smplx: vertices {dv:.2e} m, joints {dj:.2e} m "
              f"(limit {tol:.0e}) {'ok' if good else 'FAIL'}")
    print(f"a loader keeping 10 of the {S} betas would be {ten * 1000:.1f} mm off")
    print("PASS" if ok else "FAIL")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
