#version 450
#extension GL_ARB_gpu_shader_int64 : require
#extension GL_EXT_control_flow_attributes : require
#extension GL_EXT_scalar_block_layout : require
// Forward kinematics of an OpenSim model for a batch of frames, K consecutive
// frames per invocation, interpreting the flattened KinematicProgram (src/skeleton/fk.rs,
// src/skeleton/fk_gpu.rs):
//   q ← locks(q); slot = f(q[source]) for each coupler and each axis whose
//   function is not linear (scale folded into f);
//   for each joint op in topological order:
//     R = Π R(aᵢ·q[cᵢ] + bᵢ, âᵢ), p = Σ (aⱼ·q[cⱼ] + bⱼ) âⱼ,
//     X_G[child] = X_G[parent] · X_PF · (R, p) · X_MC;   centre = origin of X_G·X_PF·(R, p)
//   markers = X_G[body] · location.
// Why it is laid out so, measured on lavapipe (Mesa 22.3), which runs eight
// lanes as one SIMD vector and cannot branch around code: an `if` runs both
// sides under a mask, and a loop body runs at least once. So every line of an
// op's body costs every op, and the general function evaluation (pieces,
// knot search) lives in the slot loop, which runs once per
// function that needs it, not once per axis; the joint ops see only linear
// axes (Constant and LinearFunction, what most axes are), rotations and
// translations in loops of their own.
// The program is the same for every lane, but its addresses come from loop
// counters and from the program itself, which lavapipe cannot prove uniform: a
// uniform-buffer load would then loop over the lanes, so the program is a texel
// buffer (one SIMD gather per entry), and each entry fetched serves K frames.
// Spline knots and coefficients, indexed per frame (the interval depends on q),
// are a texel buffer too. Outputs are storage buffers: each store is a loop over
// the lanes with a bounds check per component, so a vec4 costs far less than
// three floats (about half of rgba32f imageStores, which convert the format lane
// by lane), and stores are most of this pass.
layout(local_size_x = 8) in;

layout(constant_id = 0) const uint NC = 1; // coordinates (≥ 1: stride of the q buffer)
layout(constant_id = 1) const uint NB = 1; // bodies including ground
layout(constant_id = 2) const uint NJ = 0; // joint ops (= joints)
layout(constant_id = 3) const uint NM = 0; // markers
layout(constant_id = 4) const uint NL = 0; // locked coordinates
layout(constant_id = 5) const uint NK = 0; // slot functions: couplers, then non-linear axes
layout(constant_id = 6) const uint NF = 0; // functions
layout(constant_id = 7) const uint ND = 1; // derived slots: locked and coupled coordinates, then function axes (≥ 1: stride)
// 1: also write what a Jacobian needs (the IK normals pass, glsl/ik_normals.comp):
// every axis's direction in ground and d(axis value)/d(its chain's free
// coordinate), and each derived slot's derivative along its coupler chain.
// 0 (plain FK): those stores, and the derivatives feeding them, are dead code.
layout(constant_id = 8) const uint JAC = 0;
// The model's most inner knots and highest degree over all its functions: the
// knot search and Horner's rule are unrolled to these (every piece is padded
// with zero coefficients to MAXD + 1), so that they are straight-line selects.
layout(constant_id = 9) const uint MAXK = 0;
layout(constant_id = 10) const uint MAXD = 0;

// Sections of prog[], in this order (every entry one uvec4; floats as bits):
//   header   1 × (first ground marker, ground markers, 0, 0)
//   locks    NL × (slot, value)
//   slot fns NK × (source, slot, function): couplers in dependency order, then
//            every axis whose function is neither Constant nor LinearFunction
// A source is (index << 1) | derived: derived slot `index`, else input coordinate
// `index`. Only locked and coupled coordinates and function axes get a slot
// (written once, read back); every other coordinate is read straight from the
// input texel buffer.
//   ops      NJ × 20: (parent body, child body, rotations | translations << 4 | parent
//                     from << 8 | keep << 12, joint index): see main() for `from` and `keep`,
//                     X_PF rows [r | p] ×3, X_MC rows ×3,
//                     axes ×6, two entries each: (â, has source << 1 | source << 2), (a, b, 0, 0)
//                     for the value a·q[source] + b (q = 0 without a source): rotations
//                     in the joint's order, then translations,
//                     (first marker on the child body, markers on it)
//   markers  NM × (location xyz, model marker or ~0 for padding), grouped by
//            body, each body's padded to an even count; entry i is output slot
//            i, and slots are stored in pairs (six floats, one store)
//   funcs    NF × (n, degree, offset, flags: 1 NaN gives NaN, 2 constant pieces):
//            n knots at pieces[offset], then n right-at-knot flags (0 or 1), then
//            n+1 pieces of MAXD+1 coefficients (lowest first, in t − origin, zero
//            above the function's degree): piece 0 for t ≤ x₀ (origin x₀), piece
//            k+1 on [x_k, x_k+1] (origin x_k), piece n for t ≥ x_n−1 (origin x_n−1)
// Body transforms stay in registers where the host found room (the last body
// and three slots) and are read back from the output buffer otherwise: a load
// is a loop over the lanes, most of this pass's time when every branching
// joint paid for one. Arrays over the K frames are indexed only by
// constant-trip loops, which are unrolled into registers.
const uint LOCKS = 1u;
const uint COUPLERS = LOCKS + NL;
const uint OPS = COUPLERS + NK;
const uint OP_SLOTS = 20u;
const uint MARKERS = OPS + OP_SLOTS * NJ;
const uint FUNCS = MARKERS + NM;

layout(set = 0, binding = 0) uniform usamplerBuffer program;                 // the entries below
uvec4 P(uint i) { return texelFetch(program, int(i)); }
layout(set = 0, binding = 1) uniform samplerBuffer pieces;                  // spline data, f32
// Per-frame scalars come in groups of the K = 4 frames of one invocation, one
// vec4 each: one fetch, load or store instead of four.
layout(set = 0, binding = 2) uniform samplerBuffer coords;                  // [F/4, NC] rgba32f
// A body's rows [R | p] are three vec4s, stored as two u64vec3 (scalar layout,
// no padding): two store loops over the lanes instead of three.
layout(scalar, set = 0, binding = 3) buffer Bodies { u64vec3 bodies[]; };          // [F, NB, 3] rows [R | p]
// Markers as pairs of xyz, three 64-bit words (scalar layout): one store loop
// over the lanes per two markers instead of one per marker. By-body slot order;
// the host puts them back in model order.
layout(scalar, set = 0, binding = 4) writeonly buffer Markers { u64vec3 markers[]; }; // [F, NM/2]
// Joint centres are vec4 (w = 1): one store loop over the lanes instead of three.
layout(std430, set = 0, binding = 5) writeonly buffer Centres { u64vec2 centres[]; }; // [F, NJ], model joint order
layout(std430, set = 0, binding = 6) buffer Derived { u64vec2 derived[]; };            // [F/4, ND] slot values
// With JAC: [F, NJ, 6] (ground direction, d value / d free coordinate) per axis slot
// of each op (program order), and [F/4, ND] (as Derived) d(slot)/d(the free
// coordinate its coupler chain starts from); 0 for locked slots.
layout(std430, set = 0, binding = 7) writeonly buffer Axes { u64vec2 axes[]; };
layout(std430, set = 0, binding = 8) buffer DerivedD { u64vec2 derived_d[]; };

layout(push_constant) uniform Push {
    uint num_frames;
} pc;

// Frames per invocation: program fetches are shared by K frames, and the
// per-frame scalars (coordinates, slots) come as one vec4 per K = 4 frames.
const uint K = 4u;

float piece(uint i) { return texelFetch(pieces, int(i)).x; }

// Branch-free choices. glslang compiles `c ? a : b`, `&&` and `||` to
// branches, whose both sides lavapipe runs under a mask; mix() with a bool is
// one vector select (OpSelect), with no optimiser needed to turn it back.
mat3 pick(mat3 a, mat3 b, bool c) {
    bvec3 m = bvec3(c);
    return mat3(mix(a[0], b[0], m), mix(a[1], b[1], m), mix(a[2], b[2], m));
}
vec3 pick(vec3 a, vec3 b, bool c) { return mix(a, b, bvec3(c)); }

// Function fi at the K arguments t, and its derivative dv (Horner's rule for
// the value and its derivative together). Every kind is polynomial pieces
// between knots (src/skeleton/fk_gpu.rs, FlatFunction), so there is one path.
// Inner knot i (if the function has it) of the function at pieces[off] with n
// knots: the frames past it (or on it, where the knot says right) move to the
// piece after it.
void knot(uint off, uint n, uint i, vec4 t, inout uvec4 pi, inout vec4 origin) {
    uint at = off + min(i, n - 1u);
    float xi = piece(at);
    uint right = uint(piece(at + n) != 0.0);
    uvec4 m = uvec4(greaterThan(t, vec4(xi))) | (uvec4(equal(t, vec4(xi))) * right);
    bvec4 past = bvec4(m * uint(i + 1u < n));
    pi = mix(pi, uvec4(i + 1u), past);
    origin = mix(origin, vec4(xi), past);
}

void eval_fn(uint fi, in float ta[K], out float v[K], out float dv[K]) {
    uvec4 h = P(FUNCS + fi); // (knots n, degree, offset, flags: 1 NaN gives NaN, 2 constant pieces)
    uint n = h.x;
    uint off = h.z;
    float x0 = piece(off);
    float xn = piece(off + n - 1u);
    // The K = 4 frames as one vec4: per-frame arrays in a function are kept in
    // memory by lavapipe and written lane by lane; vectors stay in registers.
    vec4 t = vec4(ta[0], ta[1], ta[2], ta[3]);
    // Each frame's piece and its origin: count the inner knots below t (or on
    // it, where the knot says right), one fetch per knot shared by the K
    // frames and all lanes; unrolled to the model's most inner knots (at most
    // 32, then a loop), so that it is straight-line selects.
    uvec4 pi = uvec4(1u);
    vec4 origin = vec4(x0);
    const uint UNROLLED = MAXK < 32u ? MAXK : 32u;
    [[unroll]] for (uint i = 1u; i <= UNROLLED; ++i) knot(off, n, i, t, pi, origin);
    // Longer splines: the rest as a loop (compiled only for such models).
    if (MAXK > 32u)
        for (uint i = 33u; i + 1u < n; ++i) knot(off, n, i, t, pi, origin);
    bvec4 lo = lessThanEqual(t, vec4(x0));
    bvec4 hi = bvec4(uvec4(not(lo)) * uvec4(greaterThanEqual(t, vec4(xn))));
    pi = mix(mix(pi, uvec4(n), hi), uvec4(0u), lo);
    origin = mix(mix(origin, vec4(xn), hi), vec4(x0), lo);
    uvec4 base = off + 2u * n + pi * (MAXD + 1u);
    vec4 dx = mix(t - origin, vec4(0.0), bvec4((h.w & 2u) != 0u));
    vec4 y = vec4(piece(base.x + MAXD), piece(base.y + MAXD), piece(base.z + MAXD), piece(base.w + MAXD));
    vec4 dy = vec4(0.0);
    [[unroll]] for (uint i = MAXD; i > 0u; --i) {
        if (JAC != 0u) dy = dy * dx + y;
        uvec4 c = base + (i - 1u);
        y = y * dx + vec4(piece(c.x), piece(c.y), piece(c.z), piece(c.w));
    }
    bvec4 nan = bvec4(uvec4(isnan(t)) * uint((h.w & 1u) != 0u));
    y = mix(y, t, nan);
    v[0] = y.x; v[1] = y.y; v[2] = y.z; v[3] = y.w;
    dv[0] = dy.x; dv[1] = dy.y; dv[2] = dy.z; dv[3] = dy.w;
}

// SimTK::Rotation(angle, unit axis), column-major.
mat3 axis_angle(vec3 a, float angle) {
    float s = sin(angle);
    float c = cos(angle);
    float t = 1.0 - c;
    return mat3(t * a.x * a.x + c, t * a.x * a.y + s * a.z, t * a.x * a.z - s * a.y,
                t * a.x * a.y - s * a.z, t * a.y * a.y + c, t * a.y * a.z + s * a.x,
                t * a.x * a.z + s * a.y, t * a.y * a.z - s * a.x, t * a.z * a.z + c);
}

vec3 bits3(uvec4 v) { return uintBitsToFloat(v.xyz); }



// Three row entries [r | p] starting at P(at).
void load_transform(uint at, out mat3 R, out vec3 p) {
    vec4 r0 = uintBitsToFloat(P(at));
    vec4 r1 = uintBitsToFloat(P(at + 1u));
    vec4 r2 = uintBitsToFloat(P(at + 2u));
    R = mat3(r0.x, r1.x, r2.x, r0.y, r1.y, r2.y, r0.z, r1.z, r2.z);
    p = vec3(r0.w, r1.w, r2.w);
}

// A vec4 as two 64-bit words: a store or load is a loop over the lanes with
// a bounds check per component, so two components cost about half of four.
u64vec2 pack4(vec4 v) {
    return u64vec2(packUint2x32(floatBitsToUint(v.xy)), packUint2x32(floatBitsToUint(v.zw)));
}

vec4 unpack4(u64vec2 w) {
    return uintBitsToFloat(uvec4(unpackUint2x32(w.x), unpackUint2x32(w.y)));
}

void store_body(uint f, uint b, mat3 R, vec3 p) {
    int at = int((f * NB + b) * 2u);
    u64vec2 r0 = pack4(vec4(R[0][0], R[1][0], R[2][0], p.x));
    u64vec2 r1 = pack4(vec4(R[0][1], R[1][1], R[2][1], p.y));
    u64vec2 r2 = pack4(vec4(R[0][2], R[1][2], R[2][2], p.z));
    bodies[at] = u64vec3(r0, r1.x);
    bodies[at + 1] = u64vec3(r1.y, r2);
}

void load_body(uint f, uint b, out mat3 R, out vec3 p) {
    int at = int((f * NB + b) * 2u);
    u64vec3 a = bodies[at], c = bodies[at + 1];
    vec4 r0 = unpack4(a.xy);
    vec4 r1 = unpack4(u64vec2(a.z, c.x));
    vec4 r2 = unpack4(c.yz);
    R = mat3(r0.x, r1.x, r2.x, r0.y, r1.y, r2.y, r0.z, r1.z, r2.z);
    p = vec3(r0.w, r1.w, r2.w);
}

// Source `src` of group g's K frames (frames past the batch hold whatever the
// padding holds; nothing of theirs is stored).
void q_at(uint g, uint src, out float v[K]) {
    uint i = src >> 1u;
    vec4 x;
    if ((src & 1u) != 0u) {
        x = unpack4(derived[g * ND + i]);
    } else {
        x = texelFetch(coords, int(g * NC + i));
    }
    for (uint k = 0u; k < K; ++k) v[k] = x[k];
}

void store_derived(uint g, uint slot, float v[K]) {
    derived[g * ND + slot] = pack4(vec4(v[0], v[1], v[2], v[3]));
}

// d(source)/d(its chain's free coordinate): 1 for an input coordinate.
void dq_at(uint g, uint src, out float v[K]) {
    vec4 x = vec4(1.0);
    if ((src & 1u) != 0u) x = unpack4(derived_d[g * ND + (src >> 1u)]);
    for (uint k = 0u; k < K; ++k) v[k] = x[k];
}

void store_derived_d(uint g, uint slot, float v[K]) {
    derived_d[g * ND + slot] = pack4(vec4(v[0], v[1], v[2], v[3]));
}

// Slots i and i + 1 (i even) of frame f.
void store_markers(uint f, uint i, vec3 a, vec3 b) {
    uvec3 u = floatBitsToUint(a), w = floatBitsToUint(b);
    markers[(f * NM + i) >> 1u] = u64vec3(packUint2x32(u.xy), packUint2x32(uvec2(u.z, w.x)), packUint2x32(w.yz));
}

void store_centre(uint f, uint i, vec3 v) {
    centres[f * NJ + i] = pack4(vec4(v, 1.0));
}

// Axis entry `e` of invocation g's K frames: its value a·q + b and, with JAC,
// d(value)/d(its chain's free coordinate).
void axis_value(uint g, uvec4 e, uvec4 lin, out float s[K], out float ds[K]) {
    float t[K], dt[K];
    if ((e.w & 2u) == 0u) {
        for (uint k = 0u; k < K; ++k) {
            t[k] = 0.0;
            dt[k] = 0.0;
        }
    } else {
        q_at(g, e.w >> 2u, t);
        if (JAC != 0u) dq_at(g, e.w >> 2u, dt);
    }
    float a = uintBitsToFloat(lin.x);
    float b = uintBitsToFloat(lin.y);
    for (uint k = 0u; k < K; ++k) {
        s[k] = a * t[k] + b;
        ds[k] = JAC != 0u ? a * dt[k] : 0.0; // JAC is constant: no branch survives
    }
}

void main() {
    uint g = gl_GlobalInvocationID.x;
    uint f0 = g * K;
    if (f0 >= pc.num_frames) return;
    uint n = min(K, pc.num_frames - f0); // frames of this invocation in the batch
    for (uint i = 0u; i < NL; ++i) {
        uvec4 l = P(LOCKS + i);
        float v[K];
        for (uint k = 0u; k < K; ++k) v[k] = uintBitsToFloat(l.y);
        store_derived(g, l.x, v);
        if (JAC != 0u) {
            for (uint k = 0u; k < K; ++k) v[k] = 0.0;
            store_derived_d(g, l.x, v);
        }
    }
    for (uint i = 0u; i < NK; ++i) {
        uvec4 c = P(COUPLERS + i);
        float t[K], v[K], dv[K];
        q_at(g, c.x, t);
        eval_fn(c.z, t, v, dv);
        store_derived(g, c.y, v);
        if (JAC != 0u) {
            float dt[K];
            dq_at(g, c.x, dt);
            for (uint k = 0u; k < K; ++k) dv[k] *= dt[k];
            store_derived_d(g, c.y, dv);
        }
    }
    // Body transforms for each frame kept in registers: the last one produced
    // (a chain's next joint is usually its child), and three slots for bodies
    // a later joint names as its parent (the host assigns them).
    mat3 R[K], S0[K], S1[K], S2[K];
    vec3 p[K], s0[K], s1[K], s2[K];
    for (uint k = 0u; k < K; ++k) {
        R[k] = mat3(1.0);
        p[k] = vec3(0.0);
        S0[k] = S1[k] = S2[k] = R[k];
        s0[k] = s1[k] = s2[k] = p[k];
        if (k < n) store_body(f0 + k, 0u, R[k], p[k]);
    }
    uvec4 gm = P(0u);
    for (uint m = gm.x; m < gm.x + gm.y; m += 2u) {
        vec3 a = bits3(P(MARKERS + m)), b = bits3(P(MARKERS + m + 1u));
        for (uint k = 0u; k < n; ++k) store_markers(f0 + k, m, a, b);
    }
    for (uint o = 0u; o < NJ; ++o) {
        uint at = OPS + OP_SLOTS * o;
        uvec4 h = P(at);
        mat3 Rpf, Rmc;
        vec3 ppf, pmc;
        load_transform(at + 1u, Rpf, ppf);
        load_transform(at + 4u, Rmc, pmc);
        // X_G·X_PF for each frame. The parent: 0 ground, 1 the last body, 2–4 a
        // slot, 15 from memory (more bodies waiting than slots).
        uint from = (h.z >> 8u) & 15u;
        mat3 Rf[K];
        vec3 pf[K];
        for (uint k = 0u; k < K; ++k) {
            mat3 Rm15 = mat3(1.0);
            vec3 pm15 = vec3(0.0);
            if (from == 15u) load_body(f0 + min(k, n - 1u), h.x, Rm15, pm15);
            mat3 Rgp = pick(mat3(1.0), R[k], from == 1u);
            vec3 pgp = pick(vec3(0.0), p[k], from == 1u);
            Rgp = pick(Rgp, S0[k], from == 2u);
            pgp = pick(pgp, s0[k], from == 2u);
            Rgp = pick(Rgp, S1[k], from == 3u);
            pgp = pick(pgp, s1[k], from == 3u);
            Rgp = pick(Rgp, S2[k], from == 4u);
            pgp = pick(pgp, s2[k], from == 4u);
            Rgp = pick(Rgp, Rm15, from == 15u);
            pgp = pick(pgp, pm15, from == 15u);
            Rf[k] = Rgp * Rpf;
            pf[k] = Rgp * ppf + pgp;
        }
        // X_FM(q): each axis entry and its function serve the K frames.
        mat3 Rm[K];
        vec3 pm[K];
        for (uint k = 0u; k < K; ++k) {
            Rm[k] = mat3(1.0);
            pm[k] = vec3(0.0);
        }
        uint nrot = h.z & 15u;
        uint ntr = (h.z >> 4u) & 15u;
        // Rotations compose in the joint's order; a rotation turns about its axis
        // as the earlier rotations left it.
        for (uint a = 0u; a < nrot; ++a) {
            uvec4 e = P(at + 7u + 2u * a);
            float s[K], ds[K];
            axis_value(g, e, P(at + 8u + 2u * a), s, ds);
            vec3 axis = bits3(e);
            for (uint k = 0u; k < K; ++k) {
                if (JAC != 0u && k < n) axes[((f0 + k) * NJ + o) * 6u + a] = pack4(vec4(Rf[k] * (Rm[k] * axis), ds[k]));
                Rm[k] = Rm[k] * axis_angle(axis, s[k]);
            }
        }
        // Translations add along their axes in F.
        for (uint a = nrot; a < nrot + ntr; ++a) {
            uvec4 e = P(at + 7u + 2u * a);
            float s[K], ds[K];
            axis_value(g, e, P(at + 8u + 2u * a), s, ds);
            vec3 axis = bits3(e);
            for (uint k = 0u; k < K; ++k) {
                if (JAC != 0u && k < n) axes[((f0 + k) * NJ + o) * 6u + a] = pack4(vec4(Rf[k] * axis, ds[k]));
                pm[k] += s[k] * axis;
            }
        }
        uvec4 mr = P(at + 19u);
        uint keep = (h.z >> 12u) & 3u; // the child goes to slot keep − 1 too
        for (uint k = 0u; k < K; ++k) {
            mat3 Rgm = Rf[k] * Rm[k];
            vec3 pgm = Rf[k] * pm[k] + pf[k];
            R[k] = Rgm * Rmc;
            p[k] = Rgm * pmc + pgm;
            S0[k] = pick(S0[k], R[k], keep == 1u);
            s0[k] = pick(s0[k], p[k], keep == 1u);
            S1[k] = pick(S1[k], R[k], keep == 2u);
            s1[k] = pick(s1[k], p[k], keep == 2u);
            S2[k] = pick(S2[k], R[k], keep == 3u);
            s2[k] = pick(s2[k], p[k], keep == 3u);
            if (k < n) {
                store_centre(f0 + k, h.w, pgm);
                store_body(f0 + k, h.y, R[k], p[k]);
            }
        }
        for (uint m = mr.x; m < mr.x + mr.y; m += 2u) {
            vec3 a = bits3(P(MARKERS + m)), b = bits3(P(MARKERS + m + 1u));
            for (uint k = 0u; k < K; ++k)
                if (k < n) store_markers(f0 + k, m, R[k] * a + p[k], R[k] * b + p[k]);
        }
    }
}
