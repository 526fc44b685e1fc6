#version 450
#extension GL_GOOGLE_include_directive : require
// The camera's view of the skater and the rink: glsl/body_shade.glsl.
#include "body_shade.glsl"
