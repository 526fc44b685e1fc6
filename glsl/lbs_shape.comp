#version 450
// Shape blend, once per subject: v_shaped = v_template + shapedirs · β.
// The result is cached per subject; no frame ever repeats this work.
layout(local_size_x = 64) in;

layout(std430, set = 0, binding = 0) readonly buffer Template { float v_template[]; };   // [V*3]
layout(std430, set = 0, binding = 1) readonly buffer ShapeDirs { float shapedirs[]; };   // [V*3, S]
layout(std430, set = 0, binding = 2) readonly buffer Betas { float betas[]; };           // [S]
layout(std430, set = 0, binding = 3) writeonly buffer Shaped { float v_shaped[]; };      // [V*3]

layout(push_constant) uniform Push {
    uint num_verts;
    uint num_betas;
} pc;

void main() {
    uint i = gl_GlobalInvocationID.x;
    if (i >= pc.num_verts * 3u) return;
    float acc = v_template[i];
    for (uint s = 0u; s < pc.num_betas; ++s) {
        acc += shapedirs[i * pc.num_betas + s] * betas[s];
    }
    v_shaped[i] = acc;
}
