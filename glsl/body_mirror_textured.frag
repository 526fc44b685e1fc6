#version 450
#extension GL_GOOGLE_include_directive : require
// body_mirror.frag for a body with its own texture image.
#define MIRROR
#define TEXTURED
#include "body_shade.glsl"
