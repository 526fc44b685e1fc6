#!/usr/bin/env python3
"""Convert an SMPL, SMPL+H or SMPL-X model file into the .npz odah loads.

The model files people download come in two forms odah does not read as is:

* the original pickles (SMPL's basicModel_*.pkl / SMPL_*.pkl, SMPL+H's
  SMPLH_*.pkl, SMPL-X's SMPLX_*.pkl): chumpy arrays and a scipy sparse
  J_regressor, which need chumpy and scipy to unpickle;
* .npz files whose entries include pickled objects (SMPL-X's and AMASS
  SMPL+H's model.npz carry `joint2num`, `part2num`, ... saved with
  allow_pickle). odah skips such extra entries on its own; this script is
  needed only when a required array (J_regressor) is a pickled sparse matrix.

Neither chumpy nor scipy is needed here: chumpy objects are read through a
stand-in class that keeps their pickled state (their value is its `x`), and
a sparse matrix is rebuilt densely from its pickled data, indices and indptr.

    python3 tools/smpl_to_npz.py MODEL.pkl|MODEL.npz --out MODEL_odah.npz
    python3 tools/smpl_to_npz.py --self-test   # round trip through SMPL's pickle layout

Written: v_template f64 [V,3], f u32 [T,3], shapedirs f64 [V,3,S], posedirs
f64 [V,3,P] (the files store [V,3,P] already; a [P,V*3] one is turned back),
J_regressor f64 [J,V] dense, weights f64 [V,J], kintree_table u32 [2,J] and
joint_names (SMPL's 24, SMPL+H's 52 or SMPL-X's 55 names, by joint count).
Needs numpy only.
"""
import argparse
import io
import pathlib
import pickle
import sys
import tempfile
import zipfile

try:
    import numpy as np
except ImportError:  # pragma: no cover - environment check
    sys.exit("smpl_to_npz.py: needs numpy (pip install numpy)")

SMPL_JOINTS = ["pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2",
               "left_ankle", "right_ankle", "spine3", "left_foot", "right_foot", "neck",
               "left_collar", "right_collar", "head", "left_shoulder", "right_shoulder",
               "left_elbow", "right_elbow", "left_wrist", "right_wrist", "left_hand", "right_hand"]
FINGERS = [f"{finger}{k}" for finger in ("index", "middle", "pinky", "ring", "thumb") for k in (1, 2, 3)]
SMPLH_JOINTS = SMPL_JOINTS[:22] + [f"left_{f}" for f in FINGERS] + [f"right_{f}" for f in FINGERS]
SMPLX_JOINTS = SMPL_JOINTS[:22] + ["jaw", "left_eye_smplx", "right_eye_smplx"] + SMPLH_JOINTS[22:]
NAMES = {24: SMPL_JOINTS, 52: SMPLH_JOINTS, 55: SMPLX_JOINTS}


class Stub:
    """Stands in for any class a model pickle names (chumpy's Ch and its
    subclasses, scipy's sparse matrices): keeps the pickled state."""

    def __init__(self, *args, **kwargs):
        self.args = args

    def __setstate__(self, state):
        if isinstance(state, tuple) and len(state) == 2 and all(s is None or isinstance(s, dict) for s in state):
            state = {**(state[0] or {}), **(state[1] or {})}
        if isinstance(state, dict):
            self.__dict__.update(state)
        else:
            self.state = state


def stub_class(module, name):
    return type(name, (Stub,), {"__module__": module, "origin": f"{module}.{name}"})


class ModelUnpickler(pickle.Unpickler):
    """Unpickles without chumpy or scipy: their classes become stubs."""

    def find_class(self, module, name):
        if module.startswith(("chumpy", "scipy")):
            return stub_class(module, name)
        return super().find_class(module, name)


def dense(value, what):
    """The numbers a pickled value holds, as a float64 array."""
    if isinstance(value, np.ndarray):
        return value
    if isinstance(value, Stub):
        d = value.__dict__
        origin = type(value).origin
        if origin.startswith("scipy") and {"data", "indices", "indptr"} <= d.keys():
            shape = d.get("_shape", d.get("shape"))
            data, indices, indptr = (np.asarray(d[k]) for k in ("data", "indices", "indptr"))
            out = np.zeros(shape)
            fmt = d.get("format", "csc" if "csc" in origin else "csr")
            for major in range(len(indptr) - 1):
                lo, hi = indptr[major], indptr[major + 1]
                if fmt == "csc":
                    out[indices[lo:hi], major] += data[lo:hi]
                else:
                    out[major, indices[lo:hi]] += data[lo:hi]
            return out
        # A chumpy Ch pickles its value as 'x'.
        for key in ("x", "_x", "a"):
            if key in d:
                return dense(d[key], what)
        arrays = [v for v in d.values() if isinstance(v, np.ndarray)]
        if len(arrays) == 1:
            return arrays[0]
        raise SystemExit(f"smpl_to_npz.py: '{what}' is a {origin} whose state has no array "
                         f"(keys: {sorted(d)}); not a model file this script knows")
    return np.asarray(value)


def load(path):
    """The model's entries as a dict, from a .pkl or an .npz."""
    with open(path, "rb") as f:
        head = f.read(4)
    if head.startswith(b"PK"):
        out = {}
        with zipfile.ZipFile(path) as z:
            for name in z.namelist():
                key = name[:-4] if name.endswith(".npy") else name
                raw = z.read(name)
                try:
                    out[key] = np.load(io.BytesIO(raw), allow_pickle=False)
                except ValueError:  # a pickled object array, read only if needed
                    out[key] = ObjectEntry(raw, key)
        return out
    with open(path, "rb") as f:
        return ModelUnpickler(f, encoding="latin1").load()


class ObjectEntry:
    """An .npz entry numpy pickled; unpickled only if the model needs it."""

    def __init__(self, raw, name):
        self.raw, self.name = raw, name

    def value(self):
        buf = io.BytesIO(self.raw)
        major, _ = np.lib.format.read_magic(buf)
        (np.lib.format.read_array_header_1_0 if major == 1 else np.lib.format.read_array_header_2_0)(buf)
        obj = ModelUnpickler(buf, encoding="latin1").load()
        return obj.item() if isinstance(obj, np.ndarray) and obj.shape == () else obj


def convert(src):
    """odah's arrays from a loaded model dict."""
    def get(name, required=True):
        if name not in src:
            if required:
                raise SystemExit(f"smpl_to_npz.py: the model has no '{name}' (keys: {sorted(src)})")
            return None
        v = src[name]
        if isinstance(v, ObjectEntry):
            v = v.value()
        return dense(v, name)

    v_template = get("v_template").astype(np.float64)
    nv = len(v_template)
    shapedirs = get("shapedirs").astype(np.float64)
    if shapedirs.ndim == 2:
        shapedirs = shapedirs.reshape(nv, 3, -1)
    j_regressor = get("J_regressor").astype(np.float64)
    nj = j_regressor.shape[0]
    weights = get("weights").astype(np.float64)
    kintree = get("kintree_table").astype(np.int64)
    kintree[0, 0] = 2**32 - 1
    out = dict(
        v_template=v_template,
        f=get("f").astype(np.uint32),
        shapedirs=shapedirs,
        J_regressor=j_regressor,
        weights=weights,
        kintree_table=kintree.astype(np.uint32),
    )
    posedirs = get("posedirs", required=False)
    if posedirs is not None:
        posedirs = posedirs.astype(np.float64)
        if posedirs.ndim == 2 and posedirs.shape[1] == nv * 3:  # smplx's in-memory [P, V*3]
            posedirs = posedirs.T.reshape(nv, 3, -1)
        out["posedirs"] = posedirs
    if nj in NAMES:
        out["joint_names"] = np.array(NAMES[nj])
    return out


def self_test():
    """Builds a model in SMPL's pickle layout (chumpy shapedirs and
    v_template, scipy csc J_regressor, a text bs_style) with stand-in
    classes under chumpy's and scipy's names, converts it and checks every
    array comes back exactly."""
    import types

    rng = np.random.default_rng(1)
    nv, nj, ns = 40, 24, 10
    ref = dict(
        v_template=rng.normal(size=(nv, 3)),
        f=rng.integers(0, nv, size=(60, 3)).astype(np.uint32),
        shapedirs=rng.normal(size=(nv, 3, ns)),
        posedirs=rng.normal(size=(nv, 3, 9 * (nj - 1))),
        weights=rng.dirichlet(np.ones(nj), size=nv),
        kintree_table=np.array([[2**32 - 1] + [0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17,
                                               18, 19, 20, 21], list(range(nj))], dtype=np.uint32),
    )
    jr = np.where(rng.random((nj, nv)) < 0.2, rng.random((nj, nv)), 0.0)
    ref["J_regressor"] = jr

    # Stand-ins named as chumpy's and scipy's classes while pickling.
    ch_mod = types.ModuleType("chumpy.ch")

    class Ch:
        def __init__(self, x):
            self.x = x
    Ch.__module__, Ch.__qualname__ = "chumpy.ch", "Ch"
    ch_mod.Ch = Ch
    sp_mod = types.ModuleType("scipy.sparse._csc")

    class csc_matrix:
        def __init__(self, a):
            nz = a.T.nonzero()
            self.data = a.T[nz]
            self.indices = nz[1].astype(np.int32)
            self.indptr = np.concatenate([[0], np.cumsum(np.bincount(nz[0], minlength=a.shape[1]))]).astype(np.int32)
            self._shape = a.shape
            self.format = "csc"
    csc_matrix.__module__, csc_matrix.__qualname__ = "scipy.sparse._csc", "csc_matrix"
    sp_mod.csc_matrix = csc_matrix
    saved = {k: sys.modules.get(k) for k in ("chumpy", "chumpy.ch", "scipy", "scipy.sparse", "scipy.sparse._csc")}
    sys.modules.update({"chumpy": types.ModuleType("chumpy"), "chumpy.ch": ch_mod,
                        "scipy": types.ModuleType("scipy"), "scipy.sparse": types.ModuleType("scipy.sparse"),
                        "scipy.sparse._csc": sp_mod})
    try:
        pkl = pickle.dumps({
            "v_template": Ch(ref["v_template"]), "shapedirs": Ch(ref["shapedirs"]),
            "posedirs": ref["posedirs"], "weights": ref["weights"], "f": ref["f"],
            "kintree_table": ref["kintree_table"], "J_regressor": csc_matrix(jr),
            "bs_style": "lbs", "bs_type": "lrotmin",
        }, protocol=2)
        # The same model as an .npz whose J_regressor and joint2num numpy
        # pickled (object arrays), as SMPL-X / AMASS model.npz files hold them.
        npz_path = pathlib.Path(tempfile.mkdtemp()) / "model.npz"
        sparse = np.empty((), dtype=object)
        sparse[()] = csc_matrix(jr)
        names = np.empty((), dtype=object)
        names[()] = {"pelvis": 0}
        np.savez(npz_path, v_template=ref["v_template"], shapedirs=ref["shapedirs"], posedirs=ref["posedirs"],
                 weights=ref["weights"], f=ref["f"], kintree_table=ref["kintree_table"], J_regressor=sparse,
                 joint2num=names, bs_style=np.array("lbs"))
    finally:
        for k, v in saved.items():
            if v is None:
                sys.modules.pop(k, None)
            else:
                sys.modules[k] = v
    src = ModelUnpickler(io.BytesIO(pkl), encoding="latin1").load()
    out = convert(src)
    for k, v in ref.items():
        assert out[k].shape == v.shape and np.array_equal(out[k], v), k
    assert list(out["joint_names"]) == SMPL_JOINTS
    print(f"self-test: SMPL pickle layout (chumpy Ch, scipy csc_matrix) -> {len(out)} arrays, all exact")
    from_npz = convert(load(npz_path))
    for k, v in ref.items():
        assert np.array_equal(from_npz[k], v), k
    print("self-test: .npz with a pickled sparse J_regressor and joint2num -> all exact")
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("model", nargs="?", help="SMPL / SMPL+H / SMPL-X .pkl or .npz")
    ap.add_argument("--out", help="the .npz to write")
    ap.add_argument("--self-test", action="store_true", help="round trip through SMPL's pickle layout")
    args = ap.parse_args()
    if args.self_test:
        out = self_test()
        if args.out:
            np.savez(args.out, **out)
            print(f"wrote {args.out}")
        return
    if not (args.model and args.out):
        ap.error("give MODEL and --out (or --self-test)")
    out = convert(load(args.model))
    np.savez(args.out, **out)
    shapes = ", ".join(f"{k} {v.dtype.str}{list(v.shape)}" for k, v in out.items())
    print(f"wrote {args.out}: {shapes}")


if __name__ == "__main__":
    main()
