#version 450
#extension GL_EXT_scalar_block_layout : require
// Vertex normals of the posed mesh: the area-weighted sum of the adjacent faces'
// normals, gathered (not scattered with atomics) so the bytes are deterministic.
// A vertex's adjacent faces come as fans (body::lbs_gpu::vertex_fans): corners
// c0, c1, …, cn where each (v, c(i−1), ci) is a face in its winding order, so
// its normal is cross(c(i−1) − v, ci − v) whichever corner v is. Each
// neighbour is fetched once per frame, not once per face it shares; a corner
// flagged FAN_START opens a new fan and closes no face.
// Reads go through texel buffers (SIMD gathers on lavapipe).
layout(local_size_x = 64) in;

// 1: the vertices are viewed as R32G32B32_SFLOAT [F*V], one fetch a vertex
// (where the device offers that format for texel buffers: on lavapipe one
// fetch of three floats per lane costs well under three single-float gathers);
// 0: as R32_SFLOAT [F*V*3], three fetches a vertex.
layout(constant_id = 0) const uint RGB = 0u;

layout(set = 0, binding = 0) uniform samplerBuffer verts;          // see RGB
layout(set = 0, binding = 1) uniform usamplerBuffer ring_offsets;  // R32UI [V+1]
layout(set = 0, binding = 2) uniform usamplerBuffer fans;          // R32UI [Σ]
layout(scalar, set = 0, binding = 3) writeonly buffer Normals { vec3 normals[]; };  // [F, V]

layout(push_constant) uniform Push {
    uint num_verts;
    uint num_frames;
} pc;

vec3 vert(uint base, uint i) {
    if (RGB != 0u) return texelFetch(verts, int(base + i)).xyz;
    int b = int(3u * (base + i));
    return vec3(texelFetch(verts, b).x, texelFetch(verts, b + 1).x, texelFetch(verts, b + 2).x);
}

// Frames per invocation: each fan entry is fetched once for all of them.
const uint NF = 4u;
const uint FAN_START = 0x80000000u;

void main() {
    uint v = gl_GlobalInvocationID.x;
    uint f0 = gl_GlobalInvocationID.y * NF;
    if (v >= pc.num_verts || f0 >= pc.num_frames) return;
    uint nf = min(NF, pc.num_frames - f0);
    uint base[NF];
    vec3 p[NF], n[NF], prev[NF];
    for (uint k = 0u; k < NF; ++k) {
        // Frames past the batch repeat its last frame and are not stored.
        base[k] = min(f0 + k, pc.num_frames - 1u) * pc.num_verts;
        p[k] = vert(base[k], v);
        n[k] = vec3(0.0);
        prev[k] = vec3(0.0);
    }
    uint end = texelFetch(ring_offsets, int(v + 1u)).x;
    for (uint a = texelFetch(ring_offsets, int(v)).x; a < end; ++a) {
        uint e = texelFetch(fans, int(a)).x;
        // A select, not a branch (glslang makes ?: a branch; both sides would run).
        bvec3 opens = bvec3((e & FAN_START) != 0u);
        for (uint k = 0u; k < NF; ++k) {
            vec3 cur = vert(base[k], e & ~FAN_START) - p[k];
            n[k] = mix(n[k] + cross(prev[k], cur), n[k], opens);
            prev[k] = cur;
        }
    }
    for (uint k = 0u; k < NF; ++k) {
        if (k < nf) {
            float len = length(n[k]);
            normals[(f0 + k) * pc.num_verts + v] = len > 0.0 ? n[k] / len : vec3(0.0, 1.0, 0.0);
        }
    }
}
