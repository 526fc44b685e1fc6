#version 450
#extension GL_ARB_gpu_shader_int64 : require
#extension GL_EXT_scalar_block_layout : require
// Stage 1 IK's marker term for a batch of frames: residuals, Jacobian and
// their reduction to the normal equations, on the device. It reads what
// glsl/skeleton_fk.comp wrote for the same frames with JAC = 1 (markers,
// joint centres, each axis's ground direction and derivative). The CPU twin
// is FrameProblem::normal_equations (src/ik/mod.rs, f64).
//
// Column a of a marker's Jacobian is affine in the marker's position. Take
// p' = p − c, about the centre c of the joint that moves the marker's body.
// Then
//   ∂p/∂x_a = Ω_a × p' + B_a,
//   Ω_a = Σ s' ω       over the rotation axes driven by x_a,
//   B_a = Σ s' ω × (c − o) + Σ s' d
// where s' is d(axis value)/d(x_a) through any couplers, o is the axis's
// joint centre, and d runs over the translation axes. Ω_a and B_a are the
// same for every marker on the body, so a body's markers enter only
// through their weighted moments:
//   W = Σ w,  m = Σ w p',  M = Σ w p' p'ᵀ,  R = Σ w r,  S = Σ w p' × r,  C = Σ w ‖r‖²
// with r = p − target. Each entry then costs the same whatever the number
// of markers:
//   (JᵀJ)_ab = (Ω_a·Ω_b) tr M − Ω_aᵀ M Ω_b + m·(B_b × Ω_a + B_a × Ω_b) + W B_a·B_b
//   (Jᵀr)_a  = Ω_a·S + B_a·R,          cost = Σ_bodies C
// One invocation per frame, and the program (bodies, their tasks, column
// groups and axis terms) is the same for every invocation. Lavapipe runs
// the invocations of a SIMD group in lock step, so uniform loops keep every
// lane busy. Only the frame's own data is gathered per lane.
layout(local_size_x = 8) in;

layout(constant_id = 0) const uint NT = 1u;   // marker tasks (stride of targets)
layout(constant_id = 1) const uint NP = 1u;   // parameters (columns of J)
layout(constant_id = 2) const uint NM = 2u;   // marker slots of the FK output per frame (even)
layout(constant_id = 3) const uint NJ = 1u;   // joint ops (stride of the FK output)
layout(constant_id = 4) const uint NB = 1u;   // bodies that carry marker tasks
layout(constant_id = 5) const uint MAXG = 1u; // most column groups on one body
layout(constant_id = 6) const uint NE = 1u;   // (NP + 1)(NP + 2) / 2 entries of the packed upper triangle

// The program, one uvec4 per entry:
//   bodies  NB × (first task slot, tasks | groups << 16, first group, centre joint or ~0 for ground)
//   tasks   (task index, marker slot in the FK output, 0, 0), body-major
//   groups  (column, first term, terms, 0), body-major, columns ascending
//   terms   (joint centre index, axis slot = op · 6 + slot, translation?, 0)
// A texel buffer, as in skeleton_fk.comp: lavapipe cannot prove these loads
// uniform, and a texel fetch is one SIMD gather where a storage-buffer load
// is a bounds-checked load per lane.
layout(set = 0, binding = 0) uniform usamplerBuffer program;
uvec4 table(uint i) { return texelFetch(program, int(i)); }
// Every input is vec4s (points as glsl/skeleton_fk.comp writes them, w = 1),
// read as two 64-bit words: a load is a loop over the lanes with a bounds
// check per component on lavapipe, so two components cost about half of four.
// Markers as glsl/skeleton_fk.comp stores them: pairs of xyz slots, three
// 64-bit words each (scalar layout).
layout(scalar, set = 0, binding = 1) readonly buffer Markers { u64vec3 markers[]; };  // [F, NM/2]
layout(std430, set = 0, binding = 2) readonly buffer Centres { u64vec2 centres[]; };  // [F, NJ]
layout(std430, set = 0, binding = 3) readonly buffer Axes { u64vec2 axes[]; };         // [F, NJ, 6]
layout(std430, set = 0, binding = 4) readonly buffer Targets { u64vec2 targets[]; };   // [F, NT]: xyz, √w (0: missing)

vec4 unpack4(u64vec2 w) {
    return uintBitsToFloat(uvec4(unpackUint2x32(w.x), unpackUint2x32(w.y)));
}
layout(std430, set = 0, binding = 5) buffer Out { float outv[]; };                  // [F, NE]

layout(push_constant) uniform Push {
    uint num_frames;
    uint tasks_base;
    uint groups_base;
    uint terms_base;
} pc;

// Slot s of frame f (the pair's first or second half).
vec3 marker(uint f, uint s) {
    u64vec3 w = markers[(f * NM + s) >> 1u];
    uvec2 a = unpackUint2x32(w.x), b = unpackUint2x32(w.y), c = unpackUint2x32(w.z);
    return uintBitsToFloat(mix(uvec3(a, b.x), uvec3(b.y, c), bvec3((s & 1u) != 0u)));
}

vec3 centre(uint f, uint j) {
    return unpack4(centres[f * NJ + j]).xyz;
}

// Index of (i, j), i ≤ j, in the packed upper triangle of NP + 1 columns.
uint entry(uint i, uint j) {
    return i * (NP + 1u) - (i * (i - 1u)) / 2u + (j - i);
}

void main() {
    uint f = gl_GlobalInvocationID.x;
    if (f >= pc.num_frames) return;
    uint base = f * NE;
    for (uint e = 0u; e < NE; ++e) outv[base + e] = 0.0;
    vec3 gO[MAXG];
    vec3 gB[MAXG];
    float cost = 0.0;
    for (uint bi = 0u; bi < NB; ++bi) {
        uvec4 b = table(bi);
        uint nt = b.y & 0xFFFFu;
        uint ng = b.y >> 16u;
        vec3 c = b.w == 0xFFFFFFFFu ? vec3(0.0) : centre(f, b.w);
        // The body's weighted moments. A missing target has w = 0 and xyz = 0.
        float W = 0.0;
        vec3 m = vec3(0.0);
        vec3 R = vec3(0.0);
        vec3 S = vec3(0.0);
        vec3 Md = vec3(0.0); // M's diagonal xx, yy, zz
        vec3 Mo = vec3(0.0); // M's off-diagonal xy, xz, yz
        for (uint k = 0u; k < nt; ++k) {
            uvec4 ts = table(pc.tasks_base + b.x + k);
            vec4 tg = unpack4(targets[f * NT + ts.x]);
            float w = tg.w * tg.w;
            vec3 p = marker(f, ts.y);
            vec3 q = p - c;
            vec3 r = w > 0.0 ? p - tg.xyz : vec3(0.0);
            W += w;
            m += w * q;
            Md += w * q * q;
            Mo += w * vec3(q.x * q.y, q.x * q.z, q.y * q.z);
            R += w * r;
            S += w * cross(q, r);
            cost += w * dot(r, r);
        }
        for (uint g = 0u; g < ng; ++g) {
            uvec4 gr = table(pc.groups_base + b.z + g);
            vec3 O = vec3(0.0);
            vec3 B = vec3(0.0);
            for (uint t = gr.y; t < gr.y + gr.z; ++t) {
                uvec4 tm = table(pc.terms_base + t);
                vec4 ax = unpack4(axes[f * NJ * 6u + tm.y]);
                if (tm.z == 0u) {
                    O += ax.w * ax.xyz;
                    B += ax.w * cross(ax.xyz, c - centre(f, tm.x));
                } else {
                    B += ax.w * ax.xyz;
                }
            }
            gO[g] = O;
            gB[g] = B;
        }
        float trM = Md.x + Md.y + Md.z;
        for (uint a = 0u; a < ng; ++a) {
            uint ca = table(pc.groups_base + b.z + a).x;
            vec3 Oa = gO[a];
            vec3 Ba = gB[a];
            outv[base + entry(ca, NP)] += dot(Oa, S) + dot(Ba, R);
            for (uint bb = a; bb < ng; ++bb) {
                uint cb = table(pc.groups_base + b.z + bb).x;
                vec3 Ob = gO[bb];
                vec3 Bb = gB[bb];
                vec3 MOb = vec3(Md.x * Ob.x + Mo.x * Ob.y + Mo.y * Ob.z,
                                Mo.x * Ob.x + Md.y * Ob.y + Mo.z * Ob.z,
                                Mo.y * Ob.x + Mo.z * Ob.y + Md.z * Ob.z);
                float v = dot(Oa, Ob) * trM - dot(Oa, MOb) + dot(m, cross(Bb, Oa) + cross(Ba, Ob)) + W * dot(Ba, Bb);
                outv[base + entry(ca, cb)] += v;
            }
        }
    }
    outv[base + entry(NP, NP)] += cost;
}
