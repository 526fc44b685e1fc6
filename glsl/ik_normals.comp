#version 450
#extension GL_EXT_control_flow_attributes : require
// Stage 1 IK's marker term for a batch of frames: residuals, Jacobian and
// their reduction to the normal equations, on the device. It reads what
// glsl/skeleton_fk.comp wrote for the same frames with JAC = 1 (markers,
// joint centres, each axis's ground direction and derivative). One workgroup
// per frame. The CPU twin is FrameProblem::normal_equations (src/ik/mod.rs,
// f64); the formulas:
//
//   r_m = √w_m (p_m − target_m)
//   ∂r_m/∂x_c = √w_m Σ over the axes a on m's chain driven by x_c of
//               s'_a · (â_a × (p_m − o_a))   (rotation about joint centre o_a)
//               s'_a · â_a                    (translation)
//
// where s'_a is d(axis value)/d(x_c) through any couplers. Column NP of the
// shared block is the residual itself, so the upper triangle of
// [J r]ᵀ[J r] holds JᵀJ, Jᵀr and Σ w‖r‖² at once. Tasks go through shared
// memory TB at a time: each task's rows are built by the invocations that own
// its (task, column) groups, then every invocation adds its entries of the
// triangle over the block's rows.
layout(local_size_x = 64) in;

layout(constant_id = 0) const uint NT = 1u;   // marker tasks
layout(constant_id = 1) const uint NP = 1u;   // parameters (columns of J)
layout(constant_id = 2) const uint NM = 1u;   // model markers (stride of the FK output)
layout(constant_id = 3) const uint NJ = 1u;   // joint ops (stride of the FK output)
layout(constant_id = 4) const uint TB = 1u;   // tasks per shared block
// Array sizes as constants of their own (set by the host to the products
// shown): a specialisation-constant expression as an array length is an
// OpSpecConstantOp that naga, the interface cross-check, cannot read.
layout(constant_id = 5) const uint NA = 3u;   // TB · 3 · (NP + 1)
layout(constant_id = 6) const uint EPL = 1u;  // triangle entries per invocation: ceil(NE / 64)
layout(constant_id = 7) const uint NE = 1u;   // (NP + 1)(NP + 2) / 2

// Task table (fixed per model and task set), one uvec4 per entry:
//   tasks   NT × (model marker, first group, groups, 0)
//   groups  (column, first term, terms, task), task-major
//   terms   (joint centre index, axis slot = op · 6 + slot, translation?, 0)
layout(std430, set = 0, binding = 0) readonly buffer Table { uvec4 table[]; };
layout(std430, set = 0, binding = 1) readonly buffer Pairs { uint pairs[]; };       // [NE]: i | j << 16, i ≤ j
layout(std430, set = 0, binding = 2) readonly buffer Markers { float markers[]; };  // [F, NM, 3]
layout(std430, set = 0, binding = 3) readonly buffer Centres { float centres[]; };  // [F, NJ, 3]
layout(std430, set = 0, binding = 4) readonly buffer Axes { vec4 axes[]; };         // [F, NJ, 6]
layout(std430, set = 0, binding = 5) readonly buffer Targets { vec4 targets[]; };   // [F, NT]: xyz, √w (0: missing)
layout(std430, set = 0, binding = 6) writeonly buffer Out { float outv[]; };        // [F, NE]

layout(push_constant) uniform Push {
    uint num_frames;
    uint groups_base;   // NT
    uint terms_base;    // NT + groups
    uint pad;
} pc;

shared float A[NA]; // [3 TB][NP + 1]: √w J | √w r

vec3 marker(uint f, uint m) {
    uint at = 3u * (f * NM + m);
    return vec3(markers[at], markers[at + 1u], markers[at + 2u]);
}

vec3 centre(uint f, uint j) {
    uint at = 3u * (f * NJ + j);
    return vec3(centres[at], centres[at + 1u], centres[at + 2u]);
}

void main() {
    uint f = gl_WorkGroupID.x;
    if (f >= pc.num_frames) return;
    uint tid = gl_LocalInvocationID.x;
    uint NC = NP + 1u;
    float acc[EPL];
    uint pr[EPL];
    [[unroll]] for (uint e = 0u; e < EPL; ++e) {
        uint idx = tid + 64u * e;
        acc[e] = 0.0;
        pr[e] = idx < NE ? pairs[idx] : 0u;
    }
    for (uint b0 = 0u; b0 < NT; b0 += TB) {
        uint nt = min(TB, NT - b0);
        for (uint i = tid; i < NA; i += 64u) A[i] = 0.0;
        barrier();
        for (uint i = tid; i < nt; i += 64u) {
            vec4 tg = targets[f * NT + b0 + i];
            if (tg.w > 0.0) {
                vec3 r = tg.w * (marker(f, table[b0 + i].x) - tg.xyz);
                A[(3u * i) * NC + NP] = r.x;
                A[(3u * i + 1u) * NC + NP] = r.y;
                A[(3u * i + 2u) * NC + NP] = r.z;
            }
        }
        uvec4 last = table[b0 + nt - 1u];
        uint g_end = last.y + last.z;
        for (uint g = table[b0].y + tid; g < g_end; g += 64u) {
            uvec4 gr = table[pc.groups_base + g];
            float sw = targets[f * NT + gr.w].w;
            if (sw > 0.0) {
                vec3 p = marker(f, table[gr.w].x);
                vec3 d = vec3(0.0);
                for (uint e = gr.y; e < gr.y + gr.z; ++e) {
                    uvec4 tm = table[pc.terms_base + e];
                    vec4 ax = axes[f * NJ * 6u + tm.y];
                    d += tm.z == 0u ? ax.w * cross(ax.xyz, p - centre(f, tm.x)) : ax.w * ax.xyz;
                }
                uint row = 3u * (gr.w - b0);
                A[row * NC + gr.x] = sw * d.x;
                A[(row + 1u) * NC + gr.x] = sw * d.y;
                A[(row + 2u) * NC + gr.x] = sw * d.z;
            }
        }
        barrier();
        [[unroll]] for (uint e = 0u; e < EPL; ++e) {
            if (tid + 64u * e < NE) {
                uint i = pr[e] & 0xFFFFu;
                uint j = pr[e] >> 16u;
                float s = 0.0;
                for (uint row = 0u; row < 3u * nt; ++row) s += A[row * NC + i] * A[row * NC + j];
                acc[e] += s;
            }
        }
        barrier();
    }
    [[unroll]] for (uint e = 0u; e < EPL; ++e) {
        uint idx = tid + 64u * e;
        if (idx < NE) outv[f * NE + idx] = acc[e];
    }
}
