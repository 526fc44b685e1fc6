#!/usr/bin/env python3
"""Export the open Anny body model to the SMPL-X style .npz layout odah loads.

Anny (https://pypi.org/project/anny/) is NAVER LABS' parametric human body:
code under Apache-2.0, mesh / blend shapes / skin weights from MakeHuman (MPFB2)
under CC0 1.0. Install it into the Python you run this with:

    pip install anny          # pulls torch, roma, pyyaml, safetensors, trimesh, warp-lang

The first `anny.Anny()` takes ~50-80 s and ~1.8 GB RAM and writes ~790 MB of cache to
$ANNY_CACHE_DIR (default ~/.cache/anny); later runs start in about a second.

    python tools/export_anny.py --out anny_adult.npz [--gender G] [--age A] \
        [--muscle M] [--weight W] [--height H] [--proportions P] [--step 0.02]

Written arrays (np.savez, SMPL convention: metres, Y up, facing +Z, left side +X):
  v_template  f64 [V,3]    Anny in its reference pose (identity pose deltas)
  f           u32 [T,3]    triangles, counter-clockwise seen from outside
  shapedirs   f64 [V,3,6]  d(vertices)/d(phenotype) x 0.1 for gender, age, muscle,
                           weight, height, proportions, at the export phenotype
                           (beta_s = 1 means phenotype_s + 0.1)
  J_regressor f64 [24,V]   dense, signed weights on the 25 nearest vertices in each octant
                           around a joint; exact on the template and every direction
  weights     f64 [V,24]   Anny's 104-bone skin weights summed into SMPL's 24 joints
  kintree_table u32 [2,24] SMPL's tree and joint order (root parent = 4294967295)
  part_labels u8 [V]       index into [head, torso, arms, hands, legs, feet, skates]
  joint_names <U14 [24]    SMPL's joint names (text, as numpy stores a list of str)
A sidecar FILE.json holds joint names, the bone map, the phenotype, the scaling,
the verification figures and the licence texts shipped in the wheel.

The file loads in odah as any SMPL-X .npz, e.g.
    odah body render --model anny_adult.npz --params pose.json --out anny.png
Anny's blend shapes are piecewise multilinear, so the linear directions hold only
near the export phenotype (~2 mm for |beta| <= 0.5): fit the phenotype, then
re-export there. No pose correctives (Anny has none).
"""
import argparse
import importlib.metadata
import json
import pathlib
import sys
import time

try:
    import numpy as np
    import torch
    import anny
except ImportError as exc:  # pragma: no cover - environment check
    sys.exit(f"export_anny.py: cannot import {exc.name!r} ({exc}).\n"
             "Install the Anny body model first:  pip install anny  (it brings torch, roma, "
             "pyyaml, safetensors, trimesh, warp-lang).")

JOINTS = ["pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2",
          "left_ankle", "right_ankle", "spine3", "left_foot", "right_foot", "neck",
          "left_collar", "right_collar", "head", "left_shoulder", "right_shoulder",
          "left_elbow", "right_elbow", "left_wrist", "right_wrist", "left_hand", "right_hand"]
PARENTS = [-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 20, 21]
PHENOTYPES = ["gender", "age", "muscle", "weight", "height", "proportions"]
BETA_SCALE = 0.1  # beta_s = 1 <=> phenotype_s + 0.1
PART_NAMES = ["head", "torso", "arms", "hands", "legs", "feet", "skates"]

# Anny bone name stem (side suffix removed) -> SMPL joint stem ("left_"/"right_" added
# for .L/.R bones). Bones whose head is the joint are listed in JOINT_BONES; the others
# are merged: their skin weight goes to the joint and they keep an identity delta.
BONE_TO_JOINT = {
    "root": "pelvis", "pelvis": "pelvis", "spine05": "pelvis",
    "spine04": "spine1", "spine03": "spine1", "spine02": "spine2", "spine01": "spine3",
    "neck01": "neck", "neck02": "neck", "neck03": "neck", "head": "head", "eye": "head",
    "jaw": "head", "tongue": "head",
    "upperleg01": "hip", "upperleg02": "hip", "lowerleg01": "knee", "lowerleg02": "knee",
    "foot": "ankle", "toe": "foot",
    "clavicle": "collar", "shoulder01": "collar", "upperarm01": "shoulder",
    "upperarm02": "shoulder", "lowerarm01": "elbow", "lowerarm02": "elbow",
    "wrist": "wrist", "metacarpal": "wrist", "finger": "hand",
}
JOINT_BONES = {"pelvis": "root", "spine1": "spine04", "spine2": "spine02", "spine3": "spine01",
               "neck": "neck01", "head": "head", "hip": "upperleg01", "knee": "lowerleg01",
               "ankle": "foot", "foot": "toe3-1", "collar": "clavicle", "shoulder": "upperarm01",
               "elbow": "lowerarm01", "wrist": "wrist", "hand": "finger3-1"}
JOINT_PART = {"head": 0, "neck": 0, "pelvis": 1, "spine1": 1, "spine2": 1, "spine3": 1,
              "collar": 1, "shoulder": 2, "elbow": 2, "wrist": 3, "hand": 3, "hip": 4,
              "knee": 4, "ankle": 5, "foot": 5}
# Anny: Z up, facing -Y, left side +X.  SMPL: Y up, facing +Z, left side +X.
C = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])


def split_side(label):
    for suffix, side in ((".L", "left_"), (".R", "right_")):
        if label.endswith(suffix):
            return label[:-2], side
    return label, ""


def bone_joint(label):
    """Index of the SMPL joint an Anny bone is merged into."""
    stem, side = split_side(label)
    key = stem if stem in BONE_TO_JOINT else stem.rstrip("0123456789-")
    if key not in BONE_TO_JOINT:
        raise KeyError(f"Anny bone {label!r} has no SMPL joint in BONE_TO_JOINT")
    name = side + BONE_TO_JOINT[key]
    return JOINTS.index(name if name in JOINTS else BONE_TO_JOINT[key])  # pelvis.L -> pelvis


def joint_bone(name):
    side = "left_" if name.startswith("left_") else "right_" if name.startswith("right_") else ""
    bone = JOINT_BONES[name[len(side):]]
    return bone + {"left_": ".L", "right_": ".R", "": ""}[side]


def rodrigues(rv):
    """Rotation matrices [...,3,3] from axis-angle [...,3]."""
    th = np.linalg.norm(rv, axis=-1, keepdims=True)
    k = rv / np.maximum(th, 1e-12)
    K = np.zeros(rv.shape[:-1] + (3, 3))
    K[..., 0, 1], K[..., 0, 2], K[..., 1, 2] = -k[..., 2], k[..., 1], -k[..., 0]
    K = K - np.swapaxes(K, -1, -2)
    th = th[..., None]
    return np.eye(3) + np.sin(th) * K + (1 - np.cos(th)) * K @ K


def smpl_lbs(model, beta, rotvecs):
    """SMPL linear blend skinning of the export (numpy, f64), as odah's lbs.rs."""
    v = model["v_template"] + model["shapedirs"] @ beta
    J = model["J_regressor"] @ v
    R = rodrigues(rotvecs)
    G = np.zeros((len(J), 4, 4))
    G[:, 3, 3] = 1
    for j, p in enumerate(PARENTS):
        local = np.eye(4)
        local[:3, :3], local[:3, 3] = R[j], J[j] - (J[p] if p >= 0 else 0)
        G[j] = local if p < 0 else G[p] @ local
    A = G.copy()
    A[:, :3, 3] -= np.einsum("jab,jb->ja", G[:, :3, :3], J)
    T = np.einsum("vj,jab->vab", model["weights"], A[:, :3])
    return np.einsum("vab,vb->va", T[:, :, :3], v) + T[:, :, 3]


class AnnyBody:
    """Thin wrapper: Anny forward in its reference pose frame, converted to SMPL axes."""

    def __init__(self):
        self.m = anny.Anny(skinning_method="lbs")  # dense torch LBS, float64
        assert list(self.m.phenotype_labels) == PHENOTYPES, self.m.phenotype_labels
        assert self.m.pose_parameterization == "local-ref"
        U0 = self.m.reference_bone_orientations[0].cpu().numpy()
        assert np.allclose(U0, np.eye(3)), "root reference orientation is not identity"
        self.labels = list(self.m.bone_labels)
        self.parents = [int(p) for p in self.m.bone_parents]
        self.bone_to_joint = [bone_joint(b) for b in self.labels]
        self.joint_bone_idx = [self.labels.index(joint_bone(n)) for n in JOINTS]
        for b, (p, j) in enumerate(zip(self.parents, self.bone_to_joint)):
            assert p < 0 or self.bone_to_joint[p] in (j, PARENTS[j]), \
                f"bone {self.labels[b]} (-> {JOINTS[j]}) has a parent outside {JOINTS[j]}'s parent"
        for j, b in enumerate(self.joint_bone_idx):
            assert self.bone_to_joint[b] == j
        # Roots of each joint's bone group: they carry the joint's rotation.
        self.group_roots = [b for b, p in enumerate(self.parents)
                            if p < 0 or self.bone_to_joint[p] != self.bone_to_joint[b]]

    def forward(self, phen, deltas=None):
        """phen [B,6] or [6]; deltas [B,104,4,4] (Anny frame) -> verts [B,V,3], heads [B,104,3]."""
        ph = torch.as_tensor(np.atleast_2d(phen), dtype=self.m.dtype)
        if deltas is not None:
            deltas = torch.as_tensor(deltas, dtype=self.m.dtype)
        with torch.no_grad():
            out = self.m(pose_parameters=deltas, phenotype_kwargs=ph)
        v = out["vertices"].cpu().numpy() @ C.T
        heads = out["bone_poses"][..., :3, 3].cpu().numpy() @ C.T
        return v, heads

    def pose_deltas(self, rotvecs, heads):
        """Anny deltas for SMPL axis-angles [B,24,3] (SMPL frame): every group root gets
        the joint's rotation, and a translation that makes it turn about the joint."""
        B = rotvecs.shape[0]
        D = C.T @ rodrigues(rotvecs) @ C  # world-aligned rotations in Anny's frame
        deltas = np.tile(np.eye(4), (B, len(self.labels), 1, 1))
        q = heads @ C  # reference-pose heads in Anny's frame
        for b in self.group_roots:
            j = self.bone_to_joint[b]
            deltas[:, b, :3, :3] = D[:, j]
            off = q[self.joint_bone_idx[j]] - q[b]
            deltas[:, b, :3, 3] = off - D[:, j] @ off
        return deltas


def joint_regressor(v, sd, joints, djoints, k_per_octant=25):
    """Signed J_regressor: per joint, the nearest vertices in each octant around it; the
    minimum-norm deviation from uniform weights that reproduces the joint on the template
    and on every shape direction (and sums to 1)."""
    V, S = v.shape[0], sd.shape[2]
    Jr = np.zeros((len(joints), V))
    for j, J in enumerate(joints):
        rel = v - J
        dist = np.linalg.norm(rel, axis=1)
        octant = (rel > 0) @ np.array([1, 2, 4])
        idx = np.concatenate([np.flatnonzero(octant == o)[np.argsort(dist[octant == o])[:k_per_octant]]
                              for o in range(8)])
        A = np.vstack([np.ones(len(idx)), rel[idx].T, sd[idx].transpose(1, 2, 0).reshape(3 * S, -1)])
        y = np.concatenate([[1.0], np.zeros(3), djoints[j].reshape(-1)])
        a0 = np.full(len(idx), 1.0 / len(idx))
        Jr[j, idx] = a0 + np.linalg.lstsq(A, y - A @ a0, rcond=1e-12)[0]
    return Jr


def licence_texts():
    dist = importlib.metadata.distribution("anny")
    texts = {"anny LICENSE (Apache-2.0)": dist.read_text("licenses/LICENSE") or dist.read_text("LICENSE")}
    cc0 = pathlib.Path(anny.__file__).parent / "data" / "mpfb2" / "LICENSE.md"
    texts["data/mpfb2/LICENSE.md (CC0 1.0)"] = cc0.read_text() if cc0.exists() else None
    return texts


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", required=True, type=pathlib.Path, help="output .npz")
    defaults = dict(gender=0.5, age=0.75, muscle=0.5, weight=0.5, height=0.5, proportions=0.5)
    for name, value in defaults.items():
        ap.add_argument(f"--{name}", type=float, default=value, help=f"phenotype in [0,1] (default {value})")
    ap.add_argument("--step", type=float, default=0.02, help="central-difference step (default 0.02)")
    ap.add_argument("--no-verify", action="store_true", help="skip the verification")
    ap.add_argument("--odah", type=pathlib.Path,
                    help="an odah binary: also pose the written file with `odah body pose` (CPU and device) "
                         "and compare with Anny")
    args = ap.parse_args()
    p0 = np.array([getattr(args, n) for n in PHENOTYPES])
    if np.any(p0 < 0) or np.any(p0 > 1):
        ap.error("phenotypes must lie in [0, 1]")

    t0 = time.time()
    body = AnnyBody()
    print(f"anny {anny.__version__}: {len(body.labels)} bones, built in {time.time() - t0:.1f} s")

    # Template and linear shape directions, all in the reference pose, SMPL axes.
    lo, hi = np.clip(p0 - args.step, 0, 1), np.clip(p0 + args.step, 0, 1)
    phen = np.vstack([p0] + [np.where(np.arange(6) == s, lo, p0) for s in range(6)]
                     + [np.where(np.arange(6) == s, hi, p0) for s in range(6)])
    verts, heads = body.forward(phen)
    jb = body.joint_bone_idx
    v_t, joints = verts[0], heads[0, jb]
    den = (hi - lo) / BETA_SCALE  # Delta-phenotype of each difference, in betas
    shapedirs = np.stack([(verts[7 + s] - verts[1 + s]) / den[s] for s in range(6)], axis=-1)
    djoints = np.stack([(heads[7 + s, jb] - heads[1 + s, jb]) / den[s] for s in range(6)], axis=-1)

    faces = body.m.get_triangular_faces().cpu().numpy().astype(np.int64)
    tri = v_t[faces]
    volume = np.einsum("ij,ij->", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])) / 6
    if volume < 0:
        faces, volume = faces[:, ::-1].copy(), -volume

    # Skin weights: sum the 104 bones into the 24 joints.
    m = body.m
    bw = torch.zeros(m.vertex_bone_indices.shape[0], len(body.labels), dtype=m.dtype)
    bw = bw.scatter_add_(1, m.vertex_bone_indices.long().cpu(), m.vertex_bone_weights.cpu()).numpy()
    merge = np.zeros((len(body.labels), 24))
    merge[np.arange(len(body.labels)), body.bone_to_joint] = 1
    weights = bw @ merge
    weights /= weights.sum(1, keepdims=True)
    stems = [n.replace("left_", "").replace("right_", "") for n in JOINTS]
    part_labels = np.array([JOINT_PART[stems[j]] for j in weights.argmax(1)], dtype=np.uint8)

    J_regressor = joint_regressor(v_t, shapedirs, joints, djoints)
    res_t = np.abs(J_regressor @ v_t - joints).max()
    res_s = np.abs(np.einsum("jv,vcs->jcs", J_regressor, shapedirs) - djoints).max()

    kintree = np.array([[p if p >= 0 else 2**32 - 1 for p in PARENTS], range(24)], dtype=np.uint32)
    export = dict(v_template=v_t, f=faces.astype(np.uint32), shapedirs=shapedirs,
                  J_regressor=J_regressor, weights=weights, kintree_table=kintree,
                  part_labels=part_labels, joint_names=np.array(JOINTS))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    np.savez(args.out, **export)
    t_export = time.time() - t0

    stature = v_t[:, 1].max() - v_t[:, 1].min()
    report = {"V": len(v_t), "T": len(faces), "J": 24, "S": 6, "stature_m": float(stature),
              "signed_volume_m3": float(volume),
              "J_regressor_residual_mm": {"template": res_t * 1e3, "shapedirs_per_beta": res_s * 1e3},
              "J_regressor_abs_weight_max": float(np.abs(J_regressor).max())}
    print(f"(4) V={len(v_t)} T={len(faces)} J=24 S=6  stature {stature:.4f} m  signed volume "
          f"{volume * 1e3:.2f} L (>0: outward normals)")
    print(f"(3) J_regressor residual: template {res_t * 1e3:.2e} mm, shape directions "
          f"{res_s * 1e3:.2e} mm per beta; max |weight| {np.abs(J_regressor).max():.3f}")

    if not args.no_verify:
        poses = random_poses(body, p0)
        report.update(verify(body, export, p0, poses))
        if args.odah:
            report.update(verify_odah(args.out, poses, args.odah))
    report["seconds"] = time.time() - t0

    sidecar = {
        "format": "SMPL-X style body exported from Anny by odah tools/export_anny.py",
        "anny_version": anny.__version__,
        "convention": "metres, Y up, facing +Z, left side +X; v_template is Anny's reference "
                      "pose (identity deltas, pose_parameterization='local-ref') rotated by "
                      "x'=x, y'=z, z'=-y from Anny's Z-up, -Y-facing frame; the root bone's "
                      "head is at the origin",
        "joint_names": JOINTS, "parents": PARENTS,
        "joint_anny_bone": {n: joint_bone(n) for n in JOINTS},
        "anny_bone_to_joint": {b: JOINTS[j] for b, j in zip(body.labels, body.bone_to_joint)},
        "shape_names": PHENOTYPES,
        "phenotype": dict(zip(PHENOTYPES, p0.tolist())),
        "shape_scale": f"beta_s = 1 means phenotype_s + {BETA_SCALE} (linearised at 'phenotype' "
                       f"by central differences, step {args.step}, clipped to [0,1])",
        "part_names": PART_NAMES,
        "verification": report,
        "notice": "Anny, Copyright (C) 2025 NAVER Corp., code licensed under the Apache "
                  "License 2.0. The mesh, blend shapes and skin weights derive from MakeHuman "
                  "assets adapted from MPFB2, licensed CC0 1.0 Universal. This file is a "
                  "derived export (rotated, linearised, joints merged).",
        "licences": licence_texts(),
    }
    args.out.with_suffix(".json").write_text(json.dumps(sidecar, indent=1))
    print(f"wrote {args.out} and {args.out.with_suffix('.json')} (export {t_export:.1f} s, "
          f"total {report['seconds']:.1f} s)")


def random_poses(body, p0, n_poses=5, seed=0):
    """Random rotations on all 24 joints (RMS angle 0.3 rad) and Anny's own
    vertices for them at phenotype p0: what both verifications compare with."""
    rng = np.random.default_rng(seed)
    rot = rng.normal(0.0, 0.3 / np.sqrt(3), (n_poses, 24, 3))
    _, heads = body.forward(p0)
    anny_v, _ = body.forward(p0, body.pose_deltas(rot, heads[0]))
    return rot, anny_v


def verify_odah(path, poses, odah):
    """Load the written file in odah and pose it there (the f64 CPU path and
    the device pass) at `poses`; compare with Anny."""
    import subprocess
    import tempfile
    rot, anny_v = poses
    n_poses = len(rot)
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        params = pathlib.Path(tmp) / "poses.json"
        params.write_text(json.dumps({"betas": [0.0] * 6, "poses": rot.tolist(),
                                      "transl": [[0.0, 0.0, 0.0]] * n_poses}))
        info = subprocess.run([str(odah), "body", "info", str(path)], capture_output=True, text=True, check=True)
        print("    odah body info:\n      " + info.stdout.strip().replace("\n", "\n      "))
        for mode, extra in (("cpu", ["--cpu"]), ("device", [])):
            verts = pathlib.Path(tmp) / f"{mode}.npy"
            subprocess.run([str(odah), "body", "pose", "--model", str(path), "--params", str(params),
                            "--out", str(verts)] + extra, check=True, capture_output=True)
            err = np.linalg.norm(np.load(verts).astype(np.float64) - anny_v, axis=2) * 1e3
            out[f"odah_{mode}_vertex_error_mm"] = {"max": float(err.max()), "mean": float(err.mean())}
            print(f"(6) odah body pose ({mode}) of the written file vs Anny, {n_poses} poses: vertex error "
                  f"max {err.max():.3f} mm, mean {err.mean():.4f} mm")
    return out


def verify(body, export, p0, poses):
    """Compare the export's SMPL LBS against Anny itself."""
    out = {}
    rot, anny_v = poses
    n_poses = len(rot)
    err = []
    for i in range(n_poses):
        err.append(np.linalg.norm(smpl_lbs(export, np.zeros(6), rot[i]) - anny_v[i], axis=1))
    err = np.stack(err) * 1e3
    out["pose_vertex_error_mm"] = {"max": float(err.max()), "mean": float(err.mean())}
    print(f"(1) {n_poses} random poses (RMS 0.3 rad on all 24 joints): vertex error max "
          f"{err.max():.3f} mm, mean {err.mean():.4f} mm")
    ident = np.abs(smpl_lbs(export, np.zeros(6), np.zeros((24, 3))) - export["v_template"]).max()
    print(f"    identity pose reproduces v_template to {ident * 1e3:.1e} mm")

    shape_err = {}
    for s, name in enumerate(PHENOTYPES):
        for sign in (+1, -1):
            p = p0.copy()
            p[s] = np.clip(p0[s] + sign * 0.5 * BETA_SCALE, 0, 1)
            beta = np.zeros(6)
            beta[s] = (p[s] - p0[s]) / BETA_SCALE
            if beta[s] == 0:  # phenotype at the end of its range
                continue
            v_anny, h_anny = body.forward(p)
            v_lin = export["v_template"] + export["shapedirs"] @ beta
            e_v = np.linalg.norm(v_lin - v_anny[0], axis=1).max() * 1e3
            e_j = np.linalg.norm(export["J_regressor"] @ v_anny[0] - h_anny[0, body.joint_bone_idx], axis=1).max() * 1e3
            shape_err[f"{name}{'+' if sign > 0 else '-'}"] = {"beta": beta[s], "vertex_max_mm": e_v,
                                                             "regressed_joint_max_mm": e_j}
    out["shape_error"] = shape_err
    print("(2) beta = +-0.5 (phenotype +-0.05): linear export vs Anny, max vertex error mm; "
          "and J_regressor on Anny's true mesh vs its joints, max mm")
    for k, e in shape_err.items():
        print(f"    {k:13s} beta {e['beta']:+.2f}: vertices {e['vertex_max_mm']:.3f} mm, "
              f"joints {e['regressed_joint_max_mm']:.3f} mm")

    # Pose and shape together: beta = +0.5 on every direction.
    p = np.clip(p0 + 0.5 * BETA_SCALE, 0, 1)
    beta = (p - p0) / BETA_SCALE
    _, h = body.forward(p)
    v_anny, _ = body.forward(p, body.pose_deltas(rot[:1], h[0]))
    e = np.linalg.norm(smpl_lbs(export, beta, rot[0]) - v_anny[0], axis=1) * 1e3
    out["pose_and_shape_vertex_error_mm"] = {"max": float(e.max()), "mean": float(e.mean())}
    print(f"(5) pose 0 with beta=+0.5 on all six directions: vertex error max {e.max():.3f} mm, mean {e.mean():.3f} mm")
    return out


if __name__ == "__main__":
    main()
