#version 450
#extension GL_GOOGLE_include_directive : require
// The skater's shadow map: the skinned body (same vertex buffers as
// body.vert) seen from the light, an orthographic box around the skater.
// Depth only; nearer the light is smaller.
layout(location = 0) in vec3 in_pos;
layout(location = 1) in vec3 in_normal;
layout(location = 2) in uint in_part;

#include "body_common.glsl"

void main() {
    vec3 s = light_space(in_pos - pc.origin.xyz);
    gl_Position = vec4(2.0 * s.xy - 1.0, s.z, 1.0);
}
