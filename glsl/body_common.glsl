// What every body/rink shader shares: the push block (src/render/body_pass.rs
// BodyPush, 128 bytes) and the skater's shadow map.
//
// Positions are relative to a local origin (the camera's centre, on the
// host) so that f32 keeps millimetres 100 m from the rink origin.
layout(push_constant) uniform Push {
    mat4 view_proj;     // world (relative to origin) → clip, reversed-Z
    vec4 origin;        // xyz: local origin subtracted from positions
    vec4 light_dir;     // xyz: direction towards the light (world)
    vec4 shadow;        // xyz: centre of the shadow box (relative to origin); w: its half size (m), 0 = no shadow map
    uint appearance;    // the skater's appearance (src/render/appearance.rs Appearance::packed)
    uint look;          // features drawn (src/render/appearance.rs Features)
} pc;

// Light space of a point relative to the origin: xy in [0, 1] across the box,
// z the depth from the light's side in [0, 1].
vec3 light_space(vec3 p_rel) {
    vec3 l = normalize(pc.light_dir.xyz);
    vec3 a = abs(l.y) < 0.9 ? vec3(0.0, 1.0, 0.0) : vec3(1.0, 0.0, 0.0);
    vec3 u = normalize(cross(a, l));
    vec3 v = cross(l, u);
    vec3 q = p_rel - pc.shadow.xyz;
    float e = pc.shadow.w;
    return vec3(0.5 + 0.5 * dot(q, u) / e, 0.5 + 0.5 * dot(q, v) / e, 0.5 - 0.5 * dot(q, l) / e);
}

#ifdef SHADOW_LOOKUP
// The shadow map: depth of the skater seen from the light, an orthographic
// box of half size shadow.w around shadow.xyz. Only
// fragment shaders (the descriptor set's stage) define SHADOW_LOOKUP.
// Separate image and comparison sampler (rather than one combined sampler)
// so that naga's SPIR-V reader cross-checks these modules like the others.
layout(set = 0, binding = 0) uniform texture2D shadow_image;
layout(set = 0, binding = 1) uniform samplerShadow shadow_sampler;

// Share of light reaching a point (1 lit, 0 in the skater's shadow): 3×3
// percentage-closer filtering for a soft edge; outside the box, lit.
float lit(vec3 p_rel, float bias) {
    if (pc.shadow.w <= 0.0) return 1.0;
    vec3 s = light_space(p_rel);
    // Beside the box, or between it and the light: nothing of the skater
    // is in the way. Beyond its far side (the ice under a raised hand) the
    // map still holds the occluders; the map is cleared to 1, so clamping
    // keeps open ground lit.
    if (any(lessThan(s, vec3(0.0))) || any(greaterThan(s.xy, vec2(1.0)))) return 1.0;
    s.z = min(s.z, 1.0);
    vec2 texel = 1.0 / vec2(textureSize(sampler2DShadow(shadow_image, shadow_sampler), 0));
    float sum = 0.0;
    for (int dy = -1; dy <= 1; dy++) {
        for (int dx = -1; dx <= 1; dx++) {
            sum += texture(sampler2DShadow(shadow_image, shadow_sampler), vec3(s.xy + vec2(dx, dy) * texel, s.z - bias));
        }
    }
    return sum / 9.0;
}
#endif
