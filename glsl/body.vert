#version 450
#extension GL_GOOGLE_include_directive : require
// The skinned body, drawn straight from the skinning pass's buffers: positions
// and normals [F, V, 3] bound as vertex buffers at the frame's offset; part
// labels and surface coordinates (the paint's frame) per mesh.
layout(location = 0) in vec3 in_pos;
layout(location = 1) in vec3 in_normal;
layout(location = 2) in uint in_part;
layout(location = 3) in vec3 in_surf;

#include "body_common.glsl"

layout(location = 0) out vec3 v_normal;
layout(location = 1) flat out uint v_part;
layout(location = 2) out vec3 v_rel;
layout(location = 3) out vec3 v_surf;

void main() {
    v_rel = in_pos - pc.origin.xyz;
    gl_Position = pc.view_proj * vec4(v_rel, 1.0);
    v_normal = in_normal;
    v_part = in_part;
    v_surf = in_surf;
}
