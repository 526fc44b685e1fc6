#version 450
#extension GL_GOOGLE_include_directive : require
// The ice under the skater, where the shadow can fall: a square just above
// the ice and its markings (src/render/rink.rs: lines at 2 mm, blocks at
// 4 mm) around the shadow box's footprint along the light. Four vertices
// from gl_VertexIndex, no vertex buffer (a triangle strip).

#include "body_common.glsl"

layout(location = 2) out vec3 v_rel;

const float ICE_Y = 0.005;

void main() {
    vec3 l = normalize(pc.light_dir.xyz);
    vec3 c = pc.shadow.xyz;
    float y = ICE_Y - pc.origin.y;
    // Where the box centre's shadow falls, and how far the box's shadow reaches.
    vec3 foot = c - l * (c.y - y) / max(l.y, 0.1);
    float half_size = pc.shadow.w * (1.0 + length(l.xz) / max(l.y, 0.1)) + 0.1;
    vec2 corner = vec2(float(gl_VertexIndex & 1), float(gl_VertexIndex >> 1)) * 2.0 - 1.0;
    v_rel = vec3(foot.x + corner.x * half_size, y, foot.z + corner.y * half_size);
    gl_Position = pc.view_proj * vec4(v_rel, 1.0);
}
