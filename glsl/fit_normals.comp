#version 450
#extension GL_EXT_control_flow_attributes : require
// The pose fit's data term for a batch of frames: residuals of the skinned
// marker points and joints, their Jacobian, and its reduction to the normal
// equations, all on the device. One workgroup per frame. The CPU twin is
// src/fit/points.rs (f64); the formulas:
//
//   R_j = R_parent · rodrigues(θ_j)     c_j = c_parent + R_parent (J_j − J_parent)
//   y_i = R_(j_i) x_i + c_(j_i)         r_p = ω_p (Σ_i w_i y_i + t − target_p)
//   ∂r_p/∂t = ω_p I                     ∂r_p/∂θ_k,a = ω_p α_k,a × (Σ_(i below k) w_i y_i − W_k c_k)
//   α_k,a = R_parent(k) J_l(θ_k) e_a    (J_l: left Jacobian of SO(3))
//
// Columns come in groups of three: group 0 is t, group g (1..G−2) the free
// joint g−1, group G−1 the residual itself (then two zero columns), so that the upper triangle of
// [J r]ᵀ[J r] holds JᵀJ, Jᵀr and Σ r² at once. A point touches only the
// groups of the joints above its influences (its mask), so each 3×3 block
// (g1, g2) is accumulated only over the points whose mask has both; blocks
// are numbered g1-major so that neighbouring lanes mostly share g1 and skip
// together.
layout(local_size_x = 64) in;

layout(constant_id = 0) const uint NJ = 24u;   // body joints
layout(constant_id = 1) const uint L = 12u;    // influences per point (padded)
layout(constant_id = 2) const uint CH = 16u;   // points per chunk in shared memory
layout(constant_id = 3) const uint NC = 72u;   // columns: 3G (the residual's group padded to 3)
layout(constant_id = 4) const uint QB = 5u;    // blocks per invocation: ceil(blocks / 64)
// Array sizes as constants of their own (set by the host to the products
// shown), because a specialisation-constant expression as an array length
// is an OpSpecConstantOp that naga, the interface cross-check, cannot read.
layout(constant_id = 5) const uint NACC = 45u;  // QB · 9
layout(constant_id = 6) const uint NY = 192u;   // CH · L
layout(constant_id = 7) const uint NJAC = 1152u; // CH · 3 · G (one vec4 per row and group)

struct Joint {
    vec4 rest;      // rest joint (xyz)
    int parent;     // −1 for the root
    int group;      // column group of a free joint, −1 when held
    uint gmask;     // groups of the free joints at or above this one
    uint pad;
};

layout(std430, set = 0, binding = 0) readonly buffer Params { float params[]; };      // [F][3 NJ + 3]: θ, then t
layout(std430, set = 0, binding = 1) readonly buffer Frames { uint frame_of[]; };     // [F]: trial frame of each
layout(std430, set = 0, binding = 2) readonly buffer Targets { vec4 targets[]; };     // [trial frames][P]
layout(std430, set = 0, binding = 3) readonly buffer Infl { vec4 infl[]; };           // [P][L]: x − J_j, w
layout(std430, set = 0, binding = 4) readonly buffer InflJ { uint infl_joint[]; };    // [P][L]
struct PointInfo {
    float w;        // ω
    uint mask;      // column groups the point touches
};
layout(std430, set = 0, binding = 5) readonly buffer Points { PointInfo point_info[]; }; // [P]
layout(std430, set = 0, binding = 6) readonly buffer Joints { Joint joints[]; };      // [NJ]
layout(std430, set = 0, binding = 7) readonly buffer Blocks { uint blocks[]; };       // [B]: g1 | g2 << 8
layout(std430, set = 0, binding = 8) writeonly buffer Out { float outv[]; };          // [F][B][9]
// Which points of each chunk touch each block (fixed per subject, so built
// once on the host): offsets [chunks · B + 1], then chunk-local point
// indices; from pairs_base, the (point, group) pairs of each chunk a point
// touches: offsets [chunks + 1], then pl | g << 8.
layout(std430, set = 0, binding = 9) readonly buffer Lists { uint lists[]; };

layout(push_constant) uniform Push {
    uint num_frames;
    uint num_points;
    uint num_groups;
    uint num_blocks;
    uint param_stride;  // 3 NJ + 3 (pushed: a constant expression of NJ would be an OpSpecConstantOp)
    uint pairs_base;    // where the (point, group) lists start in `lists`
} pc;

shared mat3 s_rot[NJ];
shared mat3 s_axes[NJ];
shared vec3 s_c[NJ];
shared uint s_gmask[NJ];
shared uint s_joint_of[32];      // joint of each column group
shared vec4 s_y[NY];         // posed influence (xyz) and its weight
shared uint s_yg[NY];        // groups above the influence's joint
shared vec4 s_jac[NJAC];      // [point][row][group]: the group's 3 columns (w unused)
shared uint s_mask[CH];

mat3 skew(vec3 r) {
    return mat3(0.0, r.z, -r.y, -r.z, 0.0, r.x, r.y, -r.x, 0.0);
}

mat3 rodrigues(vec3 r) {
    float th2 = dot(r, r);
    mat3 k = skew(r);
    float a, b;
    if (th2 < 1e-12) {
        a = 1.0 - th2 / 6.0;
        b = 0.5 - th2 / 24.0;
    } else {
        float th = sqrt(th2);
        a = sin(th) / th;
        b = (1.0 - cos(th)) / th2;
    }
    return mat3(1.0) + a * k + b * (k * k);
}

mat3 left_jacobian(vec3 r) {
    float th2 = dot(r, r);
    mat3 k = skew(r);
    float a, b;
    if (th2 < 1e-6) {
        a = 0.5 - th2 / 24.0;
        b = 1.0 / 6.0 - th2 / 120.0;
    } else {
        float th = sqrt(th2);
        a = (1.0 - cos(th)) / th2;
        b = (th - sin(th)) / (th2 * th);
    }
    return mat3(1.0) + a * k + b * (k * k);
}

void main() {
    uint f = gl_WorkGroupID.x;
    if (f >= pc.num_frames) return;
    uint tid = gl_LocalInvocationID.x;
    uint pbase = f * pc.param_stride;
    uint tofs = pc.param_stride - 3u;
    uint tf = frame_of[f];

    // Local rotations and left Jacobians, one joint per invocation.
    for (uint j = tid; j < NJ; j += 64u) {
        vec3 th = vec3(params[pbase + 3u * j], params[pbase + 3u * j + 1u], params[pbase + 3u * j + 2u]);
        s_rot[j] = rodrigues(th);
        s_axes[j] = left_jacobian(th);
        s_gmask[j] = joints[j].gmask;
        int g = joints[j].group;
        if (g >= 0) s_joint_of[g] = j;
    }
    barrier();
    // The chain is serial and short: one invocation walks it.
    if (tid == 0u) {
        for (uint j = 0u; j < NJ; ++j) {
            int p = joints[j].parent;
            if (p < 0) {
                s_c[j] = joints[j].rest.xyz;
            } else {
                s_c[j] = s_c[p] + s_rot[p] * (joints[j].rest.xyz - joints[p].rest.xyz);
                s_rot[j] = s_rot[p] * s_rot[j];
            }
        }
    }
    barrier();
    for (uint j = tid; j < NJ; j += 64u) {
        int p = joints[j].parent;
        if (p >= 0) s_axes[j] = s_rot[p] * s_axes[j];
    }
    barrier();
    vec3 t = vec3(params[pbase + tofs], params[pbase + tofs + 1u], params[pbase + tofs + 2u]);

    float acc[NACC];
    [[unroll]] for (uint i = 0u; i < NACC; ++i) acc[i] = 0.0;

    uint ng = pc.num_groups;
    for (uint c0 = 0u; c0 < pc.num_points; c0 += CH) {
        uint np = min(CH, pc.num_points - c0);
        // Posed influences, into shared memory with their weights and groups.
        for (uint q = tid; q < np * L; q += 64u) {
            uint gi = c0 * L + q;
            uint j = infl_joint[gi];
            vec4 xi = infl[gi];
            s_y[q] = vec4(s_rot[j] * xi.xyz + s_c[j], xi.w);
            s_yg[q] = s_gmask[j];
        }
        for (uint q = tid; q < np; q += 64u) s_mask[q] = point_info[c0 + q].mask;
        barrier();
        // Jacobian rows and residuals, one (point, group) per invocation, for
        // the groups the point touches only: the reduction reads no others.
        // Every group is three columns wide; the residual's group carries r
        // in its first column, so all blocks are 3×3.
        uint chunk = c0 / CH;
        uint q0 = lists[pc.pairs_base + chunk], q1 = lists[pc.pairs_base + chunk + 1u];
        for (uint q = q0 + tid; q < q1; q += 64u) {
            uint pair = lists[q];
            uint pl = pair & 255u, g = pair >> 8;
            uint p = c0 + pl;
            float w = point_info[p].w;
            uint row0 = pl * 3u * ng + g;
            mat3 blk;   // blk[a] = column a of the group
            if (g == 0u) {
                blk = mat3(w);
            } else if (g + 1u == ng) {
                vec3 s = t;
                for (uint i = 0u; i < L; ++i) s += s_y[pl * L + i].w * s_y[pl * L + i].xyz;
                blk = mat3(0.0);
                blk[0] = w * (s - targets[tf * pc.num_points + p].xyz);
            } else {
                vec3 s = vec3(0.0);
                float ws = 0.0;
                for (uint i = 0u; i < L; ++i) {
                    if (((s_yg[pl * L + i] >> g) & 1u) != 0u) {
                        vec4 y = s_y[pl * L + i];
                        s += y.w * y.xyz;
                        ws += y.w;
                    }
                }
                uint k = s_joint_of[g];
                vec3 d = s - ws * s_c[k];
                mat3 ax = s_axes[k];
                blk = mat3(w * cross(ax[0], d), w * cross(ax[1], d), w * cross(ax[2], d));
            }
            [[unroll]] for (uint r = 0u; r < 3u; ++r) s_jac[row0 + r * ng] = vec4(blk[0][r], blk[1][r], blk[2][r], 0.0);
        }
        barrier();
        // Reduction into this invocation's blocks, over the points that
        // touch each (a list per chunk and block: no mask tests, no idle
        // iterations). The block loop unrolls (no break), so acc is indexed
        // by constants and stays in registers: a dynamically indexed array
        // would live in memory, one gather per access on lavapipe.
        [[unroll]] for (uint qb = 0u; qb < QB; ++qb) {
            uint b = tid + 64u * qb;
            if (b < pc.num_blocks) {
                uint g1 = blocks[b] & 255u, g2 = blocks[b] >> 8;
                uint o = chunk * pc.num_blocks + b;
                uint l0 = lists[o], l1 = lists[o + 1u];
                for (uint li = l0; li < l1; ++li) {
                    uint pl = lists[li];
                    [[unroll]] for (uint r = 0u; r < 3u; ++r) {
                        uint row = (pl * 3u + r) * ng;
                        vec3 ja = s_jac[row + g1].xyz;
                        vec3 jb = s_jac[row + g2].xyz;
                        [[unroll]] for (uint a = 0u; a < 3u; ++a)
                            [[unroll]] for (uint bb = 0u; bb < 3u; ++bb) acc[qb * 9u + a * 3u + bb] += ja[a] * jb[bb];
                    }
                }
            }
        }
        barrier();
    }
    [[unroll]] for (uint qb = 0u; qb < QB; ++qb) {
        uint b = tid + 64u * qb;
        if (b < pc.num_blocks) {
            [[unroll]] for (uint e = 0u; e < 9u; ++e) outv[(f * pc.num_blocks + b) * 9u + e] = acc[qb * 9u + e];
        }
    }
}
