#version 450
// The skater's shadow on the ice: the skinned body flattened onto the ice
// plane along the light direction (a planar projected shadow — the rink is
// flat, so this is exact on the ice; it casts no shadow on the body itself).
// Same vertex buffers and push block as body.vert.
layout(location = 0) in vec3 in_pos;
layout(location = 1) in vec3 in_normal;
layout(location = 2) in uint in_part;

layout(push_constant) uniform Push {
    mat4 view_proj;
    vec4 origin;
    vec4 light_dir;
    uint outfit;
} pc;

// Just above the ice and its markings (src/render/rink.rs: lines at 2 mm,
// blocks at 4 mm), so the shadow darkens them too.
const float SHADOW_Y = 0.005;

void main() {
    vec3 l = normalize(pc.light_dir.xyz);
    float t = (in_pos.y - SHADOW_Y) / max(l.y, 1e-3);
    vec3 q = in_pos - t * l;
    q.y = SHADOW_Y;
    gl_Position = pc.view_proj * vec4(q - pc.origin.xyz, 1.0);
}
