#version 450
// The skinned body, drawn straight from the skinning pass's buffers: positions
// and normals [F, V, 3] bound as vertex buffers at the frame's offset.
// Positions are relative to a local origin (the camera's, on the host) so that
// f32 keeps millimetres 100 m from the rink origin.
layout(location = 0) in vec3 in_pos;
layout(location = 1) in vec3 in_normal;
layout(location = 2) in uint in_part;

layout(push_constant) uniform Push {
    mat4 view_proj;     // world (relative to origin) → clip, reversed-Z
    vec4 origin;        // xyz: local origin subtracted from positions
    vec4 light_dir;     // xyz: direction towards the light (world)
    uint outfit;        // index of the suit colour
} pc;

layout(location = 0) out vec3 v_normal;
layout(location = 1) flat out uint v_part;

void main() {
    gl_Position = pc.view_proj * vec4(in_pos - pc.origin.xyz, 1.0);
    v_normal = in_normal;
    v_part = in_part;
}
