#version 450
// Forward kinematics of the body skeleton, one invocation per frame.
// For joint j with parent p:  G_j = G_p · [R_j | J_j − J_p]  (G_0 = [R_0 | J_0]),
// so the root rotates about the pelvis joint, as in smplx. The skinning transform
// is A_j = [R^G_j | t^G_j − R^G_j J_j]. Also writes the pose-corrective feature
// (R_j − I) for j ≥ 1, flattened row-major at 9(j−1) + 3r + c.
layout(local_size_x = 32) in;

layout(std430, set = 0, binding = 0) readonly buffer Poses { float poses[]; };           // [F, J, 3] axis-angle
layout(std430, set = 0, binding = 1) readonly buffer Transl { float transl[]; };         // [F, 3]
layout(std430, set = 0, binding = 2) readonly buffer JointsRest { float joints_rest[]; };// [J*3]
layout(std430, set = 0, binding = 3) readonly buffer Parents { int parents[]; };         // [J]
// Per frame, 1 + 3J vec4s: row 0 = (transl, 0), then rows r of [R | t] at 1 + 3j + r.
layout(std430, set = 0, binding = 4) buffer Transforms { vec4 xf[]; };
layout(std430, set = 0, binding = 5) writeonly buffer Feat { float feat[]; };            // see feat_at()
layout(std430, set = 0, binding = 6) writeonly buffer JointsOut { float joints_out[]; }; // [F, J, 3]

layout(push_constant) uniform Push {
    uint num_frames;
    uint num_joints;
    uint write_feat;
    uint feat_stride;
} pc;

mat3 rodrigues(vec3 r) {
    float th = length(r);
    mat3 K = mat3(0.0, r.z, -r.y,   -r.z, 0.0, r.x,   r.y, -r.x, 0.0); // column-major: K·v = r × v
    if (th < 1e-4) {
        // Taylor series: exact to f32 precision below 1e-4 rad and free of 0/0.
        return mat3(1.0) + (1.0 - th * th / 6.0) * K + (0.5 - th * th / 24.0) * (K * K);
    }
    return mat3(1.0) + (sin(th) / th) * K + ((1.0 - cos(th)) / (th * th)) * (K * K);
}

vec3 joint_rest(uint j) {
    return vec3(joints_rest[3u * j], joints_rest[3u * j + 1u], joints_rest[3u * j + 2u]);
}

// Row r of the 3x4 matrix [R | t] is xf[base + r].
void store(uint base, mat3 R, vec3 t) {
    for (uint r = 0u; r < 3u; ++r) xf[base + r] = vec4(R[0][r], R[1][r], R[2][r], t[r]);
}

void load(uint base, out mat3 R, out vec3 t) {
    for (uint r = 0u; r < 3u; ++r) {
        vec4 row = xf[base + r];
        R[0][r] = row.x;
        R[1][r] = row.y;
        R[2][r] = row.z;
        t[r] = row.w;
    }
}

// Feature e of frame f: frames in pairs, each pair's features interleaved,
// so that one RG texel holds a feature of two consecutive frames.
uint feat_at(uint f, uint e) {
    return ((f >> 1u) * pc.feat_stride + e) * 2u + (f & 1u);
}

void main() {
    uint f = gl_GlobalInvocationID.x;
    if (f >= pc.num_frames) return;
    uint J = pc.num_joints;
    vec3 tr = vec3(transl[3u * f], transl[3u * f + 1u], transl[3u * f + 2u]);
    xf[f * (1u + 3u * J)] = vec4(tr, 0.0);
    // Pass 1: world transforms G_j, stored in place (parents come before children).
    for (uint j = 0u; j < J; ++j) {
        uint pb = 3u * (f * J + j);
        mat3 R = rodrigues(vec3(poses[pb], poses[pb + 1u], poses[pb + 2u]));
        if (j > 0u && pc.write_feat != 0u) {
            mat3 D = R - mat3(1.0);
            for (uint r = 0u; r < 3u; ++r)
                for (uint c = 0u; c < 3u; ++c)
                    feat[feat_at(f, 9u * (j - 1u) + 3u * r + c)] = D[c][r];
        }
        vec3 Jj = joint_rest(j);
        mat3 Rg;
        vec3 tg;
        int p = parents[j];
        if (p < 0) {
            Rg = R;
            tg = Jj;
        } else {
            mat3 Rp;
            vec3 tp;
            load(f * (1u + 3u * J) + 1u + 3u * uint(p), Rp, tp);
            Rg = Rp * R;
            tg = Rp * (Jj - joint_rest(uint(p))) + tp;
        }
        store(f * (1u + 3u * J) + 1u + 3u * j, Rg, tg);
        uint jo = 3u * (f * J + j);
        joints_out[jo] = tg.x + tr.x;
        joints_out[jo + 1u] = tg.y + tr.y;
        joints_out[jo + 2u] = tg.z + tr.z;
    }
    // Zero the padding after the 9(J−1) features: the skinning pass reads
    // features eight at a time, and padding must contribute nothing (not NaN).
    if (pc.write_feat != 0u) {
        for (uint e = 9u * (J - 1u); e < pc.feat_stride; ++e) feat[feat_at(f, e)] = 0.0;
    }
    // Pass 2: remove the rest joint position so A_j maps rest vertices to posed ones.
    for (uint j = 0u; j < J; ++j) {
        mat3 Rg;
        vec3 tg;
        uint base = f * (1u + 3u * J) + 1u + 3u * j;
        load(base, Rg, tg);
        store(base, Rg, tg - Rg * joint_rest(j));
    }
}
