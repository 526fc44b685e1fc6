#version 450
// Joint regression from the shaped template (before pose correctives, as smplx):
// J_rest[j] = Σ_v J_regressor[j, v] · v_shaped[v]. One workgroup per joint; the
// reduction order is fixed, so the result is the same bytes on every run.
layout(local_size_x = 256) in;

layout(std430, set = 0, binding = 0) readonly buffer Regressor { float j_regressor[]; }; // [J, V]
layout(std430, set = 0, binding = 1) readonly buffer Shaped { vec4 v_shaped[]; };       // [V] (xyz, padding)
layout(std430, set = 0, binding = 2) writeonly buffer Joints { float joints_rest[]; };  // [J*3]

layout(push_constant) uniform Push {
    uint num_verts;
    uint num_joints;
} pc;

shared vec3 partial[256];

void main() {
    uint j = gl_WorkGroupID.x;
    uint t = gl_LocalInvocationID.x;
    vec3 acc = vec3(0.0);
    for (uint v = t; v < pc.num_verts; v += 256u) {
        float w = j_regressor[j * pc.num_verts + v];
        acc += w * v_shaped[v].xyz;
    }
    partial[t] = acc;
    barrier();
    for (uint s = 128u; s > 0u; s >>= 1) {
        if (t < s) partial[t] += partial[t + s];
        barrier();
    }
    if (t == 0u) {
        joints_rest[3u * j] = partial[0].x;
        joints_rest[3u * j + 1u] = partial[0].y;
        joints_rest[3u * j + 2u] = partial[0].z;
    }
}
