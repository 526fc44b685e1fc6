// What every body/rink shader shares: the push block (src/render/body_pass.rs
// BodyPush, 128 bytes) and the skater's shadow map.
//
// Positions are relative to a local origin (the camera's centre, on the
// host) so that f32 keeps millimetres 100 m from the rink origin.
layout(push_constant) uniform Push {
    mat4 view_proj;     // world (relative to origin) → clip, reversed-Z
    vec4 origin;        // xyz: local origin subtracted from positions; w: the shadow receiver's least x
    vec4 light_dir;     // xyz: direction towards the light (world); w: the receiver's least z
    vec4 shadow;        // xyz: centre of the shadow box (relative to origin); w: its half size (m), 0 = no shadow map
    uint appearance;    // the skater's appearance (src/render/appearance.rs Appearance::packed)
    uint look;          // features drawn (src/render/appearance.rs Features)
    vec2 receiver_hi;   // the receiver's greatest x and z (relative to origin)
} pc;

// The look's features (src/render/appearance.rs Features) fixed for the
// pipeline (src/render/body_pass.rs builds one set per look): constant,
// they let the compiler drop the code of the features that are off and of
// the shadow filter not used, which a CPU driver would otherwise run (it
// runs both sides of every branch). ANY_LOOK reads pc.look instead. Read
// through a variable: naga's reader lacks specialization-constant
// operations.
layout(constant_id = 1) const uint LOOK = 0xFFFFFFFFu;
const uint ANY_LOOK = 0xFFFFFFFFu;
uint look_features() {
    uint fixed_look = LOOK;
    return fixed_look == ANY_LOOK ? pc.look : fixed_look;
}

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
// so that naga's SPIR-V reader cross-checks these modules like the others;
// a second, plain sampler reads the occluders' depth for soft shadows.
layout(set = 0, binding = 0) uniform texture2D shadow_image;
layout(set = 0, binding = 1) uniform samplerShadow shadow_sampler;
layout(set = 0, binding = 2) uniform sampler shadow_depth;

// src/render/appearance.rs Features::SOFT_SHADOW.
const uint SOFT_SHADOW = 64u;
// Tangent of the key light's angular radius: a penumbra grows by this
// much per metre between the occluder and what it shades.
const float LIGHT_TAN = 0.05;
// A 16-point Poisson disk in the unit circle.
const vec2 DISK[16] = vec2[16](
    vec2(-0.942, -0.399), vec2(0.946, -0.769), vec2(-0.094, -0.929), vec2(0.345, 0.294),
    vec2(-0.916, 0.458), vec2(-0.815, -0.879), vec2(-0.383, 0.277), vec2(0.975, 0.756),
    vec2(0.443, -0.975), vec2(0.537, -0.474), vec2(-0.265, -0.419), vec2(0.792, 0.191),
    vec2(-0.242, 0.997), vec2(-0.814, 0.914), vec2(0.200, 0.786), vec2(0.144, -0.141));

// Share of light reaching a point (1 lit, 0 in the skater's shadow).
// Outside the box, lit. Hard: 3×3 percentage-closer filtering for a
// soft edge. Soft (SOFT_SHADOW in the look): the occluders' mean depth in a
// disk as wide as the farthest one could cast, then percentage-closer
// filtering over the penumbra that distance gives, the disk turned per
// pixel (a fixed pattern of the pixel position, so frames repeat).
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
    float zr = s.z - bias;
#ifdef MIRROR
    // The reflection, a faint copy on the ice (Fresnel-weighted, a tenth to
    // a third of the light), takes the 3×3 filter: the soft one's 32 taps
    // per fragment are a lavapipe frame's largest single cost, and their
    // penumbrae do not show through the reflectance.
    bool soft = false;
#else
    bool soft = (look_features() & SOFT_SHADOW) != 0u;
#endif
    if (!soft) {
        float sum = 0.0;
        for (int dy = -1; dy <= 1; dy++) {
            for (int dx = -1; dx <= 1; dx++) {
                sum += texture(sampler2DShadow(shadow_image, shadow_sampler), vec3(s.xy + vec2(dx, dy) * texel, zr));
            }
        }
        return sum / 9.0;
    }
    // Light-space units are the box's size in x, y and depth alike, so a
    // depth difference times LIGHT_TAN is a radius in map coordinates.
    float a = 6.2831853 * fract(52.9829189 * fract(dot(gl_FragCoord.xy, vec2(0.06711056, 0.00583715))));
    mat2 turn = mat2(cos(a), sin(a), -sin(a), cos(a));
    float search = clamp(zr * LIGHT_TAN, 2.0 * texel.x, 0.05);
    float blockers = 0.0, n = 0.0;
    for (int i = 0; i < 16; i++) {
        float d = textureLod(sampler2D(shadow_image, shadow_depth), s.xy + turn * DISK[i] * search, 0.0).r;
        if (d < zr) {
            blockers += d;
            n += 1.0;
        }
    }
    if (n == 0.0) return 1.0;
    float radius = max((zr - blockers / n) * LIGHT_TAN, 1.5 * texel.x);
    float sum = 0.0;
    for (int i = 0; i < 16; i++) {
        sum += texture(sampler2DShadow(shadow_image, shadow_sampler), vec3(s.xy + turn * DISK[i] * radius, zr));
    }
    return sum / 16.0;
}
#endif
