// The skater's and the rink's shading, shared by body.frag (the camera's
// view) and body_mirror.frag (their reflection in the ice, MIRROR defined).
// The skater's look and the rink's colours. Materials are painted in the
// body's surface coordinates (src/render/appearance.rs surface_coords: the
// rest pose in the 1.75 m reference body's frame, metres from the pelvis
// joint, x to the body's left, y up, z forward), so the paint moves with the
// skin and never moves geometry. Each feature is a bit of look_features(); with none
// the look is the plain one: Lambert shading with an ambient term, the suit
// in its design's main colour, skin on head and hands, black boots. Parts
// from 7 are the rink's. The body shadows itself through the shadow map;
// the ice gets the skater's shadow from shadow_receiver.frag.
layout(location = 0) in vec3 v_normal;
layout(location = 1) flat in uint v_part;
layout(location = 2) in vec3 v_rel;
layout(location = 3) in vec3 v_surf;

#define SHADOW_LOOKUP
#include "body_common.glsl"

layout(location = 0) out vec4 out_color;

// The part every fragment of a draw belongs to (src/render/body_pass.rs
// draws the body part by part and the rink as one draw): as a constant it
// lets the compiler drop the other parts' paint, which a CPU driver would
// otherwise evaluate for every fragment (lavapipe runs both sides of each
// branch under a mask). ANY_PART reads each fragment's label; SCENE_PART
// is any of the rink's parts (7 and up), read from the label.
layout(constant_id = 0) const uint PART = 255u;
const uint ANY_PART = 255u, SCENE_PART = 254u;

// src/render/appearance.rs Features.
const uint FACE = 1u, SUIT = 2u, SPECULAR = 4u, RELIEF = 8u, ARENA = 16u;

// Linear RGB (the colour attachment is sRGB, so the hardware encodes on
// write). Suit designs (src/render/appearance.rs DESIGN_NAMES): main and
// accent colour, and the accent's pattern.
const vec3 MAIN[6] = vec3[6](vec3(0.02, 0.08, 0.60), vec3(0.60, 0.03, 0.03), vec3(0.80, 0.45, 0.02),
                             vec3(0.02, 0.02, 0.02), vec3(0.80, 0.80, 0.80), vec3(0.02, 0.30, 0.06));
const vec3 ACCENT[6] = vec3[6](vec3(0.90, 0.35, 0.02), vec3(0.85, 0.85, 0.85), vec3(0.01, 0.03, 0.20),
                               vec3(0.90, 0.70, 0.02), vec3(0.60, 0.02, 0.02), vec3(0.90, 0.75, 0.05));
const uint SIDE_PANELS = 0u, CHEST_BAND = 1u, LOWER_BODY = 2u, YOKE = 3u, STRIPES = 4u;
const uint PATTERN[6] = uint[6](SIDE_PANELS, CHEST_BAND, LOWER_BODY, YOKE, STRIPES, SIDE_PANELS);
const vec3 SKIN_TONES[6] = vec3[6](vec3(0.80, 0.58, 0.47), vec3(0.70, 0.45, 0.32), vec3(0.56, 0.34, 0.22),
                                   vec3(0.40, 0.23, 0.14), vec3(0.25, 0.14, 0.08), vec3(0.14, 0.08, 0.05));
const vec3 HAIR[4] = vec3[4](vec3(0.012, 0.010, 0.009), vec3(0.05, 0.025, 0.012), vec3(0.16, 0.08, 0.035),
                             vec3(0.55, 0.40, 0.18));
const vec3 BOOT = vec3(0.03, 0.03, 0.03);
const vec3 STEEL = vec3(0.55, 0.56, 0.58);
// The rink (src/render/rink.rs): ice, white / blue / red markings, boards
// and their padding; the hall: stands, walls, ceiling, light rigs.
const vec3 SCENE[10] = vec3[10](vec3(0.80, 0.86, 0.92), vec3(0.92, 0.92, 0.92), vec3(0.03, 0.15, 0.65),
                                vec3(0.70, 0.04, 0.04), vec3(0.90, 0.90, 0.88), vec3(0.05, 0.20, 0.55),
                                vec3(0.10, 0.10, 0.12), vec3(0.16, 0.17, 0.20), vec3(0.05, 0.05, 0.06),
                                vec3(6.0, 6.0, 5.6));
// Advertisers' colours on the padding, and the spectators' clothes.
const vec3 BRANDS[6] = vec3[6](vec3(0.60, 0.02, 0.02), vec3(0.01, 0.05, 0.35), vec3(0.85, 0.55, 0.01),
                               vec3(0.01, 0.25, 0.05), vec3(0.02, 0.02, 0.02), vec3(0.85, 0.85, 0.85));
const vec3 CLOTHES[5] = vec3[5](vec3(0.09, 0.03, 0.03), vec3(0.03, 0.04, 0.08), vec3(0.10, 0.07, 0.03),
                                vec3(0.10, 0.10, 0.10), vec3(0.02, 0.02, 0.03));
// Fill lights from the ceiling's rows of lamps (directions towards them)
// and the environment: what the ice sends up and the hall sends down.
const vec3 FILL[2] = vec3[2](vec3(-0.45, 0.80, -0.40), vec3(0.50, 0.70, 0.50));
const vec3 ENV_DOWN = vec3(0.17, 0.18, 0.20), ENV_UP = vec3(0.12, 0.12, 0.13);

// What the lighting needs of a surface point besides its colour.
struct Material {
    vec3 albedo;
    float spec;     // specular strength
    float shine;    // Blinn-Phong exponent (higher is glossier)
    float height;   // relief, metres (bump-mapped when RELIEF is on)
};

// 1 inside [a, b], 0 outside, with a soft edge of width w.
float band(float x, float a, float b, float w) {
    return smoothstep(a - w, a + w, x) * (1.0 - smoothstep(b - w, b + w, x));
}

// 1 inside the ellipse of radii r around c.
float ellipse(vec2 p, vec2 c, vec2 r, float w) {
    return 1.0 - smoothstep(1.0 - w, 1.0 + w, length((p - c) / r));
}

// A seven-segment digit in the unit box (x, y in [0, 1], y up), stroke s.
float digit(uint d, vec2 p, float s) {
    // Segments a (top) b c (right) d (bottom) e f (left) g (middle), as bits.
    const uint SEG[10] = uint[10](0x3Fu, 0x06u, 0x5Bu, 0x4Fu, 0x66u, 0x6Du, 0x7Du, 0x07u, 0x7Fu, 0x6Fu);
    uint m = SEG[d % 10u];
    float on = 0.0;
    float hx = band(p.x, s, 1.0 - s, 0.01), vu = band(p.y, 0.5, 1.0 - s, 0.01), vl = band(p.y, s, 0.5, 0.01);
    if ((m & 1u) != 0u) on = max(on, hx * band(p.y, 1.0 - s, 1.0, 0.01));
    if ((m & 2u) != 0u) on = max(on, vu * band(p.x, 1.0 - s, 1.0, 0.01));
    if ((m & 4u) != 0u) on = max(on, vl * band(p.x, 1.0 - s, 1.0, 0.01));
    if ((m & 8u) != 0u) on = max(on, hx * band(p.y, 0.0, s, 0.01));
    if ((m & 16u) != 0u) on = max(on, vl * band(p.x, 0.0, s, 0.01));
    if ((m & 32u) != 0u) on = max(on, vu * band(p.x, 0.0, s, 0.01));
    if ((m & 64u) != 0u) on = max(on, hx * band(p.y, 0.5 - 0.5 * s, 0.5 + 0.5 * s, 0.01));
    return on;
}

// The head: skin, hair above a hairline, the suit's collar on the neck, and
// with FACE the eyes, brows, lips and nostrils. The built-in head
// (src/body/default/sdf.rs) is an ellipsoid around (0, 0.69, -0.008) m,
// nose tip 0.112 m forward at 0.668 m, ears at ±0.076 m.
Material head(vec3 q, vec3 skin, vec3 hair, vec3 suit) {
    Material m = Material(skin, 0.06, 12.0, 0.0);
    if ((look_features() & SUIT) != 0u && q.y < 0.585) return Material(suit, 0.25, 40.0, 0.0);
    if ((look_features() & FACE) == 0u) return m;
    vec2 xy = vec2(abs(q.x), q.y);
    float front = q.z / max(length(q.xz), 1e-4);  // 1 facing forward, -1 back
    // The ear (a flat ellipsoid at ±0.076 m) and a margin around it.
    bool ear = length(vec3(abs(q.x) - 0.076, q.y - 0.675, q.z + 0.01) / vec3(0.03, 0.036, 0.026)) < 1.0;
    // Hair: above a line that is high on the forehead, above the ears at
    // the sides and low at the nape.
    float line = mix(0.615, 0.752, smoothstep(-0.35, 0.65, front));
    if (!ear && q.y > line) return Material(hair, 0.12, 20.0, 0.0);
    if (q.z < 0.045) return m;
    // Eyes: sclera, iris and pupil, looking ahead; lids a little darker.
    float eye = ellipse(xy, vec2(0.033, 0.700), vec2(0.014, 0.0065), 0.15);
    float iris = ellipse(xy, vec2(0.032, 0.700), vec2(0.0058, 0.0058), 0.15);
    float socket = ellipse(xy, vec2(0.033, 0.701), vec2(0.021, 0.012), 0.3);
    m.albedo *= 1.0 - 0.25 * socket;
    m.albedo = mix(m.albedo, vec3(0.75, 0.72, 0.68), eye);
    m.albedo = mix(m.albedo, vec3(0.03, 0.02, 0.015), iris);
    m.spec = mix(m.spec, 0.5, eye);
    m.shine = mix(m.shine, 80.0, eye);
    // Brows: arched, in the hair's colour.
    float arch = 0.722 + 0.004 * (1.0 - pow((xy.x - 0.034) / 0.02, 2.0));
    float brow = band(xy.x, 0.014, 0.053, 0.002) * band(q.y, arch - 0.0025, arch + 0.0025, 0.001);
    m.albedo = mix(m.albedo, hair, brow * 0.9);
    // Lips and the line between them.
    float lips = ellipse(xy, vec2(0.0, 0.630), vec2(0.023, 0.0075), 0.2);
    m.albedo = mix(m.albedo, skin * vec3(0.75, 0.42, 0.42), lips);
    m.albedo *= 1.0 - 0.7 * lips * band(q.y, 0.6292, 0.6308, 0.0006);
    // Nostrils under the nose tip.
    float nostril = ellipse(xy, vec2(0.008, 0.650), vec2(0.005, 0.003), 0.3) * step(0.09, q.z);
    m.albedo *= 1.0 - 0.7 * nostril;
    return m;
}

// The suit on torso (1), arms (2) and legs (4): the design's main colour
// and its accent pattern, seams, a zip and a logo on the chest, the lane
// armband on both upper arms, the start number on both thighs and the
// timing transponders at the ankles (colours with SUIT, relief with RELIEF).
Material suit(vec3 q, uint part, uint design, bool outer_lane, uint number) {
    vec3 main = MAIN[design], accent = ACCENT[design];
    Material m = Material(main, 0.25, 40.0, 0.0);
    float ax = abs(q.x);
    // Angle around each segment's axis, 0 facing forward (torso), outward
    // (legs) or up (arms).
    float a = 0.0;
    bool accent_on = false;
    float seam = 0.0;
    if (part == 1u) {
        a = atan(ax, q.z + 0.01);  // 0 front, pi/2 side, pi back
        seam = max(seam, band(a, 1.57 - 0.02, 1.57 + 0.02, 0.004));
        uint p = PATTERN[design];
        if (p == SIDE_PANELS) accent_on = abs(a - 1.57) < 0.42 && q.y < 0.34;
        if (p == CHEST_BAND) accent_on = abs(q.y - 0.30 + 0.35 * q.x) < 0.045 && q.z > -0.02;
        if (p == LOWER_BODY) accent_on = q.y < 0.02;
        if (p == YOKE) accent_on = q.y > 0.37 + 0.05 * cos(a);
        if (p == STRIPES) accent_on = abs(q.y - 0.27) < 0.018 || abs(q.y - 0.33) < 0.018;
        if (p == STRIPES && abs(q.y - 0.30) < 0.012) {
            m.albedo = vec3(0.02, 0.06, 0.45);
        }
        // Zip down the front from the collar, and a round logo on the left chest.
        float zip = band(q.x, -0.004, 0.004, 0.001) * band(q.y, 0.33, 0.56, 0.002) * step(0.0, q.z);
        float logo = ellipse(vec2(q.x, q.y), vec2(0.075, 0.36), vec2(0.022, 0.022), 0.08) * step(0.02, q.z);
        float centre = logo * ellipse(vec2(q.x, q.y), vec2(0.075, 0.36), vec2(0.013, 0.013), 0.1);
        if (accent_on) m.albedo = accent;
        m.albedo = mix(m.albedo, vec3(0.85), logo);
        m.albedo = mix(m.albedo, p == CHEST_BAND ? main : accent, centre);
        m.albedo = mix(m.albedo, vec3(0.12), zip);
        m.height -= 0.0006 * zip;
    } else if (part == 2u) {
        // Arms lie along x in the rest pose (shoulder 0.185 m, elbow 0.465 m).
        a = atan(q.z + 0.03, q.y - 0.445);  // 0 up, pi/2 front
        seam = max(seam, band(abs(a), 3.14 - 0.03, 3.2, 0.004));  // under the arm
        // The yoke runs on from the shoulders over the top of the arm.
        if (PATTERN[design] == YOKE) accent_on = abs(a) < 0.45 || ax < 0.24;
        if (PATTERN[design] == SIDE_PANELS) accent_on = abs(a) > 2.3;
        if (accent_on) m.albedo = accent;
        float arm_band = band(ax, 0.265, 0.315, 0.003);
        vec3 lane = outer_lane ? vec3(0.75, 0.03, 0.03) : vec3(0.88, 0.88, 0.86);
        m.albedo = mix(m.albedo, lane, arm_band);
        m.height += 0.0008 * arm_band;
    } else {
        // Legs: hips 0.085 m out, knees 0.095 m, ankles 0.10 m.
        float cx = mix(0.085, 0.10, clamp(-q.y / 0.865, 0.0, 1.0));
        a = atan(q.z - 0.0, ax - cx);  // 0 outward, pi/2 front
        seam = max(seam, band(abs(a), 3.14 - 0.03, 3.2, 0.004));  // inside leg
        seam = max(seam, band(abs(a), -0.02, 0.02, 0.004) * step(q.y, -0.08));
        uint p = PATTERN[design];
        if (p == SIDE_PANELS) accent_on = abs(a) < 0.42 && q.y > -0.75;
        if (p == LOWER_BODY) accent_on = true;
        if (p == STRIPES) accent_on = abs(abs(a) - 0.35) < 0.08 && q.y > -0.75;
        if (accent_on) m.albedo = accent;
        // Textured friction panel on the inner thigh.
        float inner = band(abs(a), 2.2, 3.3, 0.05) * band(q.y, -0.42, -0.08, 0.01);
        m.albedo *= 1.0 - 0.3 * inner;
        m.height += inner * 0.0003 * sin(q.y * 600.0) * sin(a * 30.0);
        // Start number: two digits on a white patch on the outer thigh.
        // Across the patch from back to front as seen from outside: towards
        // +z on the right leg, -z on the left.
        vec2 np = vec2(0.5 + (q.x > 0.0 ? -a : a) / 0.9, (q.y + 0.27) / 0.12);
        if (np.x > 0.0 && np.x < 1.0 && np.y > 0.0 && np.y < 1.0) {
            m.albedo = vec3(0.85);
            float tens = digit(number / 10u, vec2((np.x - 0.12) / 0.34, (np.y - 0.12) / 0.76), 0.17);
            float ones = digit(number % 10u, vec2((np.x - 0.54) / 0.34, (np.y - 0.12) / 0.76), 0.17);
            float ink = (number >= 10u ? tens : 0.0) + ones;
            m.albedo = mix(m.albedo, vec3(0.01), clamp(ink, 0.0, 1.0));
        }
        // Transponder strap and box at the ankle.
        float strap = band(q.y, -0.745, -0.715, 0.002);  // above the boot's cuff
        float box = strap * band(abs(a), 0.0, 0.5, 0.02);
        m.albedo = mix(m.albedo, vec3(0.02), strap);
        m.albedo = mix(m.albedo, vec3(0.10, 0.10, 0.11), box);
        m.spec = mix(m.spec, 0.5, box);
        m.height += 0.004 * box + 0.0015 * strap;
    }
    m.albedo *= 1.0 - 0.35 * seam;
    m.height -= 0.0008 * seam;
    // Without SUIT the paint is left off; its relief (seams, panels, the
    // band's and strap's edges) stays for RELIEF alone.
    if ((look_features() & SUIT) == 0u) {
        m.albedo = main;
        m.spec = 0.25;
    }
    return m;
}

uint hash(ivec3 k) {
    uint h = uint(k.x) * 73856093u ^ uint(k.y) * 19349663u ^ uint(k.z) * 83492791u;
    h ^= h >> 13;
    h *= 0x5bd1e995u;
    return h ^ (h >> 15);
}

// The rink and, with ARENA, the hall, painted in world coordinates
// (src/render/rink.rs) with the surface's normal n: advertising on the
// padding (panels 6 m long with block lettering), seat rows and spectators
// on the stands.
Material scene(vec3 w, vec3 n, uint part) {
    Material m = Material(SCENE[min(part - 7u, 9u)], 0.0, 1.0, 0.0);
    if ((look_features() & ARENA) == 0u) return m;
    if (part == 7u) {
        m.spec = 0.25;  // polished ice: the lamps' highlights
        m.shine = 60.0;
    }
    float u = w.x + w.z;  // along the boards and tiers, well enough
    if (part == 12u && w.y < 0.85) {
        uint panel = hash(ivec3(floor(u / 6.0), 1, 0));
        vec3 brand = BRANDS[panel % 6u];
        vec3 ink = (panel % 6u) == 5u ? BRANDS[panel / 6u % 5u] : vec3(0.92);
        // Lettering: up to 10 glyphs of 3 × 5 blocks across the middle.
        float x = fract(u / 6.0) * 14.0 - 2.0;
        float yy = (w.y - 0.2) / 0.5 * 5.0;
        m.albedo = brand;
        if (x >= 0.0 && x < 10.0 && yy >= 0.0 && yy < 5.0) {
            uint glyph = hash(ivec3(floor(u / 6.0), floor(x), 7));
            ivec2 b = ivec2(floor(fract(x) * 4.0), floor(yy));
            if (b.x < 3 && ((glyph >> uint(b.y * 3 + b.x)) & 1u) != 0u) m.albedo = ink;
        }
        m.spec = 0.3;
        m.shine = 30.0;
    } else if (part == 13u) {
        // Along the tiers: the facet's horizontal direction (exact on the
        // straights, per facet on the curves), so that a spectator stands
        // upright on the slope rather than slanting with it.
        vec2 across_n = vec2(-n.z, n.x);
        u = dot(w.xz, across_n / max(length(across_n), 1e-6));
        // Rows 0.5 m high: a seat back, then the row's people or empty seats.
        float row = floor((w.y - 1.0) / 0.5);
        float in_row = fract((w.y - 1.0) / 0.5);
        uint who = hash(ivec3(row, floor(u / 0.55), 3));
        // Dim: the hall's light is on the ice, the stands lie in its shade.
        m.albedo = in_row < 0.3 ? vec3(0.03, 0.04, 0.08) : vec3(0.02, 0.03, 0.05);
        // A third of the seats taken: a body 0.3 m wide, a head above it.
        float across = abs(fract(u / 0.55) - 0.5);
        bool body = in_row > 0.15 && in_row < 0.75 && across < 0.27;
        bool head = in_row >= 0.75 && in_row < 0.95 && across < 0.12;
        if (who % 3u == 0u && (body || head)) {
            m.albedo = head ? vec3(0.14, 0.09, 0.07) : CLOTHES[(who >> 4) % 5u];
        }
    }
    return m;
}

// Mikkelsen's bump mapping for surfaces without tangents: tilts the normal
// by the screen-space gradient of the height.
vec3 bump(vec3 n, float h) {
    vec3 dpx = dFdx(v_rel), dpy = dFdy(v_rel);
    vec3 r1 = cross(dpy, n), r2 = cross(n, dpx);
    float det = dot(dpx, r1);
    if (abs(det) < 1e-20) return n;  // seen edge-on: no screen gradient
    vec3 g = sign(det) * (dFdx(h) * r1 + dFdy(h) * r2);
    return normalize(abs(det) * n - g);
}

#ifdef TEXTURED
// The body's own texture (src/render/body_pass.rs Material, set 1): the
// image with its mip chain, and per triangle its corners' surface
// coordinates and texture coordinates (s.xyz, u) ×3, then (t0, t1, t2, 0);
// t runs down the image's rows. The corners' coordinates are the
// triangle's own, so a vertex on a seam of the texture's layout takes
// another coordinate in each triangle; the fragment finds where it lies in
// its triangle from the interpolated surface coordinates (a linear
// attribute: the same perspective-correct barycentrics), so nothing is
// split or pulled in the vertex stage.
layout(set = 1, binding = 0) uniform texture2D body_texture;
layout(set = 1, binding = 1) uniform sampler body_sampler;
layout(set = 1, binding = 2, std430) readonly buffer Corners { vec4 corners[]; };

// The weights of corners 1 and 2 (corner 0 takes the rest) of a
// displacement d from corner 0 in the plane of the edges e0, e1, whose Gram
// matrix is g = (e0·e0, e0·e1, e1·e1): linear in d, so one function gives a
// point's place in its triangle and the screen derivatives of it.
vec2 weights(vec3 e0, vec3 e1, vec3 g, vec3 d) {
    float d20 = dot(d, e0), d21 = dot(d, e1);
    return vec2(g.z * d20 - g.y * d21, g.x * d21 - g.y * d20) / (g.x * g.z - g.y * g.y);
}
#endif

// How much of the light the ice reflects at grazing incidence.
const float ICE_REFLECTANCE = 0.35;

void main() {
    // Through a variable: tests on the constant itself would be
    // specialization-constant operations, which naga's reader (the
    // interface cross-check) lacks; drivers fold these all the same.
    uint fixed_part = PART;
    uint part = fixed_part < SCENE_PART ? fixed_part : v_part;
    bool rink = fixed_part == SCENE_PART || (fixed_part == ANY_PART && v_part >= 7u);
#ifdef MIRROR
    // The ice and its markings lie in the mirror's plane.
    if (rink && part <= 10u) discard;
#endif
    uint look = pc.appearance;
    uint design = min(look & 15u, 5u);
    vec3 skin = SKIN_TONES[min((look >> 4) & 15u, 5u)];
    vec3 hair = HAIR[(look >> 8) & 3u];
    bool suit_on = (look_features() & SUIT) != 0u;
    Material mat;
    if (rink) {
        mat = scene(v_surf, normalize(v_normal), part);
    } else if (part == 0u) {
        mat = head(v_surf, skin, hair, MAIN[design]);
    } else if (part == 3u) {
        // Gloves with the suit; bare hands in the plain look.
        mat = suit_on ? Material(vec3(0.07), 0.2, 30.0, 0.0) : Material(skin, 0.06, 12.0, 0.0);
    } else if (part == 5u) {
        mat = Material(BOOT, 0.45, 60.0, 0.0);
    } else if (part == 6u) {
        // The boot's shell down to its sole 0.955 m below the pelvis, then
        // the cups, tube and blade.
        bool steel = suit_on && v_surf.y < -0.956;
        mat = steel ? Material(STEEL, 0.8, 120.0, 0.0) : Material(BOOT, 0.45, 60.0, 0.0);
    } else {
        mat = suit(v_surf, part, design, ((look >> 10) & 1u) != 0u, (look >> 16) & 255u);
    }
#ifdef TEXTURED
    // Only the body is drawn with this shader (the rink's primitives would
    // index past the table). The mip level comes from the footprint of the
    // pixel's neighbours mapped through this triangle's own coordinates:
    // the surface coordinates' derivatives (an interpolant) are reliable,
    // derivatives of values read by gl_PrimitiveID in helper lanes are not
    // on every device.
    vec3 ds_dx = dFdx(v_surf), ds_dy = dFdy(v_surf);
    uint f = uint(gl_PrimitiveID);
    vec4 c0 = corners[4u * f], c1 = corners[4u * f + 1u], c2 = corners[4u * f + 2u], t = corners[4u * f + 3u];
    vec3 e0 = c1.xyz - c0.xyz, e1 = c2.xyz - c0.xyz;
    vec3 g = vec3(dot(e0, e0), dot(e0, e1), dot(e1, e1));
    bool degenerate = g.x * g.z - g.y * g.y <= 1e-30;
    vec2 u0 = vec2(c0.w, t.x), du1 = vec2(c1.w, t.y) - u0, du2 = vec2(c2.w, t.z) - u0;
    vec2 w = degenerate ? vec2(1.0 / 3.0) : weights(e0, e1, g, v_surf - c0.xyz);
    vec2 wx = degenerate ? vec2(0.0) : weights(e0, e1, g, ds_dx);
    vec2 wy = degenerate ? vec2(0.0) : weights(e0, e1, g, ds_dy);
    // Sampled clamped into the triangle: a pixel centre past its edge still
    // takes this triangle's texels, never a neighbouring island's.
    vec3 k = max(vec3(1.0 - w.x - w.y, w), vec3(0.0));
    k /= k.x + k.y + k.z;
    vec2 uv = u0 + k.y * du1 + k.z * du2;
    vec3 painted = textureGrad(sampler2D(body_texture, body_sampler), uv, wx.x * du1 + wx.y * du2,
                               wy.x * du1 + wy.y * du2).rgb;
    mat = Material(painted, 0.2, 24.0, 0.0);
#endif
    vec3 n = normalize(v_normal);
    // Relief changes the normal for shading only; the shadow lookup keeps
    // the smooth one its bias is sized for. Derivatives are taken outside
    // any branch (they are undefined in non-uniform control flow).
    vec3 nb = bump(n, mat.height);
    vec3 ns = (look_features() & RELIEF) != 0u && !rink ? nb : n;
    vec3 l = normalize(pc.light_dir.xyz);
    // Surfaces turned from the light are dark already. The lookup point is
    // pushed 12 mm off the surface along its normal (ten shadow texels, more
    // than the mesh's facets stand off their smooth normals) and biased as
    // the light grazes it, against self-shadowing acne at the terminator.
    float ln = max(dot(n, l), 0.0);
    float shade = 1.0;
    if (!rink && ln > 0.0) {
        shade = lit(v_rel + 0.012 * n, 0.001 + 0.003 * (1.0 - ln));
    }
    float lambert = max(dot(ns, l), 0.0) * shade;
    bool specular = (look_features() & SPECULAR) != 0u && (!rink || (look_features() & ARENA) != 0u);
    // The camera is the local origin: the view direction is -v_rel; the
    // reflection sees the real point from the camera mirrored in the ice.
#ifdef MIRROR
    vec3 view = normalize(vec3(0.0, -2.0 * pc.origin.y, 0.0) - v_rel);
#else
    vec3 view = -normalize(v_rel);
#endif
    vec3 c;
    if ((look_features() & ARENA) == 0u) {
        // One light and a constant ambient share.
        c = mat.albedo * (0.25 + 0.75 * lambert);
        if (specular && lambert > 0.0) {
            c += vec3(mat.spec * pow(max(dot(ns, normalize(l + view)), 0.0), mat.shine) * shade);
        }
    } else {
        // The hall: the key light (with the skater's shadow), the two fill
        // rows, and the environment between the ice below and the roof.
        vec3 e = mix(ENV_UP, ENV_DOWN, 0.5 + 0.5 * ns.y);
        float fills = 0.0, fill_spec = 0.0;
        for (int i = 0; i < 2; i++) {
            vec3 f = normalize(FILL[i]);
            fills += 0.12 * max(dot(ns, f), 0.0);
            fill_spec += 0.4 * pow(max(dot(ns, normalize(f + view)), 0.0), mat.shine);
        }
        c = mat.albedo * (e + 0.65 * lambert + fills);
        if (specular) {
            float key = lambert > 0.0 ? pow(max(dot(ns, normalize(l + view)), 0.0), mat.shine) * shade : 0.0;
            c += vec3(mat.spec * (key + fill_spec));
        }
        if (rink && part == 16u) c = mat.albedo;  // the lamps glow
    }
#ifdef MIRROR
    // Polished ice reflects by Schlick's Fresnel term for the ray from the
    // camera to the mirrored point, scaled for ice's scratched surface.
    vec3 d = vec3(v_rel.x, -v_rel.y - 2.0 * pc.origin.y, v_rel.z);
    float cos_i = abs(d.y) / length(d);
    out_color = vec4(c, ICE_REFLECTANCE * (0.02 + 0.98 * pow(1.0 - cos_i, 5.0)));
#else
    out_color = vec4(c, 1.0);
#endif
}
