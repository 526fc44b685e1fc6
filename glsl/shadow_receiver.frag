#version 450
#extension GL_GOOGLE_include_directive : require
// Darkens the ice (and its markings) where the shadow map says the skater
// blocks the light: the ice keeps its ambient 25 % and loses the direct
// light's share, as body.frag shades it (blended: dst × (1 − a)).
layout(location = 2) in vec3 v_rel;

#define SHADOW_LOOKUP
#include "body_common.glsl"

layout(location = 0) out vec4 out_color;

void main() {
    float l = normalize(pc.light_dir.xyz).y;
    // Lit ice is 0.25 + 0.75·l; shadowed, 0.25.
    float full = 0.75 * l / (0.25 + 0.75 * l);
    out_color = vec4(0.0, 0.0, 0.0, full * (1.0 - lit(v_rel, 0.003)));
}
