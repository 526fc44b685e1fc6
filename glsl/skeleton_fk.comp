#version 450
// Forward kinematics of an OpenSim model for a batch of frames, one invocation
// per frame, interpreting the flattened KinematicProgram (src/skeleton/fk.rs,
// src/gpu/skeleton_fk.rs):
//   q ← locks(q); q[dep] = f(q[ind]) for each coupler (scale folded into f);
//   for each joint op in topological order:
//     R = Π R(fᵢ(q[cᵢ]), âᵢ), p = Σ fⱼ(q[cⱼ]) âⱼ,
//     X_G[child] = X_G[parent] · X_PF · (R, p) · X_MC;   centre = origin of X_G·X_PF·(R, p)
//   markers = X_G[body] · location.
// The program is the same for every lane, so it lives in a uniform buffer
// (broadcast loads); only spline knots/coefficients are indexed per lane (the
// interval depends on q), so they are a texel buffer (gathers). Outputs are
// storage texel buffers (SIMD scatters on lavapipe).
layout(local_size_x = 32) in;

layout(constant_id = 0) const uint NC = 1; // coordinates (≥ 1: stride of the q buffer)
layout(constant_id = 1) const uint NB = 1; // bodies including ground
layout(constant_id = 2) const uint NJ = 0; // joint ops (= joints)
layout(constant_id = 3) const uint NM = 0; // markers
layout(constant_id = 4) const uint NL = 0; // locked coordinates
layout(constant_id = 5) const uint NK = 0; // couplers
layout(constant_id = 6) const uint NF = 0; // functions

// Sections of prog[], in this order (every entry one uvec4; floats as bits):
//   locks    NL × (coordinate, value)
//   couplers NK × (independent, dependent, function)
//   ops      NJ × 13: header (parent body, child body, axes, joint index),
//                     X_PF rows [r | p] ×3, X_MC rows ×3, axes ×6 (â, kind | (coord+1) << 1 | fn << 16)
//   markers  NM × (location xyz, body)
//   funcs    NF × (kind, n, degree, offset)  kind 0: polynomial, n coefficients (highest
//            degree first) at pool[offset]; kind 1: piecewise, n knots at pieces[offset],
//            then n+1 pieces of degree+1 coefficients (lowest first, in t − origin):
//            piece 0 for t ≤ x₀ (origin x₀), piece k+1 on [x_k, x_k+1] (origin x_k),
//            piece n for t ≥ x_n−1 (origin x_n−1)
//   pool     polynomial coefficients, four floats per entry
const uint COUPLERS = NL;
const uint OPS = NL + NK;
const uint OP_SLOTS = 13u;
const uint MARKERS = OPS + OP_SLOTS * NJ;
const uint FUNCS = MARKERS + NM;
const uint POOL = FUNCS + NF;

layout(std140, set = 0, binding = 0) uniform Program { uvec4 prog[4096]; };
layout(set = 0, binding = 1) uniform samplerBuffer pieces;                    // spline data, f32
layout(set = 0, binding = 2) uniform samplerBuffer coords;                    // [F, NC] f32
layout(set = 0, binding = 3, rgba32f) uniform writeonly imageBuffer bodies;   // [F, NB, 3] rows [R | p]
layout(set = 0, binding = 4, rgba32f) uniform writeonly imageBuffer markers;  // [F, NM] (x, y, z, 1)
layout(set = 0, binding = 5, rgba32f) uniform writeonly imageBuffer centres;  // [F, NJ] (x, y, z, 1), model joint order

layout(push_constant) uniform Push {
    uint num_frames;
} pc;

float pool(uint i) { return uintBitsToFloat(prog[POOL + i / 4u][i % 4u]); }
float piece(uint i) { return texelFetch(pieces, int(i)).x; }

// SIMM's binary search (functions.rs simm_interval) for x_k ≤ t ≤ x_k+1,
// t strictly inside the knots; the same interval on the same knots.
uint simm_interval(uint off, uint n, float t) {
    if (n < 3u) return 0u;
    uint i = 0u;
    uint j = n;
    for (uint it = 0u; it < 64u; ++it) {
        uint k = (i + j) / 2u;
        if (k + 1u >= n) return n - 2u;
        if (t < piece(off + k)) {
            j = k;
        } else if (t > piece(off + k + 1u)) {
            i = k;
        } else {
            return k;
        }
    }
    return 0u;
}

float eval_fn(uint fi, float t) {
    uvec4 h = prog[FUNCS + fi];
    uint n = h.y;
    uint deg = h.z;
    uint off = h.w;
    if (h.x == 0u) {
        float v = 0.0;
        for (uint i = 0u; i < n; ++i) v = v * t + pool(off + i);
        return v;
    }
    float x0 = piece(off);
    float xn = piece(off + n - 1u);
    uint pi;
    float origin;
    if (t <= x0) {
        pi = 0u;
        origin = x0;
    } else if (t >= xn) {
        pi = n;
        origin = xn;
    } else {
        uint k = simm_interval(off, n, t);
        pi = k + 1u;
        origin = piece(off + k);
    }
    uint base = off + n + pi * (deg + 1u);
    float dx = t - origin;
    float v = piece(base + deg);
    for (uint i = deg; i > 0u; --i) v = v * dx + piece(base + i - 1u);
    return v;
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

// Three row entries [r | p] starting at prog[at].
void load_transform(uint at, out mat3 R, out vec3 p) {
    for (uint r = 0u; r < 3u; ++r) {
        vec4 row = uintBitsToFloat(prog[at + r]);
        R[0][r] = row.x;
        R[1][r] = row.y;
        R[2][r] = row.z;
        p[r] = row.w;
    }
}

void main() {
    uint f = gl_GlobalInvocationID.x;
    if (f >= pc.num_frames) return;
    float q[NC];
    for (uint i = 0u; i < NC; ++i) q[i] = texelFetch(coords, int(f * NC + i)).x;
    for (uint i = 0u; i < NL; ++i) {
        uvec4 l = prog[i];
        q[l.x] = uintBitsToFloat(l.y);
    }
    for (uint i = 0u; i < NK; ++i) {
        uvec4 c = prog[COUPLERS + i];
        q[c.y] = eval_fn(c.z, q[c.x]);
    }
    mat3 BR[NB];
    vec3 BP[NB];
    BR[0] = mat3(1.0);
    BP[0] = vec3(0.0);
    for (uint o = 0u; o < NJ; ++o) {
        uint at = OPS + OP_SLOTS * o;
        uvec4 h = prog[at];
        mat3 Rpf, Rmc;
        vec3 ppf, pmc;
        load_transform(at + 1u, Rpf, ppf);
        load_transform(at + 4u, Rmc, pmc);
        // X_G·X_PF
        mat3 Rgp = BR[h.x];
        vec3 pgp = BP[h.x];
        mat3 Rf = Rgp * Rpf;
        vec3 pf = Rgp * ppf + pgp;
        // X_FM(q)
        mat3 Rm = mat3(1.0);
        vec3 pm = vec3(0.0);
        for (uint a = 0u; a < h.z; ++a) {
            uvec4 ax = prog[at + 7u + a];
            uint w = ax.w;
            uint c = (w >> 1u) & 0x7FFFu;
            float s = eval_fn(w >> 16u, c == 0u ? 0.0 : q[c - 1u]);
            if ((w & 1u) == 0u) {
                Rm = Rm * axis_angle(bits3(ax), s);
            } else {
                pm += s * bits3(ax);
            }
        }
        mat3 Rgm = Rf * Rm;
        vec3 pgm = Rf * pm + pf;
        imageStore(centres, int(f * NJ + h.w), vec4(pgm, 1.0));
        BR[h.y] = Rgm * Rmc;
        BP[h.y] = Rgm * pmc + pgm;
    }
    for (uint b = 0u; b < NB; ++b) {
        for (uint r = 0u; r < 3u; ++r)
            imageStore(bodies, int((f * NB + b) * 3u + r), vec4(BR[b][0][r], BR[b][1][r], BR[b][2][r], BP[b][r]));
    }
    for (uint m = 0u; m < NM; ++m) {
        uvec4 mk = prog[MARKERS + m];
        imageStore(markers, int(f * NM + m), vec4(BR[mk.w] * bits3(mk) + BP[mk.w], 1.0));
    }
}
