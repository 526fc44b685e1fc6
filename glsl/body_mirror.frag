#version 450
#extension GL_GOOGLE_include_directive : require
// The skater's (and the hall's) reflection in the polished ice: the colour
// of each real point, drawn at its mirror image below the ice and blended
// over the ice with a Fresnel weight (src/render/body_pass.rs: depth test
// "farther than what is drawn", no depth write).
#define MIRROR
#include "body_shade.glsl"
