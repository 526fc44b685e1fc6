#version 450
#extension GL_EXT_scalar_block_layout : require
#extension GL_EXT_control_flow_attributes : require
#extension GL_KHR_shader_subgroup_shuffle : require
// Linear blend skinning with each vertex's top-K influences, for a batch of
// frames:
//   v_posed = v_shaped + Σ_p posedirs[v, p] · feat[f, p]      (when P > 0)
//   v_out   = (Σ_k w[v, k] A[f, j(v, k)]) · [v_posed, 1] + transl[f]
// Without correctives one invocation owns one vertex for a run of frames.
// With them it owns B vertices (v, v + span, ...) for a run of frames taken
// in tiles of TILE, and the corrective blend is a small matrix product per
// tile: each posedirs texel is fetched once per tile, a step's eight features
// once per pair of frames for all B vertices.
//
// Per-lane inputs are texel buffers: a fetch is one SIMD gather on lavapipe (a
// storage-buffer load there loops over the lanes) and a cached fetch on GPUs.
// On lavapipe 22.3 a fetch is also a call that clobbers every vector register,
// so the corrective path makes few: B > 1 shares each posedirs fetch among
// TILE frames and each feature fetch among B vertices. The pose features are
// the same for every lane, but lavapipe broadcasts a uniform-buffer load only
// outside every loop and branch, and its subgroupBroadcast is a loop over the
// lanes (docs/lavapipe.md). So each of the first FETCH_LANES lanes fetches
// one feature, for two frames at once (an RG texel), and every lane takes the
// eight of a step from them with subgroupShuffle by a constant lane, which is
// one register permute there; the tile's translations are fetched once for
// all B slots. A GPU wants B = 1: the parallelism of one vertex per invocation.
//
// Without correctives on a CPU device the pass runs frame-major (FRAME_MAJOR):
// an invocation owns one frame, and a workgroup's 64 frames walk one chunk of
// vertices that share a joint set (body::lbs_gpu::frame_major_tables). The chunk's
// K skinning rows are then fetched once per frame for all its vertices,
// where vertex-major fetches 3K + 1 texels per vertex-frame; each vertex's
// position and weights are fetched by one of FETCH_LANES lanes and taken by
// the others with shuffles.
layout(local_size_x = 64) in;

layout(set = 0, binding = 0) uniform samplerBuffer v_shaped;   // RGBA32F [V] (xyz, padding)
// Vertex-major: each vertex's K joints and weights, R32UI [V*K] and R32F
// [V*K]. Frame-major: skin_idx holds the vertex order [V] (chunk by chunk)
// then per chunk (first, end, K skinning rows 1 + 3j of its joint set, padded
// with row 1); skin_w holds each ordered vertex's K weights in its chunk's
// joint order [V*K].
layout(set = 0, binding = 1) uniform usamplerBuffer skin_idx;
layout(set = 0, binding = 2) uniform samplerBuffer skin_w;
layout(set = 0, binding = 3) uniform samplerBuffer frames;     // RGBA32F [F*(1+3J)]: (transl,0), rows of A_j
// RGBA32F [V*P/4*3]: per vertex and group of four features, the four's x,
// then y, then z offsets (three fetches per group, no padding lane).
layout(set = 0, binding = 4) uniform samplerBuffer posedirs;
// RG32F [F/2, feat_stride]: texel (k, e) holds feature e of frames 2k and 2k+1.
layout(set = 0, binding = 5) uniform samplerBuffer feat;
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
// P, the pose features per frame rounded up to a multiple of 8 (0: no
// correctives), likewise fixed per model; the padding features are zero.
// The corrective loop takes eight features a step.
layout(constant_id = 1) const uint P = 0u;
// Vertices per invocation (1..8) and frames per tile on the corrective path.
layout(constant_id = 2) const uint B = 1u;
layout(constant_id = 3) const uint TILE = 16u;
// Lanes that fetch for the others to take by shuffle, a power of two up to 8
// and up to the subgroup size: with correctives a step's eight features
// (8 / FETCH_LANES fetches per pair of frames and step), frame-major the
// vertices of a step of FETCH_LANES.
layout(constant_id = 4) const uint FETCH_LANES = 8u;
// 1: frame-major (only without correctives; see the header).
layout(constant_id = 5) const uint FRAME_MAJOR = 0u;

// The blended rows [R | t] applied to x.
vec3 blended(vec4 r0, vec4 r1, vec4 r2, vec3 x) {
    vec4 h = vec4(x, 1.0);
    return vec3(dot(r0, h), dot(r1, h), dot(r2, h));
}

// The same plus the frame's translation; fb is the frame's first texel in `frames`.
vec3 place(vec4 r0, vec4 r1, vec4 r2, vec3 x, uint fb) {
    return blended(r0, r1, r2, x) + texelFetch(frames, int(fb)).xyz;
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

// The corrective path spells its B vertex slots out one by one, as macros
// over the slot number s (a literal; slots from B on fold away): an array of
// accumulators per slot stays in registers and spill slots, while a [B][TILE]
// or [B*TILE] array, even indexed only by unrolled loops, does not on
// lavapipe (B = 2: 160 against 85 ms; the flat array far slower still).
#define SLOTS(X) X(0) X(1) X(2) X(3) X(4) X(5) X(6) X(7)

// Start the tile: every frame's accumulator at the vertex's shaped position.
#define SLOT_START(s)                                                          \
    vec3 posed##s[TILE];                                                       \
    [[unroll]] for (uint i = 0u; i < TILE; ++i) posed##s[i] = rest[s];

// The slot's posedirs for features p..p+7: two groups, x, y, z each.
#define SLOT_FETCH(s)                                                          \
    vec4 dx##s##a, dy##s##a, dz##s##a, dx##s##b, dy##s##b, dz##s##b;           \
    if (s < B) {                                                               \
        int t = pd_at[s] + int(3u * p / 4u);                                   \
        dx##s##a = texelFetch(posedirs, t);                                    \
        dy##s##a = texelFetch(posedirs, t + 1);                                \
        dz##s##a = texelFetch(posedirs, t + 2);                                \
        dx##s##b = texelFetch(posedirs, t + 3);                                \
        dy##s##b = texelFetch(posedirs, t + 4);                                \
        dz##s##b = texelFetch(posedirs, t + 5);                                \
    }

// Frame fi of the tile: the slot's offsets for features p..p+7 (in ea, eb).
#define SLOT_ADD(s)                                                            \
    if (s < B) {                                                               \
        posed##s[fi] += vec3(dot(ea, dx##s##a), dot(ea, dy##s##a), dot(ea, dz##s##a)) \
                     + vec3(dot(eb, dx##s##b), dot(eb, dy##s##b), dot(eb, dz##s##b)); \
    }

// Blend the rows of [R | t] over the slot's influences, heaviest first, for
// the whole tile, and store (tr: the tile's translations): each influence's
// weight and joint are fetched once per tile. The list is zero-padded to K:
// the loop stops at the first zero weight, and a SIMD vector of vertices runs
// only as many steps as its longest list (on lavapipe a loop ends when every lane has left it; the code
// inside an if runs regardless). Measured against a per-frame blend with the
// influences held in registers (SMPL fixture, K = 8, 207 features, 256
// frames): skin pass 129-141 ms against 155-174 ms.
#define SLOT_BLEND(s)                                                          \
    if (s < B) {                                                               \
        uint vs = vert[s];                                                     \
        vec4 r0[TILE], r1[TILE], r2[TILE];                                     \
        [[unroll]] for (uint i = 0u; i < TILE; ++i) {                          \
            r0[i] = vec4(0.0);                                                 \
            r1[i] = vec4(0.0);                                                 \
            r2[i] = vec4(0.0);                                                 \
        }                                                                      \
        for (uint q = 0u; q < K; ++q) {                                        \
            float w = texelFetch(skin_w, int(vs * K + q)).x;                   \
            if (w == 0.0) break;                                               \
            uint row = 1u + 3u * texelFetch(skin_idx, int(vs * K + q)).x;      \
            [[unroll]] for (uint i = 0u; i < TILE; ++i) {                      \
                int at = int(fr[i] * stride + row);                            \
                r0[i] += w * texelFetch(frames, at);                           \
                r1[i] += w * texelFetch(frames, at + 1);                       \
                r2[i] += w * texelFetch(frames, at + 2);                       \
            }                                                                  \
        }                                                                      \
        bool mine = v < span && v + s * span < pc.num_verts;                   \
        [[unroll]] for (uint i = 0u; i < TILE; ++i) {                          \
            if (mine && c0 + i < c_end)                                        \
                v_out[fr[i] * pc.num_verts + vs] = blended(r0[i], r1[i], r2[i], posed##s[i]) + tr[i]; \
        }                                                                      \
    }

void main() {
    // Workgroups: x runs over the runs of frames, y over groups of vertices.
    // lavapipe hands each thread a contiguous range of workgroups, so this
    // order gives each whole groups of vertices with all their runs, and a
    // short last run costs every thread alike (y over runs gave one of two
    // threads all the full runs: 300 frames in runs of 256 and 44).
    uint v = gl_WorkGroupID.y * gl_WorkGroupSize.x + gl_LocalInvocationID.x;
    uint c_begin = gl_WorkGroupID.x * pc.frames_per_invocation;
    uint c_end = min(pc.num_frames, c_begin + pc.frames_per_invocation);
    uint stride = 1u + 3u * pc.num_joints;
    if (FRAME_MAJOR != 0u) {
        // Workgroups: x over groups of 64 frames, y over the chunks. Lanes past
        // the last frame repeat it and store nothing; all stay for the shuffles.
        uint f = gl_WorkGroupID.x * gl_WorkGroupSize.x + gl_LocalInvocationID.x;
        bool live = f < pc.num_frames;
        uint fb = min(f, pc.num_frames - 1u) * stride;
        uint head = pc.num_verts + gl_WorkGroupID.y * (2u + K);
        uint first = texelFetch(skin_idx, int(head)).x, end = texelFetch(skin_idx, int(head + 1u)).x;
        // The chunk's rows for this frame, fetched once for all its vertices.
        vec4 r0[K], r1[K], r2[K];
        [[unroll]] for (uint s = 0u; s < K; ++s) {
            int at = int(fb + texelFetch(skin_idx, int(head + 2u + s)).x);
            r0[s] = texelFetch(frames, at);
            r1[s] = texelFetch(frames, at + 1);
            r2[s] = texelFetch(frames, at + 2);
        }
        vec3 tr = texelFetch(frames, int(fb)).xyz;
        uint lane = gl_SubgroupInvocationID % FETCH_LANES;
        for (uint i = first; i < end; i += FETCH_LANES) {
            // Lane l fetches vertex i + l (the last one again past the end).
            uint at = min(i + lane, end - 1u);
            uint vid_l = texelFetch(skin_idx, int(at)).x;
            vec3 x_l = texelFetch(v_shaped, int(vid_l)).xyz;
            float w_l[K];
            [[unroll]] for (uint s = 0u; s < K; ++s) w_l[s] = texelFetch(skin_w, int(at * K + s)).x;
            [[unroll]] for (uint m = 0u; m < FETCH_LANES; ++m) {
                uint vid = subgroupShuffle(vid_l, m);
                vec3 x = vec3(subgroupShuffle(x_l.x, m), subgroupShuffle(x_l.y, m), subgroupShuffle(x_l.z, m));
                vec4 b0 = vec4(0.0), b1 = vec4(0.0), b2 = vec4(0.0);
                [[unroll]] for (uint s = 0u; s < K; ++s) {
                    float w = subgroupShuffle(w_l[s], m);
                    b0 += w * r0[s];
                    b1 += w * r1[s];
                    b2 += w * r2[s];
                }
                if (live && i + m < end) v_out[f * pc.num_verts + vid] = blended(b0, b1, b2, x) + tr;
            }
        }
        return;
    }
    if (P == 0u) {
        if (v >= pc.num_verts) return;
        vec3 rest = texelFetch(v_shaped, int(v)).xyz;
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
    // Slot s holds vertex v + s·span; past the last vertex a slot repeats it
    // and stores nothing. Every lane stays to the end: the feature shuffles
    // read the fetching lanes.
    uint span = (pc.num_verts + B - 1u) / B;
    uint lane = gl_SubgroupInvocationID % FETCH_LANES;
    uint vert[8];
    vec3 rest[8];
    int pd_at[8];
    [[unroll]] for (uint s = 0u; s < B; ++s) {
        vert[s] = min(v + s * span, pc.num_verts - 1u);
        rest[s] = texelFetch(v_shaped, int(vert[s])).xyz;
        pd_at[s] = int(3u * vert[s] * P / 4u);
    }
    // c_begin and TILE are even: a tile's frames pair up as the feature texels do.
    for (uint c0 = c_begin; c0 < c_end; c0 += TILE) {
        // Frames past the end repeat the last one and are not stored.
        uint fr[TILE];
        int fe[TILE];
        [[unroll]] for (uint i = 0u; i < TILE; ++i) {
            fr[i] = min(c0 + i, c_end - 1u);
            fe[i] = int((fr[i] >> 1u) * pc.feat_stride + lane);
        }
        SLOTS(SLOT_START)
        // Pose correctives for the tile, eight features a step, frames in pairs.
        for (uint p = 0u; p < P; p += 8u) {
            SLOTS(SLOT_FETCH)
            [[unroll]] for (uint i = 0u; i < TILE; i += 2u) {
                // Fetch r, lane l: feature p + r·FETCH_LANES + l of frames i, i + 1.
                vec2 fv[8u / FETCH_LANES];
                [[unroll]] for (uint r = 0u; r < 8u / FETCH_LANES; ++r)
                    fv[r] = texelFetch(feat, fe[i] + int(p + r * FETCH_LANES)).xy;
                [[unroll]] for (uint h = 0u; h < 2u; ++h) {
                    uint fi = i + h;
                    float e[8];
                    [[unroll]] for (uint m = 0u; m < 8u; ++m)
                        e[m] = subgroupShuffle(fv[m / FETCH_LANES][h], m % FETCH_LANES);
                    vec4 ea = vec4(e[0], e[1], e[2], e[3]), eb = vec4(e[4], e[5], e[6], e[7]);
                    SLOTS(SLOT_ADD)
                }
            }
        }
        // The tile's translations, fetched once for all B slots.
        vec3 tr[TILE];
        [[unroll]] for (uint i = 0u; i < TILE; ++i) tr[i] = texelFetch(frames, int(fr[i] * stride)).xyz;
        SLOTS(SLOT_BLEND)
    }
}
