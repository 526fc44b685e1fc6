#version 450
#extension GL_GOOGLE_include_directive : require
// body.frag for a body that brings its own texture image: the albedo comes
// from the image at the body's texture coordinates (glsl/body_shade.glsl).
#define TEXTURED
#include "body_shade.glsl"
