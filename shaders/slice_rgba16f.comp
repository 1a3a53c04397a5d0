#version 460
// Slice compositing with an RGBA16F accumulator (colour, transmittance), rounded to half
// precision after every slab write: the precision study's FP16 column. See slice.glsl.
// vkdvr-variant: preintegrated PREINTEGRATED
// vkdvr-variant-axis: bricked BRICKED_VOLUME
// vkdvr-variant-axis: skipping EMPTY_SPACE_SKIPPING
// vkdvr-variant-axis: storage16|storage32f STORAGE_RGBA16|STORAGE_RGBA32F
#extension GL_GOOGLE_include_directive : require
#define ACCUMULATOR_FORMAT rgba16f
#include "slice.glsl"
