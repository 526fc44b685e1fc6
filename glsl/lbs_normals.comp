#version 450
// Vertex normals of the posed mesh: the area-weighted sum of the adjacent faces'
// normals, gathered (not scattered with atomics) so the bytes are deterministic.
layout(local_size_x = 64) in;

layout(std430, set = 0, binding = 0) readonly buffer Verts { float verts[]; };        // [F, V*3]
layout(std430, set = 0, binding = 1) readonly buffer Faces { uint faces[]; };         // [T*3]
layout(std430, set = 0, binding = 2) readonly buffer AdjOff { uint adj_offsets[]; };  // [V+1]
layout(std430, set = 0, binding = 3) readonly buffer AdjFaces { uint adj_faces[]; };  // [Σ]
layout(std430, set = 0, binding = 4) writeonly buffer Normals { float normals[]; };   // [F, V*3]

layout(push_constant) uniform Push {
    uint num_verts;
    uint num_frames;
} pc;

vec3 vert(uint base, uint i) {
    return vec3(verts[base + 3u * i], verts[base + 3u * i + 1u], verts[base + 3u * i + 2u]);
}

void main() {
    uint v = gl_GlobalInvocationID.x;
    uint f = gl_GlobalInvocationID.y;
    if (v >= pc.num_verts || f >= pc.num_frames) return;
    uint base = 3u * f * pc.num_verts;
    vec3 n = vec3(0.0);
    for (uint a = adj_offsets[v]; a < adj_offsets[v + 1u]; ++a) {
        uint t = adj_faces[a];
        vec3 p0 = vert(base, faces[3u * t]);
        vec3 p1 = vert(base, faces[3u * t + 1u]);
        vec3 p2 = vert(base, faces[3u * t + 2u]);
        n += cross(p1 - p0, p2 - p0);
    }
    float len = length(n);
    n = len > 0.0 ? n / len : vec3(0.0, 1.0, 0.0);
    normals[base + 3u * v] = n.x;
    normals[base + 3u * v + 1u] = n.y;
    normals[base + 3u * v + 2u] = n.z;
}
