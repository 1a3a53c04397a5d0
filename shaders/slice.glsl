// Object-order slice compositing: the body of slice.comp (RGBA32F accumulator) and of
// slice_rgba16f.comp / slice_rgba8.comp, which differ only in the accumulator's format
// qualifier. Each entry point defines ACCUMULATOR_FORMAT, and COMPENSATED_DEPTH where the
// accumulator is precise enough for the Kahan-compensated optical depth to matter. Build
// variants (build.rs) add PREINTEGRATED (the table binding) to each, and slice.comp has an
// UNCOMPENSATED one without the compensation image, for the modes that have no optical depth.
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
//
// Features (features.glsl, chosen by the plan's specialization constants or, with UBER, at run
// time) work as in raycast.comp, on the slab segments instead of the ray steps:
// - clip planes and the crop box clip each pixel's [t_enter, t_exit] before the slab range is
//   found, so slabs outside the kept interval are skipped and the segments tile it exactly;
// - shading and gradient opacity classify each segment's midpoint sample (classified_sample);
// - modes: each keeps its per-pixel state in the accumulator's four channels (below), so the
//   image does not depend on K. Emission-absorption runs in either order and every accumulator
//   format; the other modes need RGBA32F (they store data values and unbounded sums), and
//   back to front supports additive and the projections only (the host refuses the rest);
// - pre-integration (PREINTEGRATED builds): a segment between two consecutive planes looks up
//   the table with the scalars at its two plane intersections; clipped (partial) segments use
//   the midpoint rule as in raycast.comp.
//
// Accumulator channels per mode (between dispatches):
//   emission-absorption  rgb colour, a: tau (COMPENSATED_DEPTH) or transmittance
//   additive             rgb colour
//   max / min / average  r: running max / min / length-weighted sum, g: length covered
//   isosurface           before the hit: r, g = value and t of the last sample, a = 1 (0: none
//                        yet); after: rgb = shaded surface colour, a = 2

#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_control_flow_attributes : require
// The transfer function through the sampler (common.glsl: the storage read was slower here).
#define TRANSFER_FUNCTION_SAMPLED
#include "common.glsl"
#include "features.glsl"

// 1D workgroups covering 8x8 tiles in Morton order (common.glsl: tile_pixel), so a SIMD group of
// 8 lanes is a 4x2 pixel block, as in the ray caster.
layout(local_size_x = WORKGROUP_SIZE_X * WORKGROUP_SIZE_Y) in;

layout(constant_id = SPEC_BACK_TO_FRONT) const bool BACK_TO_FRONT = false;

layout(set = 0, binding = BINDING_RESULT, rgba32f) uniform writeonly image2D result_image;
layout(std430, set = 0, binding = BINDING_SAMPLE_COUNTS) buffer SampleCounts {
    uint sample_counts[];
};
// The per-pixel state of the mode (table above).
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
    vec4 plane_normal; // xyz: unit normal of the planes; w: segment length of the pre-integration table
    uvec4 rect;        // xy: first pixel of the dispatched rectangle; zw: one past its last pixel
    uvec4 steps;       // x: first step of this dispatch; y: steps in it; z: steps in all (N);
                       // w: a streamed volume's page-table layer (common.glsl)
    vec4 chunk_planes; // streamed view-aligned slabs (BRICKED_VOLUME builds): x, y: the chunk's
    uvec4 chunk;       // planes; chunk x: its axis, y: CHUNK_* flags (CHUNK_SLABS: chunked)
} pc;

#ifdef EMPTY_SPACE_SKIPPING
// Per pixel, the ray-order slabs [x, y) between the first and the last whose segment midpoints
// may be occupied: found by the frame's first dispatch, read by the others.
layout(std430, set = 0, binding = BINDING_SLAB_RANGES) buffer SlabRanges {
    uvec2 slab_ranges[];
};
#endif

// Isosurface progress in the accumulator's alpha.
#define ISO_NO_SAMPLE 0.0
#define ISO_SAMPLED 1.0
#define ISO_HIT 2.0

// The segment of ray-order slab r: its planes' crossings, clipped to [t_enter, t_exit]. Slab 0
// and slab N-1 extend to the interval's ends. Neighbouring segments share each boundary through
// the same expression, so the segments tile [t_enter, t_exit]. The crossing of plane w is
// (w - w0) / dw, computed with the pixel's one reciprocal `inverse_dw` (1 / dw, from main):
// dividing in every segment cost the slab loop a division on its critical path. Every user of a
// crossing (the segments, the full-slab range and the default loop) goes through plane_crossing,
// so they agree to the bit.
float plane_crossing(uint w, float w0, float inverse_dw) {
    return (float(w) - w0) * inverse_dw;
}

void slab_segment(uint r, uint total, float w0, float inverse_dw, bool parallel, float t_enter, float t_exit,
                  out float a, out float b) {
    a = t_enter;
    b = t_exit;
    if (!parallel) {
        if (r > 0u) a = max(t_enter, plane_crossing(r, w0, inverse_dw));
        if (r + 1u < total) b = min(t_exit, plane_crossing(r + 1u, w0, inverse_dw));
    }
}

// Slabs per iteration of the default loop (below): as the ray caster's RAY_BATCH.
const uint SLAB_BATCH = 4u;

// The midpoint and length (0 or more) of ray-order slab r's segment.
void slab_point(uint r, uint total, float w0, float inverse_dw, bool parallel, float t_enter, float t_exit,
                vec3 origin, vec3 direction, out vec3 p, out float len) {
    float a, b;
    slab_segment(r, total, w0, inverse_dw, parallel, t_enter, t_exit, a, b);
    len = max(b - a, 0.0);
    p = origin + segment_midpoint(a, b) * direction;
}

// The full slabs [full_lo, full_hi): those whose segment is the whole slab, both planes inside
// [t_enter, t_exit] and neither slab 0 nor N-1, so that slab_segment's clamps change nothing
// and their segments follow from the two plane crossings alone. The default loop marches them
// without t_enter, t_exit and `parallel` and without the clamps' instructions (about 2 % on
// lavapipe; its spills did not change: docs/performance.md, technique 11). The guess keeps a
// slab of margin on each side; the crossings are then checked with plane_crossing, as
// slab_segment computes them. It is monotone in the slab (correctly rounded subtraction and
// multiplication by 1 / dw > 0), so every slab in between has them inside too. Where the check
// fails (rounding at an eye very far from the planes) the range is empty and every slab takes
// the general segment: the same segments either way, to the bit.
void full_slabs(uint total, float w0, float dw, float inverse_dw, bool parallel, float t_enter, float t_exit,
                out uint full_lo, out uint full_hi) {
    full_lo = uint(clamp(ceil(w0 + t_enter * dw) + 1.0, 1.0, float(total)));
    full_hi = uint(max(min(floor(w0 + t_exit * dw) - 1.0, float(total - 1u)), float(full_lo)));
    bool inside =
        plane_crossing(full_lo, w0, inverse_dw) >= t_enter && plane_crossing(full_hi, w0, inverse_dw) <= t_exit;
    if (parallel || full_lo >= full_hi || !inside) {
        full_lo = total;
        full_hi = total;
    }
}

// Front-to-back emission-absorption over ray-order slabs [q_begin, q_end), one at a time with
// the general segment: the slabs at either end of the default loop's full ones (the range's
// margins and the segments the box or the clip planes cut).
void composite_slabs(uint q_begin, uint q_end, uint total, float w0, float inverse_dw, bool parallel,
                     float t_enter, float t_exit, vec3 origin, vec3 direction, float t0, bool terminate,
                     float epsilon, inout Accumulation acc, inout uint samples, inout bool finished) {
    for (uint q = q_begin; q < q_end && !finished; ++q) {
        vec3 p;
        float len;
        slab_point(q, total, w0, inverse_dw, parallel, t_enter, t_exit, origin, direction, p, len);
        // Empty segments add nothing and are not samples (as in the general loop of main).
        if (len <= 0.0) continue;
        vec4 tf = classified_sample(p, sample_volume(p), direction);
        samples += 1u;
        accumulate_segment(acc, t0 * tf.rgb, segment_optical_depth(tf.a, len));
        finished = terminate && t0 * acc.transmittance < epsilon;
    }
}

#ifdef EMPTY_SPACE_SKIPPING
// Narrows ray-order slabs [r_begin, r_end) to those between the first and the last whose
// segment midpoints may be occupied, as the ray caster narrows its segments: from each end, leap
// over the cube of empty bricks around a midpoint to the slab one before the first beyond it.
// Every slab left out has its midpoint in an empty brick (or an empty segment) and adds exactly
// nothing, so the image is the same; the walk is per pixel, once a frame.
void occupied_slabs(vec3 origin, vec3 direction, uint total, float w0, float dw, float inverse_dw, bool parallel,
                    float t_enter, float t_exit, inout uint r_begin, inout uint r_end) {
    // Every brick that may absorb lies in the occupied bricks' box, as in the ray caster's walks:
    // start both walks a slab outside its faces (slabs wholly outside it are empty), and not at
    // all for a pixel whose ray misses it.
    float box_enter, box_exit;
    bool meets = ray_box(origin, direction, features.occupied_min.xyz, features.occupied_max.xyz, box_enter, box_exit);
    if (!parallel) {
        float entry_slab = floor(w0 + box_enter * dw) - 1.0;
        float after_exit = floor(w0 + box_exit * dw) + 2.0;
        r_begin = meets ? uint(clamp(entry_slab, float(r_begin), float(r_end))) : r_end;
        r_end = meets ? uint(clamp(after_exit, float(r_begin), float(r_end))) : r_begin;
    } else if (!meets) {
        r_begin = r_end;
    }
    vec3 voxel_origin, voxel_direction, inverse_voxel_direction;
    voxel_ray(origin, direction, voxel_origin, voxel_direction, inverse_voxel_direction);
    float a, b, cube_entry, cube_exit;
    while (r_begin < r_end) {
        slab_segment(r_begin, total, w0, inverse_dw, parallel, t_enter, t_exit, a, b);
        if (b - a > 0.0) {
            float m = segment_midpoint(a, b);
            if (classify_bricks(voxel_origin + m * voxel_direction, voxel_origin, inverse_voxel_direction,
                                cube_entry, cube_exit)) break;
            // The slab holding the cube's exit, less one for rounding; never before the next.
            float beyond = parallel ? float(r_end) : floor(w0 + cube_exit * dw) - 1.0;
            r_begin = max(uint(clamp(beyond, 0.0, float(r_end))), r_begin + 1u);
        } else {
            r_begin += 1u;
        }
    }
    while (r_end > r_begin) {
        slab_segment(r_end - 1u, total, w0, inverse_dw, parallel, t_enter, t_exit, a, b);
        if (b - a > 0.0) {
            float m = segment_midpoint(a, b);
            if (classify_bricks(voxel_origin + m * voxel_direction, voxel_origin, inverse_voxel_direction,
                                cube_entry, cube_exit)) break;
            // One past the slab holding the cube's entry, plus one for rounding.
            float before = parallel ? float(r_begin) : floor(w0 + cube_entry * dw) + 2.0;
            r_end = min(uint(clamp(before, float(r_begin), float(r_end))), r_end - 1u);
        } else {
            r_end -= 1u;
        }
    }
}
#endif

#ifdef BRICKED_VOLUME
// How many of ray-order slabs [r_begin, r_end) have their segment's midpoint before `t_plane`.
// The midpoints do not decrease with r, so the count is where the comparison flips: guessed from
// the slab holding t_plane, then moved until the midpoints on either side agree (a slab or two).
uint slabs_before(float t_plane, uint r_begin, uint r_end, uint total, float w0, float dw, float inverse_dw,
                  bool parallel, float t_enter, float t_exit) {
    float guess = parallel ? float(r_begin) : floor(w0 + t_plane * dw);
    uint k = uint(clamp(guess, float(r_begin), float(r_end)));
    float a, b;
    for (; k > r_begin; --k) {
        slab_segment(k - 1u, total, w0, inverse_dw, parallel, t_enter, t_exit, a, b);
        if (segment_midpoint(a, b) < t_plane) break;
    }
    for (; k < r_end; ++k) {
        slab_segment(k, total, w0, inverse_dw, parallel, t_enter, t_exit, a, b);
        if (!(segment_midpoint(a, b) < t_plane)) break;
    }
    return k;
}
#endif

#ifdef PREINTEGRATED
// A table entry for a segment `ratio` times as long as the table's: the optical depth scales
// exactly; the colour by alpha(ratio tau) / alpha(tau), exact for a constant medium and a
// first-order correction otherwise. Only perspective rays need it (their full segments vary
// in length across the image); an orthographic view's table is built for its segment length.
vec4 rescaled_segment(vec4 seg, float ratio) {
    float x = seg.a * ratio;
    float alpha = opacity_from_optical_depth(seg.a);
    float scale = alpha > 1.0e-30 ? opacity_from_optical_depth(x) / alpha : ratio;
    return vec4(seg.rgb * scale, x);
}
#endif

// Back to front: a segment with known emitted colour and optical depth in front of everything
// so far (C <- E + (1 - alpha) C, as accumulate_segment_behind).
void accumulate_precomputed_behind(inout Accumulation acc, vec3 emitted, float x) {
    x = min(x, OPTICAL_DEPTH_MAX);
    float alpha = opacity_from_optical_depth(x);
    acc.color += emitted - alpha * acc.color;
    precise float y = x - acc.tau_compensation;
    precise float t = acc.tau + y;
    acc.tau_compensation = (t - acc.tau) - y;
    acc.tau = t;
    acc.transmittance = exp(-acc.tau);
}

void main() {
    read_uniforms();
#ifdef BRICKED_VOLUME
    page_table_layer = int(pc.steps.w);
#endif
    uvec2 pixel = pc.rect.xy + tile_pixel();
    if (pixel.x >= pc.rect.z || pixel.y >= pc.rect.w) return;
    uint total = pc.steps.z;
    uint first = pc.steps.x;
    uint end = first + pc.steps.y;
    bool last = end == total;
    uint index = pixel.y * params.image.x + pixel.x;
    // The compositing mode: specialized, or chosen at run time by the UBER pipeline.
    int mode = UBER ? int(features.flags.z) : MODE;
    bool ea = mode == MODE_EMISSION_ABSORPTION;

    vec3 origin, direction;
    float t_min, t_enter, t_exit;
    camera_ray(pixel, origin, direction, t_min);
    bool hit = intersect_volume_box(origin, direction, t_min, t_enter, t_exit);
    if (hit && (clip_plane_count() > 0 || crop_on())) {
        clip_interval(origin, direction, t_enter, t_exit);
        hit = t_exit > t_enter;
    }

    // Ray-order slab coordinate w(t) = w0 + t * dw, increasing with t: ray-order slab r spans
    // w in [r, r + 1]. A ray going against the normal counts slabs from the far end.
    float h = pc.plane_origin.w;
    float u0 = dot(origin - pc.plane_origin.xyz, pc.plane_normal.xyz) / h;
    float du = dot(direction, pc.plane_normal.xyz) / h;
    float w0 = du < 0.0 ? float(total) - u0 : u0;
    float dw = abs(du);
    // A ray (almost) parallel to the planes stays in one slab; t(w) would overflow.
    bool parallel = dw < 1.0e-20;
    float inverse_dw = parallel ? 0.0 : 1.0 / dw;

    // Ray-order slabs [r_begin, r_end) that may hold a non-empty segment of this pixel: one slab
    // wider on each side than the exact range, so rounding never drops a segment (an empty one
    // costs an iteration that adds nothing). The same expressions run in every dispatch, so
    // every dispatch agrees on the range; the dispatch holding r_begin starts the pixel's state.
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
    // A streamed view-aligned frame's dispatches are chunked (CHUNK_SLABS) and its first one is
    // flagged; otherwise the frame's first dispatch is the one at step 0.
    bool chunked = (pc.chunk.y & CHUNK_SLABS) != 0u;
    bool frame_start = chunked ? (pc.chunk.y & CHUNK_FIRST) != 0u : first == 0u;
#ifdef EMPTY_SPACE_SKIPPING
    if (skipping_on()) {
        // The frame's first dispatch narrows the range.
        if (frame_start) {
            if (hit) {
                occupied_slabs(origin, direction, total, w0, dw, inverse_dw, parallel, t_enter, t_exit, r_begin,
                               r_end);
            }
            slab_ranges[index] = uvec2(r_begin, r_end);
        } else {
            uvec2 range = slab_ranges[index];
            r_begin = range.x;
            r_end = range.y;
        }
    }
#endif
    // The same range in dispatch order.
    uint q_begin = BACK_TO_FRONT ? total - r_end : r_begin;
    uint q_end = BACK_TO_FRONT ? total - r_begin : r_end;
    uint lo = max(first, q_begin);
    uint hi = min(end, q_end);
    bool started = q_begin < min(first, q_end);
    bool keeps_state = lo >= hi && !last;
#ifdef BRICKED_VOLUME
    if (chunked) {
        // A streamed view-aligned frame (src/render/stream.rs): the dispatch is a window of K
        // steps within a chunk of brick layers, as in the ray caster, and composites the pixel's
        // segments in the window whose midpoints lie between the chunk's planes. Rays cross the
        // chunks in dispatch order (front to back; back to front reversed) and the windows of a
        // chunk follow the steps, so each pixel composites its segments in its own order, each
        // once. The frame's first dispatch starts every pixel, its last ends it.
        last = (pc.chunk.y & CHUNK_LAST) != 0u;
        started = !frame_start;
        uint r_lo = r_begin;
        uint r_hi = r_begin;
        if (hit) {
            float t_near, t_far;
            chunk_crossings(pc.chunk_planes.xy, pc.chunk.xy, origin, direction, t_near, t_far);
            r_lo = slabs_before(t_near, r_begin, r_end, total, w0, dw, inverse_dw, parallel, t_enter, t_exit);
            r_hi = slabs_before(t_far, r_begin, r_end, total, w0, dw, inverse_dw, parallel, t_enter, t_exit);
        }
        lo = max(first, BACK_TO_FRONT ? total - r_hi : r_lo);
        hi = min(end, BACK_TO_FRONT ? total - r_lo : r_hi);
        keeps_state = lo >= hi && !last && !frame_start;
    }
#endif
    if (keeps_state) return;

    // Emission-absorption (and additive: its colour). Low-precision accumulators store the
    // transmittance T itself; it enters as the scale t0 of a fresh compensated accumulation
    // (T = t0 * exp(-tau)), and is rounded again at the store: rounding after every slab write
    // is what the precision study measures.
    Accumulation acc = accumulation_start();
    float t0 = 1.0;
    // Projections: running max / min / length-weighted sum of the value, and the length seen.
    float projected = mode == MODE_MINIMUM ? 3.0e38 : (mode == MODE_MAXIMUM ? -3.0e38 : 0.0);
    float covered = 0.0;
    // Isosurface: the last sample (value, t) and, once hit, the shaded surface.
    float iso_state = ISO_NO_SAMPLE;
    float previous_value = 0.0;
    float previous_t = 0.0;
    vec4 surface = vec4(0.0);
    uint samples = 0u;
    if (started) {
        vec4 state = imageLoad(accumulator, ivec2(pixel));
        if (ea) {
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
        } else if (mode == MODE_ADDITIVE) {
            acc.color = state.rgb;
        } else if (mode == MODE_ISOSURFACE) {
            iso_state = state.a;
            if (iso_state == ISO_HIT) {
                surface = vec4(state.rgb, 1.0);
            } else {
                previous_value = state.r;
                previous_t = state.g;
            }
        } else {
            projected = state.r;
            covered = state.g;
        }
        samples = sample_counts[index];
    }
    uint samples_before = samples;

    // Early termination applies to emission-absorption front to back only (back to front, the
    // front is still unseen); an isosurface is finished at its first hit.
    float epsilon = params.box_max.w;
    bool terminate = ea && !BACK_TO_FRONT && early_termination_on();
    bool finished = (terminate && t0 * acc.transmittance < epsilon) || iso_state == ISO_HIT;
#ifdef PREINTEGRATED
    bool use_table = ea && preintegration_on();
    // The scalar at the last plane crossing sampled: the next segment shares that plane.
    bool plane_cached = false;
    float plane_t = 0.0;
    float plane_value = 0.0;
#endif
    // Front-to-back emission-absorption without a table, the default, is marched in batches as
    // in the ray caster (raycast.comp: march_run_batched): the volume fetches of SLAB_BATCH slabs
    // are issued together, then their transfer-function lookups, then their compositing in
    // order, so the cache misses of a batch overlap instead of waiting one after another. The
    // batches cover the pixel's full slabs (full_slabs); the few slabs before and after them go
    // one at a time (composite_slabs). A zero-length segment past the batches' end, or one after
    // termination, is composited and then discarded by a select, which leaves the state as the
    // general loop's `continue` does: the same image to the bit.
    bool batched = ea && !BACK_TO_FRONT;
#ifdef PREINTEGRATED
    batched = batched && !use_table;
#endif
    if (batched && lo < hi && !finished) {
        uint full_lo, full_hi;
        full_slabs(total, w0, dw, inverse_dw, parallel, t_enter, t_exit, full_lo, full_hi);
        uint body_lo = clamp(full_lo, lo, hi);
        uint body_hi = clamp(full_hi, body_lo, hi);
        composite_slabs(lo, body_lo, total, w0, inverse_dw, parallel, t_enter, t_exit, origin, direction, t0,
                        terminate, epsilon, acc, samples, finished);
        for (uint q = body_lo; q < body_hi && !finished; q += SLAB_BATCH) {
            // The fetches stay within [body_lo, body_hi) (past its end the last slab again): a
            // streamed chunk's next slab may not be resident.
            vec3 p[SLAB_BATCH];
            float len[SLAB_BATCH];
            float value[SLAB_BATCH];
            vec4 tf[SLAB_BATCH];
            [[unroll]] for (uint k = 0u; k < SLAB_BATCH; ++k) {
                // slab_segment's expressions without its clamps, which do nothing on full slabs.
                uint r = min(q + k, body_hi - 1u);
                float a = plane_crossing(r, w0, inverse_dw);
                float b = plane_crossing(r + 1u, w0, inverse_dw);
                len[k] = q + k < body_hi ? max(b - a, 0.0) : 0.0;
                p[k] = origin + segment_midpoint(a, b) * direction;
            }
            [[unroll]] for (uint k = 0u; k < SLAB_BATCH; ++k) value[k] = sample_volume(p[k]);
            [[unroll]] for (uint k = 0u; k < SLAB_BATCH; ++k) tf[k] = classified_sample(p[k], value[k], direction);
            [[unroll]] for (uint k = 0u; k < SLAB_BATCH; ++k) {
                bool counts = !finished && len[k] > 0.0;
                samples += counts ? 1u : 0u;
                Accumulation next = acc;
                accumulate_segment(next, t0 * tf[k].rgb, segment_optical_depth(tf[k].a, len[k]));
                acc = counts ? next : acc;
                finished = finished || (terminate && t0 * acc.transmittance < epsilon);
            }
        }
        composite_slabs(body_hi, hi, total, w0, inverse_dw, parallel, t_enter, t_exit, origin, direction, t0,
                        terminate, epsilon, acc, samples, finished);
    }
    // Every other case: one slab per iteration.
    for (uint q = lo; q < hi && !finished && !batched; ++q) {
        uint r = BACK_TO_FRONT ? total - 1u - q : q;
        float a, b;
        slab_segment(r, total, w0, inverse_dw, parallel, t_enter, t_exit, a, b);
        float len = b - a;
        // Empty segments are skipped: sigma may be 1e30 (opaque), and an empty segment must not
        // count as a sample.
        if (len <= 0.0) continue;
        float tm = segment_midpoint(a, b);
        vec3 p = origin + tm * direction;
        samples += 1u;
        if (ea) {
            bool precomputed = false;
            vec4 seg = vec4(0.0);
#ifdef PREINTEGRATED
            // A full segment (between two consecutive planes; 1 / dw long): the table holds its
            // exact contribution for a scalar linear between its plane crossings.
            if (use_table && abs(len * dw - 1.0) <= 1.0e-4) {
                float front = plane_cached && plane_t == a ? plane_value : sample_volume(origin + a * direction);
                float back = plane_cached && plane_t == b ? plane_value : sample_volume(origin + b * direction);
                plane_cached = true;
                plane_t = BACK_TO_FRONT ? a : b;
                plane_value = BACK_TO_FRONT ? front : back;
                seg = preintegrated_segment(front, back);
                if (PERSPECTIVE) seg = rescaled_segment(seg, 1.0 / (dw * pc.plane_normal.w));
                seg = preintegrated_classified(seg, p, direction);
                precomputed = true;
            }
#endif
            if (precomputed) {
                if (BACK_TO_FRONT) {
                    accumulate_precomputed_behind(acc, seg.rgb, seg.a);
                } else {
                    accumulate_precomputed(acc, t0 * seg.rgb, seg.a);
                }
            } else {
                // A partial segment, or no table: the midpoint rule, exact on slabs.
                vec4 tf = classified_sample(p, sample_volume(p), direction);
                if (BACK_TO_FRONT) {
                    accumulate_segment_behind(acc, tf.rgb, segment_optical_depth(tf.a, len));
                } else {
                    // Scaling the colour by t0 adds t0 * T_local * alpha * c, the true
                    // contribution.
                    accumulate_segment(acc, t0 * tf.rgb, segment_optical_depth(tf.a, len));
                }
            }
            if (terminate) finished = t0 * acc.transmittance < epsilon;
        } else if (mode == MODE_ADDITIVE) {
            vec4 tf = classified_sample(p, sample_volume(p), direction);
            acc.color += tf.rgb * (tf.a * len);
        } else if (mode == MODE_ISOSURFACE) {
            float value = sample_volume(p);
            float iso = features.iso.x;
            if (iso_state == ISO_SAMPLED && (previous_value - iso) * (value - iso) <= 0.0 && previous_value != value) {
                surface = isosurface_hit(origin, direction, previous_t, previous_value, tm);
                iso_state = ISO_HIT;
                finished = true;
            } else {
                previous_value = value;
                previous_t = tm;
                iso_state = ISO_SAMPLED;
            }
        } else {
            float value = sample_volume(p);
            if (mode == MODE_MAXIMUM) projected = max(projected, value);
            else if (mode == MODE_MINIMUM) projected = min(projected, value);
            else projected += value * len;
            covered += len;
        }
    }

    if (last) {
        vec4 result;
        if (ea) {
            acc.transmittance *= t0;
            result = composite_over_background(acc);
        } else if (mode == MODE_ADDITIVE) {
            result = vec4(acc.color + params.background.rgb, 1.0);
        } else if (mode == MODE_ISOSURFACE) {
            result = iso_state == ISO_HIT ? surface : vec4(params.background.rgb, 0.0);
        } else if (covered > 0.0) {
            // Projections: colour of the projected value; alpha holds the value itself.
            float value = mode == MODE_AVERAGE ? projected / covered : projected;
            result = vec4(sample_transfer_function(value).rgb, value);
        } else {
            result = vec4(params.background.rgb, 0.0);
        }
        imageStore(result_image, ivec2(pixel), result);
        sample_counts[index] = samples;
    } else if (!started || samples != samples_before) {
        // A finished pixel, or one whose segments in this slab were all empty, keeps its state.
        vec4 state;
        if (ea) {
#ifdef COMPENSATED_DEPTH
            state = vec4(acc.color, acc.tau);
            imageStore(accumulator_depth, ivec2(pixel), vec4(acc.color_compensation, acc.tau_compensation));
#else
            state = vec4(acc.color - acc.color_compensation, t0 * acc.transmittance);
#endif
        } else if (mode == MODE_ADDITIVE) {
            state = vec4(acc.color, 0.0);
        } else if (mode == MODE_ISOSURFACE) {
            state = iso_state == ISO_HIT ? vec4(surface.rgb, ISO_HIT) : vec4(previous_value, previous_t, 0.0, iso_state);
        } else {
            state = vec4(projected, covered, 0.0, 0.0);
        }
        imageStore(accumulator, ivec2(pixel), state);
        sample_counts[index] = samples;
    }
}
