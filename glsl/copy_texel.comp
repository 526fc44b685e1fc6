#version 450
#extension GL_ARB_gpu_shader_int64 : require
// The copy kernel written the way lavapipe moves memory fastest: the source
// through a texel buffer (one SIMD gather; a storage-buffer load there is a
// loop over the lanes) and the destination as 64-bit words (the store loop's
// cost grows with its words). On lavapipe 22.3 it measured 3-5x the bandwidth
// of copy.comp, so it is the device's figure wherever it is faster; on a GPU
// both reach the memory's bandwidth.
layout(local_size_x = 64) in;

layout(set = 0, binding = 0) uniform usamplerBuffer src;  // RGBA32UI
layout(std430, set = 0, binding = 1) writeonly buffer Dst { u64vec2 dst[]; };

layout(push_constant) uniform Push {
    uint count;
} pc;

void main() {
    uint i = gl_GlobalInvocationID.x + gl_GlobalInvocationID.y * gl_NumWorkGroups.x * 64u;
    if (i < pc.count) {
        uvec4 t = texelFetch(src, int(i));
        dst[i] = u64vec2(packUint2x32(t.xy), packUint2x32(t.zw));
    }
}
