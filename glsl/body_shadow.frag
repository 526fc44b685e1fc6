#version 450
// The shadow's colour: the ice (body.frag's SCENE[0]) under ambient light only.
layout(push_constant) uniform Push {
    mat4 view_proj;
    vec4 origin;
    vec4 light_dir;
    uint outfit;
} pc;

layout(location = 0) out vec4 out_color;

void main() {
    out_color = vec4(vec3(0.80, 0.86, 0.92) * 0.45, 1.0);
}
