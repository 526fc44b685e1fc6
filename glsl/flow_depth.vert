#version 450
// The depth of frame t + 1 through t + 1's camera, for the flow's occlusion
// test: the same positions and push block as flow.vert, depth only.
layout(location = 0) in vec3 in_pos0;

layout(push_constant) uniform Push {
    mat4 vp0;
    mat4 vp1;
} pc;

void main() {
    gl_Position = pc.vp1 * vec4(in_pos0, 1.0);
}
