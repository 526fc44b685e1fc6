#version 450
// A plain copy kernel: the device's achievable memory bandwidth for a compute
// pass, measured in the same run as the kernels it is compared with (and
// against copy_texel.comp, the faster of the two on lavapipe).
layout(local_size_x = 64) in;

layout(std430, set = 0, binding = 0) readonly buffer Src { vec4 src[]; };
layout(std430, set = 0, binding = 1) writeonly buffer Dst { vec4 dst[]; };

layout(push_constant) uniform Push {
    uint count;
} pc;

void main() {
    uint i = gl_GlobalInvocationID.x + gl_GlobalInvocationID.y * gl_NumWorkGroups.x * 64u;
    if (i < pc.count) dst[i] = src[i];
}
