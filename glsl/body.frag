#version 450
#extension GL_GOOGLE_include_directive : require
// Lambert shading with an ambient term; colour by body part: the suit in one
// of the outfit colours, skin for head and hands, black boots, steel blades;
// parts from 7 are the rink's. The body shadows itself through the shadow
// map (an arm over the trunk); the ice gets the skater's shadow from
// shadow_receiver.frag, because the rink is drawn once per camera.
layout(location = 0) in vec3 v_normal;
layout(location = 1) flat in uint v_part;
layout(location = 2) in vec3 v_rel;

#define SHADOW_LOOKUP
#include "body_common.glsl"

layout(location = 0) out vec4 out_color;

// Linear RGB (the colour attachment is sRGB, so the hardware encodes on write).
const vec3 OUTFITS[4] = vec3[4](vec3(0.02, 0.08, 0.60), vec3(0.60, 0.03, 0.03),
                                vec3(0.80, 0.45, 0.02), vec3(0.02, 0.02, 0.02));
const vec3 SKIN = vec3(0.70, 0.45, 0.32);
const vec3 BOOT = vec3(0.03, 0.03, 0.03);
// The rink (src/render/rink.rs): ice, white / blue / red markings, boards
// and their padding.
const vec3 SCENE[6] = vec3[6](vec3(0.80, 0.86, 0.92), vec3(0.92, 0.92, 0.92), vec3(0.03, 0.15, 0.65),
                              vec3(0.70, 0.04, 0.04), vec3(0.90, 0.90, 0.88), vec3(0.05, 0.20, 0.55));

void main() {
    // Part labels of the built-in body: head, torso, arms, hands, legs, feet, skates.
    vec3 base = OUTFITS[pc.outfit % 4u];
    if (v_part == 0u || v_part == 3u) base = SKIN;
    if (v_part == 5u || v_part == 6u) base = BOOT;
    if (v_part >= 7u) base = SCENE[min(v_part - 7u, 5u)];
    vec3 n = normalize(v_normal);
    vec3 l = normalize(pc.light_dir.xyz);
    float lambert = max(dot(n, l), 0.0);
    // Surfaces turned from the light are dark already. The lookup point is
    // pushed 12 mm off the surface along its normal (ten shadow texels, more
    // than the mesh's facets stand off their smooth normals) and biased as
    // the light grazes it, against self-shadowing acne at the terminator.
    if (v_part < 7u && lambert > 0.0) {
        lambert *= lit(v_rel + 0.012 * n, 0.001 + 0.003 * (1.0 - lambert));
    }
    out_color = vec4(base * (0.25 + 0.75 * lambert), 1.0);
}
