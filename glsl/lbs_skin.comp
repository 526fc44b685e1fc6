#version 450
#extension GL_EXT_scalar_block_layout : require
#extension GL_EXT_control_flow_attributes : require
// Linear blend skinning with each vertex's top-K influences, for a batch of
// frames. One invocation owns one vertex for a run of frames, taken in tiles
// of TILE frames, so its rest position is read once and its weights, joint
// indices and posedirs once per tile:
//   v_posed = v_shaped + Σ_p posedirs[v, p] · feat[f, p]      (when P > 0)
//   v_out   = (Σ_k w[v, k] A[f, j(v, k)]) · [v_posed, 1] + transl[f]
// Per-lane inputs are texel buffers: a fetch is one SIMD gather on lavapipe (a
// storage-buffer load there loops over the lanes) and a cached fetch on GPUs.
// The pose features are the same for every lane, but lavapipe 22.3 broadcasts
// a uniform-buffer load only outside every loop and branch (docs/ARCHITECTURE.md),
// so here it would load lane by lane, component by component (measured: most
// of this pass; fully unrolling the blend instead was 2-3x slower). They
// are a texel buffer too, four features a texel: one fetch serves the SIMD
// vector. (A subgroupBroadcast of a different feature per lane costs more on
// lavapipe 22.3: it finds the source lane with a loop over the lanes.)
layout(local_size_x = 64) in;

layout(set = 0, binding = 0) uniform samplerBuffer v_shaped;   // RGBA32F [V] (xyz, 1)
layout(set = 0, binding = 1) uniform usamplerBuffer skin_idx;  // R32UI [V*K]
layout(set = 0, binding = 2) uniform samplerBuffer skin_w;     // R32F [V*K]
layout(set = 0, binding = 3) uniform samplerBuffer frames;     // RGBA32F [F*(1+3J)]: (transl,0), rows of A_j
// RGBA32F [V*P/4*3]: per vertex and group of four features, the four's x,
// then y, then z offsets (three fetches per group, no padding lane).
layout(set = 0, binding = 4) uniform samplerBuffer posedirs;
layout(set = 0, binding = 5) uniform samplerBuffer feat;       // RGBA32F [F*feat_stride/4] (P used)
layout(scalar, set = 0, binding = 6) writeonly buffer Out { vec3 v_out[]; };  // [F, V]

layout(push_constant) uniform Push {
    uint num_verts;
    uint num_joints;
    uint num_frames;
    uint feat_stride;
    uint frames_per_invocation;
} pc;

// K, the influences per vertex (the length of each vertex's zero-padded
// list), is fixed when the pipeline is built: without correctives the
// per-vertex arrays are exactly K long and the influence loop unrolls.
layout(constant_id = 0) const uint K = 4u;
// P, the pose features per frame rounded up to a multiple of 4 (0: no
// correctives), likewise fixed per model; the padding features are zero.
layout(constant_id = 1) const uint P = 0u;
const uint TILE = 16u;

// The blended rows [R | t] applied to x, plus the frame's translation; fb is
// the frame's first texel in `frames`.
vec3 place(vec4 r0, vec4 r1, vec4 r2, vec3 x, uint fb) {
    vec4 h = vec4(x, 1.0);
    return vec3(dot(r0, h), dot(r1, h), dot(r2, h)) + texelFetch(frames, int(fb)).xyz;
}

// One frame of a vertex whose K influences are in registers (no correctives);
// fb as for place().
vec3 skin(uint fb, vec3 x, float w[K], uint row[K]) {
    vec4 r0 = vec4(0.0), r1 = vec4(0.0), r2 = vec4(0.0);
    for (uint q = 0u; q < K; ++q) {
        int b = int(fb + row[q]);
        r0 += w[q] * texelFetch(frames, b);
        r1 += w[q] * texelFetch(frames, b + 1);
        r2 += w[q] * texelFetch(frames, b + 2);
    }
    return place(r0, r1, r2, x, fb);
}

void main() {
    uint v = gl_GlobalInvocationID.x;
    if (v >= pc.num_verts) return;
    uint c_begin = gl_WorkGroupID.y * pc.frames_per_invocation;
    uint c_end = min(pc.num_frames, c_begin + pc.frames_per_invocation);
    uint stride = 1u + 3u * pc.num_joints;
    vec3 rest = texelFetch(v_shaped, int(v)).xyz;
    if (P == 0u) {
        // Weights and joints read once for all the invocation's frames, the
        // influence loop unrolled to K: measured faster here than the
        // corrective path's blend (default body, K = 4: 37-41 against 52-55 ms).
        float w[K];
        uint row[K];
        for (uint q = 0u; q < K; ++q) {
            w[q] = texelFetch(skin_w, int(v * K + q)).x;
            row[q] = 1u + 3u * texelFetch(skin_idx, int(v * K + q)).x;
        }
        for (uint f = c_begin; f < c_end; ++f) v_out[f * pc.num_verts + v] = skin(f * stride, rest, w, row);
        return;
    }
    for (uint c0 = c_begin; c0 < c_end; c0 += TILE) {
        // Frames past the end repeat the last one and are not stored.
        uint fr[TILE];
        vec3 posed[TILE];
        [[unroll]] for (uint i = 0u; i < TILE; ++i) {
            fr[i] = min(c0 + i, c_end - 1u);
            posed[i] = rest;
        }
        // Pose correctives for the tile: each posedirs texel is fetched once per tile.
        // Four features at a time: one texel of each frame's features per step.
        for (uint p = 0u; p < P; p += 4u) {
            int t = int(3u * (v * P + p) / 4u);
            vec4 dx = texelFetch(posedirs, t), dy = texelFetch(posedirs, t + 1), dz = texelFetch(posedirs, t + 2);
            [[unroll]] for (uint i = 0u; i < TILE; ++i) {
                vec4 e = texelFetch(feat, int((fr[i] * pc.feat_stride + p) >> 2u));
                posed[i] += vec3(dot(e, dx), dot(e, dy), dot(e, dz));
            }
        }
        // Blend the rows of [R | t] over the vertex's influences, heaviest first,
        // for the whole tile: each influence's weight and joint are fetched once
        // per tile and nothing per-vertex is held across the corrective loop.
        // The list is zero-padded to K: the loop stops at the first zero weight,
        // and a SIMD vector of vertices runs only as many steps as its longest
        // list (on lavapipe a loop ends when every lane has left it; the code
        // inside an if runs regardless). Measured against a per-frame blend with
        // the influences held in registers (SMPL fixture, K = 8, 207 features,
        // 256 frames): skin pass 129-141 ms against 155-174 ms.
        vec4 r0[TILE], r1[TILE], r2[TILE];
        [[unroll]] for (uint i = 0u; i < TILE; ++i) {
            r0[i] = vec4(0.0);
            r1[i] = vec4(0.0);
            r2[i] = vec4(0.0);
        }
        for (uint q = 0u; q < K; ++q) {
            float w = texelFetch(skin_w, int(v * K + q)).x;
            if (w == 0.0) break;
            uint row = 1u + 3u * texelFetch(skin_idx, int(v * K + q)).x;
            [[unroll]] for (uint i = 0u; i < TILE; ++i) {
                int b = int(fr[i] * stride + row);
                r0[i] += w * texelFetch(frames, b);
                r1[i] += w * texelFetch(frames, b + 1);
                r2[i] += w * texelFetch(frames, b + 2);
            }
        }
        [[unroll]] for (uint i = 0u; i < TILE; ++i) {
            if (c0 + i < c_end) v_out[fr[i] * pc.num_verts + v] = place(r0[i], r1[i], r2[i], posed[i], fr[i] * stride);
        }
    }
}
