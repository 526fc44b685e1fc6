#!/usr/bin/env python3
"""Baseline for `odah bench lbs`: smplx's own lbs() on PyTorch CPU.

Runs smplx.lbs.lbs (shape blend, joint regression, pose correctives, FK and
skinning) on the same model and parameters odah skins, prints the median time
as `ms <value>`, and the median time of its pose-corrective product alone
(pose features [F, P] times posedirs [P, 3V], torch's BLAS with FMA) as
`matmul_ms <value>`: the floor that a compute-bound corrective blend on this
CPU is measured against. It writes the vertices (float64 .npy) so that odah measures the
baseline's error against its f64 reference in the same run.

Needs `pip install torch smplx` (never installed in CI).
"""
import argparse
import json
import time

import numpy as np
import torch
from smplx.lbs import batch_rodrigues, lbs


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--model", required=True)
    ap.add_argument("--params", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--dtype", default="float32", choices=["float32", "float64"])
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    dt = getattr(torch, a.dtype)
    m = np.load(a.model)
    p = json.load(open(a.params))
    V = m["v_template"].shape[0]
    S = m["shapedirs"].shape[2]
    F = len(p["poses"])
    betas = np.zeros((F, S))
    b = np.asarray(p["betas"], dtype=np.float64)
    betas[:, : len(b)] = b
    poses = torch.tensor(np.asarray(p["poses"]).reshape(F, -1), dtype=dt)
    transl = torch.tensor(np.asarray(p["transl"]), dtype=dt)
    vt = torch.tensor(m["v_template"], dtype=dt)
    sd = torch.tensor(m["shapedirs"], dtype=dt)
    J = m["J_regressor"].shape[0]
    if "posedirs" in m:
        pd = torch.tensor(m["posedirs"].reshape(V * 3, -1).T.copy(), dtype=dt)
    else:
        pd = torch.zeros(9 * (J - 1), V * 3, dtype=dt)
    jr = torch.tensor(m["J_regressor"], dtype=dt)
    kt = m["kintree_table"][0].astype(np.int64).copy()
    kt[0] = -1
    parents = torch.tensor(kt, dtype=torch.long)
    w = torch.tensor(m["weights"], dtype=dt)
    bt = torch.tensor(betas, dtype=dt)
    times = []
    with torch.no_grad():
        for i in range(a.reps + 1):
            t = time.perf_counter()
            verts, _ = lbs(bt, poses, vt, sd, pd, jr, parents, w, pose2rot=True)
            verts = verts + transl[:, None, :]
            times.append((time.perf_counter() - t) * 1e3)
    times = sorted(times[1:])
    print("ms", times[len(times) // 2])
    with torch.no_grad():
        rot = batch_rodrigues(poses.reshape(-1, 3)).reshape(F, -1, 3, 3)
        feat = (rot[:, 1:] - torch.eye(3, dtype=dt)).reshape(F, -1)
        mm = []
        for i in range(a.reps + 1):
            t = time.perf_counter()
            offsets = torch.matmul(feat, pd)
            mm.append((time.perf_counter() - t) * 1e3)
        assert offsets.shape == (F, V * 3)
    mm = sorted(mm[1:])
    print("matmul_ms", mm[len(mm) // 2])
    np.save(a.out, verts.numpy().astype(np.float64))


if __name__ == "__main__":
    main()
