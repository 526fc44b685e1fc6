#version 450
#extension GL_GOOGLE_include_directive : require
// The ice under the skater, where the shadow can fall: a rectangle just
// above the ice and its markings (src/render/rink.rs: lines at 2 mm, blocks
// at 4 mm) around the shadow of the skater's bounds along the light. Four
// vertices from gl_VertexIndex, no vertex buffer (a triangle strip).

#include "body_common.glsl"

layout(location = 2) out vec3 v_rel;

const float ICE_Y = 0.005;

void main() {
    float y = ICE_Y - pc.origin.y;
    vec2 corner = vec2(float(gl_VertexIndex & 1), float(gl_VertexIndex >> 1));
    // The rectangle the host computed from the skater's bounds
    // (src/render/body_pass.rs ShadowBox::receiver), relative to the origin.
    vec2 lo = vec2(pc.origin.w, pc.light_dir.w), hi = pc.receiver_hi;
    v_rel = vec3(mix(lo.x, hi.x, corner.x), y, mix(lo.y, hi.y, corner.y));
    gl_Position = pc.view_proj * vec4(v_rel, 1.0);
}
