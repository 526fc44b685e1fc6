#version 450
#extension GL_EXT_scalar_block_layout : require
// Vertex normals of the posed mesh: the area-weighted sum of the adjacent faces'
// normals, gathered (not scattered with atomics) so the bytes are deterministic.
// Each adjacent face (v, a, b), in its winding order starting at v, is stored as
// the pair (a, b): its normal is cross(a − v, b − v) whichever corner v is.
// Reads go through texel buffers (SIMD gathers on lavapipe).
layout(local_size_x = 64) in;

layout(set = 0, binding = 0) uniform samplerBuffer verts;          // R32F [F*V*3]
layout(set = 0, binding = 1) uniform usamplerBuffer ring_offsets;  // R32UI [V+1]
layout(set = 0, binding = 2) uniform usamplerBuffer ring;          // RG32UI [Σ]
layout(scalar, set = 0, binding = 3) writeonly buffer Normals { vec3 normals[]; };  // [F, V]

layout(push_constant) uniform Push {
    uint num_verts;
    uint num_frames;
} pc;

vec3 vert(uint base, uint i) {
    int b = int(3u * (base + i));
    return vec3(texelFetch(verts, b).x, texelFetch(verts, b + 1).x, texelFetch(verts, b + 2).x);
}

void main() {
    uint v = gl_GlobalInvocationID.x;
    uint f = gl_GlobalInvocationID.y;
    if (v >= pc.num_verts || f >= pc.num_frames) return;
    uint base = f * pc.num_verts;
    vec3 p = vert(base, v);
    vec3 n = vec3(0.0);
    uint end = texelFetch(ring_offsets, int(v + 1u)).x;
    for (uint a = texelFetch(ring_offsets, int(v)).x; a < end; ++a) {
        uvec2 e = texelFetch(ring, int(a)).xy;
        n += cross(vert(base, e.x) - p, vert(base, e.y) - p);
    }
    float len = length(n);
    normals[base + v] = len > 0.0 ? n / len : vec3(0.0, 1.0, 0.0);
}
