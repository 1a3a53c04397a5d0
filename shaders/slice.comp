#version 460
// Object-order slice compositing with the default RGBA32F accumulator (colour, optical depth)
// and an R32F image for the Kahan compensation of the optical depth. The algorithm is in
// slice.glsl; slice_rgba16f.comp and slice_rgba8.comp are the low-precision variants.
#extension GL_GOOGLE_include_directive : require
#define ACCUMULATOR_FORMAT rgba32f
#define COMPENSATED_DEPTH
#include "slice.glsl"
