#version 450
// Linear blend skinning with the top-K influences of each vertex, batched over
// frames: one invocation owns one vertex for a run of frames, so the vertex's
// rest position, weights and pose-corrective rows are read once and reused.
//   v_posed = v_shaped + Σ_p posedirs[v, p] · feat[f, p]   (when num_feat > 0)
//   v_out   = (Σ_k w_k A[f, j_k]) · [v_posed, 1] + transl[f]
layout(local_size_x = 64) in;

layout(std430, set = 0, binding = 0) readonly buffer Shaped { float v_shaped[]; };     // [V*3]
layout(std430, set = 0, binding = 1) readonly buffer SkinIdx { uint skin_idx[]; };     // [V, K]
layout(std430, set = 0, binding = 2) readonly buffer SkinW { float skin_w[]; };        // [V, K]
layout(std430, set = 0, binding = 3) readonly buffer Transforms { float xf[]; };       // [F, J, 12]
layout(std430, set = 0, binding = 4) readonly buffer Transl { float transl[]; };       // [F, 3]
layout(std430, set = 0, binding = 5) readonly buffer PoseDirs { float posedirs[]; };   // [V, P, 3]
layout(std430, set = 0, binding = 6) readonly buffer Feat { float feat[]; };           // [F, P]
layout(std430, set = 0, binding = 7) writeonly buffer Out { float v_out[]; };          // [F, V*3]

layout(push_constant) uniform Push {
    uint num_verts;
    uint num_joints;
    uint num_frames;
    uint k;
    uint num_feat;
    uint frames_per_invocation;
} pc;

const uint TILE = 8u;

void main() {
    uint v = gl_GlobalInvocationID.x;
    if (v >= pc.num_verts) return;
    uint f_begin = gl_GlobalInvocationID.y * pc.frames_per_invocation;
    uint f_end = min(pc.num_frames, f_begin + pc.frames_per_invocation);
    vec3 rest = vec3(v_shaped[3u * v], v_shaped[3u * v + 1u], v_shaped[3u * v + 2u]);
    uint P = pc.num_feat;
    for (uint f0 = f_begin; f0 < f_end; f0 += TILE) {
        uint n = min(TILE, f_end - f0);
        vec3 posed[TILE];
        for (uint i = 0u; i < TILE; ++i) posed[i] = rest;
        // Pose correctives for a tile of frames: each posedirs row is loaded once per tile.
        for (uint p = 0u; p < P; ++p) {
            uint b = 3u * (v * P + p);
            vec3 d = vec3(posedirs[b], posedirs[b + 1u], posedirs[b + 2u]);
            for (uint i = 0u; i < n; ++i) posed[i] += feat[(f0 + i) * P + p] * d;
        }
        for (uint i = 0u; i < n; ++i) {
            uint f = f0 + i;
            vec4 r0 = vec4(0.0), r1 = vec4(0.0), r2 = vec4(0.0);
            for (uint q = 0u; q < pc.k; ++q) {
                float w = skin_w[v * pc.k + q];
                uint b = 12u * (f * pc.num_joints + skin_idx[v * pc.k + q]);
                r0 += w * vec4(xf[b], xf[b + 1u], xf[b + 2u], xf[b + 3u]);
                r1 += w * vec4(xf[b + 4u], xf[b + 5u], xf[b + 6u], xf[b + 7u]);
                r2 += w * vec4(xf[b + 8u], xf[b + 9u], xf[b + 10u], xf[b + 11u]);
            }
            vec4 h = vec4(posed[i], 1.0);
            uint o = 3u * (f * pc.num_verts + v);
            v_out[o] = dot(r0, h) + transl[3u * f];
            v_out[o + 1u] = dot(r1, h) + transl[3u * f + 1u];
            v_out[o + 2u] = dot(r2, h) + transl[3u * f + 2u];
        }
    }
}
