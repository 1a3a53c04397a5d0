// Object-order slice compositing: the body of slice.comp (RGBA32F accumulator) and of
// slice_rgba16f.comp / slice_rgba8.comp, which differ only in the accumulator's format
// qualifier. Each entry point defines ACCUMULATOR_FORMAT, and COMPENSATED_DEPTH where the
// accumulator is precise enough for the Kahan-compensated optical depth to matter.
//
// Geometry (see src/render/slice.rs, `SlicePlan`): the volume is cut into N slabs of thickness h
// between parallel planes; slab j holds the points with slab coordinate
// u(p) = dot(p - plane_origin, plane_normal) / h in [j, j + 1]. Object-aligned slicing uses a
// volume axis as the normal, view-aligned slicing the camera's forward axis; the shader does
// not care which. Along a pixel's ray u is linear in t, so the planes cut [t_enter, t_exit] into
// segments; each segment is sampled once at its midpoint (exactly on the slab's centre plane
// unless the box clips it) and composited with the exponential opacity of its actual length.
//
// Order: dispatch after dispatch, step q = 0 .. N-1 visits, for every pixel, the q-th slab its
// own ray crosses (front to back) or the (N-1-q)-th (back to front). For orthographic views,
// and perspective views with the eye outside the slab range, that is the same slab for every
// pixel; rays that cross the planes the other way (eye between the planes) walk them in
// reverse, so every pixel composites in its own ray order.
//
// State between dispatches lives in the accumulator image (plus the compensation image and the
// per-pixel sample counter); within one dispatch of K steps it stays in registers.

#extension GL_GOOGLE_include_directive : require
#include "common.glsl"

layout(local_size_x = WORKGROUP_SIZE_X, local_size_y = WORKGROUP_SIZE_Y) in;

layout(constant_id = SPEC_BACK_TO_FRONT) const bool BACK_TO_FRONT = false;

layout(set = 0, binding = BINDING_RESULT, rgba32f) uniform writeonly image2D result_image;
layout(std430, set = 0, binding = BINDING_SAMPLE_COUNTS) buffer SampleCounts {
    uint sample_counts[];
};
// rgb: composited colour; a: transmittance, or the optical depth tau with COMPENSATED_DEPTH.
layout(set = 0, binding = BINDING_ACCUMULATOR, ACCUMULATOR_FORMAT) uniform image2D accumulator;
#ifdef COMPENSATED_DEPTH
// rgb: the Kahan compensation of the colour sum, a: that of tau, so that the colour and
// T = exp(-tau) keep the ray caster's ~7 digits however many dispatches the traversal is split
// into (the result does not depend on K).
layout(set = 0, binding = BINDING_ACCUMULATOR_DEPTH, rgba32f) uniform image2D accumulator_depth;
#endif

// Push constants of one dispatch. Mirrored by `SlicePushConstants` in src/render/slice.rs (size
// asserted there); change both together.
layout(push_constant) uniform SlicePushConstants {
    vec4 plane_origin; // xyz: a point on slab boundary 0; w: slab thickness h along the normal
    vec4 plane_normal; // xyz: unit normal of the planes
    uvec4 rect;        // xy: first pixel of the dispatched rectangle; zw: one past its last pixel
    uvec4 steps;       // x: first step of this dispatch; y: steps in it; z: steps in all (N)
} pc;

void main() {
    uvec2 pixel = pc.rect.xy + gl_GlobalInvocationID.xy;
    if (pixel.x >= pc.rect.z || pixel.y >= pc.rect.w) return;
    uint total = pc.steps.z;
    uint first = pc.steps.x;
    uint end = first + pc.steps.y;
    bool last = end == total;
    uint index = pixel.y * params.image.x + pixel.x;

    vec3 origin, direction;
    float t_min, t_enter, t_exit;
    camera_ray(pixel, origin, direction, t_min);
    bool hit = intersect_volume_box(origin, direction, t_min, t_enter, t_exit);

    // Ray-order slab coordinate w(t) = w0 + t * dw, increasing with t: ray-order slab r spans
    // w in [r, r + 1]. A ray going against the normal counts slabs from the far end.
    float h = pc.plane_origin.w;
    float u0 = dot(origin - pc.plane_origin.xyz, pc.plane_normal.xyz) / h;
    float du = dot(direction, pc.plane_normal.xyz) / h;
    float w0 = du < 0.0 ? float(total) - u0 : u0;
    float dw = abs(du);
    // A ray (almost) parallel to the planes stays in one slab; t(w) would overflow.
    bool parallel = dw < 1.0e-20;

    // Ray-order slabs [r_begin, r_end) that may hold a non-empty segment of this pixel: one slab
    // wider on each side than the exact range, so rounding never drops a segment (an empty one
    // costs a skipped iteration). The same expressions run in every dispatch, so every dispatch
    // agrees on the range; the dispatch holding r_begin starts the pixel's state.
    uint r_begin = 0u;
    uint r_end = 0u;
    if (hit) {
        if (parallel) {
            r_begin = uint(clamp(floor(w0), 0.0, float(total - 1u)));
            r_end = r_begin + 1u;
        } else {
            r_begin = uint(clamp(floor(w0 + t_enter * dw) - 1.0, 0.0, float(total - 1u)));
            r_end = uint(clamp(ceil(w0 + t_exit * dw) + 1.0, 1.0, float(total)));
        }
    }
    // The same range in dispatch order.
    uint q_begin = BACK_TO_FRONT ? total - r_end : r_begin;
    uint q_end = BACK_TO_FRONT ? total - r_begin : r_end;
    uint lo = max(first, q_begin);
    uint hi = min(end, q_end);
    if (lo >= hi && !last) return;
    bool started = q_begin < min(first, q_end);

    // Low-precision accumulators store the transmittance T itself; it enters as the scale t0
    // of a fresh compensated accumulation (T = t0 * exp(-tau)), and is rounded again at the
    // store: rounding after every slab write is what the precision study measures.
    Accumulation acc = accumulation_start();
    float t0 = 1.0;
    uint samples = 0u;
    if (started) {
        vec4 state = imageLoad(accumulator, ivec2(pixel));
        acc.color = state.rgb;
#ifdef COMPENSATED_DEPTH
        acc.tau = state.a;
        vec4 compensation = imageLoad(accumulator_depth, ivec2(pixel));
        acc.tau_compensation = compensation.a;
        acc.color_compensation = compensation.rgb;
        acc.transmittance = exp(-acc.tau);
#else
        t0 = state.a;
#endif
        samples = sample_counts[index];
    }
    uint samples_before = samples;

    // Early termination applies front to back only (back to front, the front is still unseen).
    float epsilon = params.box_max.w;
    bool finished = EARLY_TERMINATION && !BACK_TO_FRONT && t0 * acc.transmittance < epsilon;
    for (uint q = lo; q < hi && !finished; ++q) {
        uint r = BACK_TO_FRONT ? total - 1u - q : q;
        float a = t_enter;
        float b = t_exit;
        if (!parallel) {
            // Neighbouring segments share each boundary through the same expression, and the
            // first and last are clipped at the box, so the segments tile [t_enter, t_exit].
            if (r > 0u) a = max(t_enter, (float(r) - w0) / dw);
            if (r + 1u < total) b = min(t_exit, (float(r + 1u) - w0) / dw);
        }
        float len = b - a;
        // Empty segments are skipped: sigma may be 1e30 (opaque), and an empty segment must not
        // count as a sample.
        if (len <= 0.0) continue;
        vec3 p = origin + (0.5 * (a + b)) * direction;
        vec4 tf = sample_transfer_function(sample_volume(p));
        if (BACK_TO_FRONT) {
            accumulate_segment_behind(acc, tf.rgb, optical_depth(tf.a, len));
        } else {
            // Scaling the colour by t0 adds t0 * T_local * alpha * c, the true contribution.
            accumulate_segment(acc, t0 * tf.rgb, optical_depth(tf.a, len));
        }
        samples += 1u;
        if (EARLY_TERMINATION && !BACK_TO_FRONT) finished = t0 * acc.transmittance < epsilon;
    }

    if (last) {
        acc.transmittance *= t0;
        imageStore(result_image, ivec2(pixel), composite_over_background(acc));
        sample_counts[index] = samples;
    } else if (!started || samples != samples_before) {
        // A finished pixel, or one whose segments in this slab were all empty, keeps its state.
#ifdef COMPENSATED_DEPTH
        imageStore(accumulator, ivec2(pixel), vec4(acc.color, acc.tau));
        imageStore(accumulator_depth, ivec2(pixel), vec4(acc.color_compensation, acc.tau_compensation));
#else
        imageStore(accumulator, ivec2(pixel), vec4(acc.color - acc.color_compensation, t0 * acc.transmittance));
#endif
        sample_counts[index] = samples;
    }
}
