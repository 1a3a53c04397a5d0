// The opacity of a segment, shared by every shader that composites.

#ifndef VKDVR_OPTICS_GLSL
#define VKDVR_OPTICS_GLSL

// alpha = 1 - exp(-x) without cancellation (GLSL has no expm1). For x < 0.5 the Taylor series
// of 1 - e^-x to degree 8, in Horner form; its truncation error is below x^9/9! (relative
// 1.4e-8 at x = 0.5). Above, 1 - exp(-x) loses at most 6e-8 / (1 - e^-0.5) = 1.5e-7
// relative. The plain formula near x = 1e-3 would lose 1e-4 relative: f32 spacing next to 1
// is 6e-8.
//
// Both forms are evaluated and one selected: in lock-step SIMD lanes (lavapipe, GPUs) a branch on
// x costs every lane both sides anyway, and a select keeps the ray loop free of control flow.
float opacity_from_optical_depth(float x) {
    float series = x * (1.0 - x * (1.0 / 2.0) * (1.0 - x * (1.0 / 3.0) * (1.0 - x * (1.0 / 4.0) * (1.0 - x * (1.0 / 5.0)
                   * (1.0 - x * (1.0 / 6.0) * (1.0 - x * (1.0 / 7.0) * (1.0 - x * (1.0 / 8.0))))))));
    return x < 0.5 ? series : 1.0 - exp(-x);
}

// The largest optical depth a segment contributes. Above ~104, exp(-x) is 0 and alpha is 1 in
// f32, so the cap changes no result; it keeps tau, summed over up to 2^24 segments, finite.
// Without it, SIGMA_MAX (1e30, an opaque TF point) times a segment longer than 3.4e8, or a few
// hundred opaque segments at world scale 1e6, overflow f32, and inf - inf in the compensated sum
// is NaN (stability report, docs/stability.md).
const float OPTICAL_DEPTH_MAX = 1.0e4;

// sigma * len, capped at OPTICAL_DEPTH_MAX without ever forming an overflowing product
// (sigma <= SIGMA_MAX, len >= 0). Shaders must not rely on infinities (SPIR-V does not promise
// IEEE behaviour for them).
float optical_depth(float sigma, float len) {
    return min(sigma, OPTICAL_DEPTH_MAX / max(len, 1.0e-30)) * len;
}

#endif
