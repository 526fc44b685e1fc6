"""Blender baseline for `odah bench render`: renders the same skater mesh
sequence through the same camera on a plane, headless, and prints the
seconds per frame as one JSON line. Run by odah (or by hand):

    blender -b --factory-startup --python tools/bench_blender.py -- \
        MESH_DIR CAMERA.json EEVEE|WORKBENCH SAMPLES OUT_DIR FRAMES

MESH_DIR: meta.json {"frames", "verts", "faces"}, vertices.f32 [F,V,3]
little-endian float32 (OpenSim ground: y up) and faces.u32 [T,3] — plain
binaries, because Debian's Blender runs the system Python without numpy.
CAMERA.json: {"K": 3x3, "R": 3x3, "t": [3], "width", "height"} (OpenCV,
world -> camera). Blender's world is z up: (x, y, z)_blender = (x, -z, y).
"""
import json
import os
import sys
import time

from array import array

import bpy
from mathutils import Matrix

argv = sys.argv[sys.argv.index("--") + 1:]
mesh_path, cam_path, engine, samples, out_dir, nframes = argv[0], argv[1], argv[2], int(argv[3]), argv[4], int(argv[5])
meta = json.load(open(os.path.join(mesh_path, "meta.json")))
nv, nt = meta["verts"], meta["faces"]
flat = array("f")
with open(os.path.join(mesh_path, "vertices.f32"), "rb") as fh:
    flat.frombytes(fh.read())
fidx = array("I")
with open(os.path.join(mesh_path, "faces.u32"), "rb") as fh:
    fidx.frombytes(fh.read())
faces = [tuple(fidx[3 * i:3 * i + 3]) for i in range(nt)]
cam = json.load(open(cam_path))


def frame_coords(f):
    # (x, y, z) OpenSim -> (x, -z, y) Blender, flattened.
    out = array("f")
    base = 3 * nv * f
    for i in range(nv):
        x, y, z = flat[base + 3 * i], flat[base + 3 * i + 1], flat[base + 3 * i + 2]
        out.extend((x, -z, y))
    return out


scene = bpy.context.scene
for ob in list(bpy.data.objects):
    bpy.data.objects.remove(ob, do_unlink=True)

v0 = frame_coords(0)
me = bpy.data.meshes.new("skater")
me.from_pydata([tuple(v0[3 * i:3 * i + 3]) for i in range(nv)], [], faces)
me.update()
skater = bpy.data.objects.new("skater", me)
scene.collection.objects.link(skater)
cx = sum(v0[0::3]) / nv
cy = sum(v0[1::3]) / nv
bpy.ops.mesh.primitive_plane_add(size=60.0, location=(cx, cy, 0.0))

# Camera: OpenCV world->camera (R, t) to a Blender camera pose:
# camera->world = B · Rᵀ · diag(1, -1, -1), centre B · (-Rᵀ t), B the axis change.
R = Matrix(cam["R"])
t = cam["t"]
B = Matrix(((1.0, 0.0, 0.0), (0.0, 0.0, -1.0), (0.0, 1.0, 0.0)))
Rt = R.transposed()
flip = Matrix(((1.0, 0.0, 0.0), (0.0, -1.0, 0.0), (0.0, 0.0, -1.0)))
rot = B @ Rt @ flip
from mathutils import Vector
centre = B @ (Rt @ Vector((-t[0], -t[1], -t[2])))
c2w = Matrix.Identity(4)
for i in range(3):
    for j in range(3):
        c2w[i][j] = rot[i][j]
    c2w[i][3] = centre[i]
cd = bpy.data.cameras.new("cam")
cd.sensor_fit = "HORIZONTAL"
cd.sensor_width = 36.0
cd.lens = cam["K"][0][0] / cam["width"] * 36.0
co = bpy.data.objects.new("cam", cd)
co.matrix_world = c2w
scene.collection.objects.link(co)
scene.camera = co
sun = bpy.data.objects.new("sun", bpy.data.lights.new("sun", "SUN"))
sun.rotation_euler = (0.4, 0.2, 0.3)
scene.collection.objects.link(sun)

scene.render.resolution_x = cam["width"]
scene.render.resolution_y = cam["height"]
scene.render.resolution_percentage = 100
scene.render.image_settings.file_format = "PNG"
if engine == "EEVEE":
    scene.render.engine = "BLENDER_EEVEE"
    scene.eevee.taa_render_samples = samples
else:
    scene.render.engine = "BLENDER_WORKBENCH"
    scene.display.render_aa = str(samples)

times = []
for f in range(min(nframes, meta["frames"])):
    me.vertices.foreach_set("co", frame_coords(f))
    me.update()
    scene.render.filepath = os.path.join(out_dir, f"{engine}_{f:04d}.png")
    t0 = time.perf_counter()
    bpy.ops.render.render(write_still=True)
    times.append(time.perf_counter() - t0)
print("ODAH_BLENDER " + json.dumps({"engine": engine, "samples": samples, "seconds_per_frame": times}))
