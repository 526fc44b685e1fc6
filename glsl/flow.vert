#version 450
// Forward optical flow, the vertex side: each vertex at frame t (drawn,
// through t's camera) and the same vertex at t + 1 (projected through
// t + 1's camera and handed to the fragment, interpolated perspective-
// correctly across the triangle, so every fragment gets the projection of
// its own surface point at t + 1). Positions are world coordinates; the
// matrices fold in the camera centre (see flow.rs).
layout(location = 0) in vec3 in_pos0;
layout(location = 1) in vec3 in_pos1;

layout(push_constant) uniform Push {
    mat4 vp0;
    mat4 vp1;
} pc;

layout(location = 0) out vec4 v_clip1;

void main() {
    gl_Position = pc.vp0 * vec4(in_pos0, 1.0);
    v_clip1 = pc.vp1 * vec4(in_pos1, 1.0);
}
