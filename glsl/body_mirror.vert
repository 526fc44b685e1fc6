#version 450
#extension GL_GOOGLE_include_directive : require
// body.vert mirrored in the ice (the plane y = 0): the point is drawn at
// its mirror image, but shaded (v_rel, v_normal, the shadow lookup) where it
// really is, by glsl/body_mirror.frag.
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
    gl_Position = pc.view_proj * vec4(in_pos * vec3(1.0, -1.0, 1.0) - pc.origin.xyz, 1.0);
    v_normal = in_normal;
    v_part = in_part;
    v_surf = in_surf;
}
