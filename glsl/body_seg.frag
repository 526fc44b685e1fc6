#version 450
#extension GL_GOOGLE_include_directive : require
// Part segmentation: each body part (PART_NAMES: head, torso, arms, hands,
// legs, feet, skates) as a flat grey level 30·(part + 1) in the sRGB image,
// the rink (parts from 7) as 0 like the background, so that the rink still
// occludes the skater where it is in front. The value is written linear so
// that the attachment's sRGB encoding gives back the level; the host maps
// each byte to the nearest level (render with 1 sample: resolved edges
// would mix parts).
layout(location = 0) in vec3 v_normal;
layout(location = 1) flat in uint v_part;
layout(location = 2) in vec3 v_rel;   // body.vert's outputs, unused here
layout(location = 3) in vec3 v_surf;

#include "body_common.glsl"

layout(location = 0) out vec4 out_color;

void main() {
    float s = v_part < 7u ? float(v_part + 1u) * 30.0 / 255.0 : 0.0;
    float lin = s <= 0.04045 ? s / 12.92 : pow((s + 0.055) / 1.055, 2.4);
    out_color = vec4(vec3(lin), 1.0);
}
