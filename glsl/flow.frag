#version 450
// Forward optical flow, the fragment side: the surface point's normalised
// device coordinates at t + 1 and its depth along t + 1's optical axis (clip
// w); alpha 1 marks a drawn pixel. The CPU turns NDC into pixels and
// subtracts the pixel's centre (flow.rs), in f64.
layout(location = 0) in vec4 v_clip1;
layout(location = 0) out vec4 o_flow;

void main() {
    o_flow = vec4(v_clip1.xy / v_clip1.w, v_clip1.w, 1.0);
}
