#version 460
// Object-order slice compositing with the default RGBA32F accumulator (colour, optical depth)
// and an R32F image for the Kahan compensation of the optical depth. The algorithm is in
// slice.glsl; slice_rgba16f.comp and slice_rgba8.comp are the low-precision variants.
// Pre-integration adds the table binding; the modes other than emission-absorption keep their
// whole state in the RGBA32F image, so their build has no compensation image.
// vkdvr-variant: preintegrated PREINTEGRATED
// vkdvr-variant: uncompensated UNCOMPENSATED
// vkdvr-variant-axis: bricked BRICKED_VOLUME
// vkdvr-variant-axis: skipping EMPTY_SPACE_SKIPPING
// vkdvr-variant-axis: storage16|storage32f STORAGE_RGBA16|STORAGE_RGBA32F
#extension GL_GOOGLE_include_directive : require
#define ACCUMULATOR_FORMAT rgba32f
#ifndef UNCOMPENSATED
#define COMPENSATED_DEPTH
#endif
#include "slice.glsl"
