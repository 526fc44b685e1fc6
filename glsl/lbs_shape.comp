#version 450
// Shape blend, once per subject: v_shaped = v_template + shapedirs · β.
// The result is cached per subject; no frame ever repeats this work. Stored as
// vec4 so that the skinning pass loads a vertex in one access; w is padding,
// never read.
layout(local_size_x = 64) in;

layout(std430, set = 0, binding = 0) readonly buffer Template { float v_template[]; };   // [V*3]
layout(std430, set = 0, binding = 1) readonly buffer ShapeDirs { float shapedirs[]; };   // [V*3, S]
layout(std430, set = 0, binding = 2) readonly buffer Betas { float betas[]; };           // [S]
layout(std430, set = 0, binding = 3) writeonly buffer Shaped { vec4 v_shaped[]; };       // [V]

layout(push_constant) uniform Push {
    uint num_verts;
    uint num_betas;
} pc;

void main() {
    uint v = gl_GlobalInvocationID.x;
    if (v >= pc.num_verts) return;
    vec4 out_v = vec4(0.0);
    for (uint c = 0u; c < 3u; ++c) {
        uint i = 3u * v + c;
        float acc = v_template[i];
        for (uint s = 0u; s < pc.num_betas; ++s) {
            acc += shapedirs[i * pc.num_betas + s] * betas[s];
        }
        out_v[c] = acc;
    }
    v_shaped[v] = out_v;
}
