#version 460
// Image-order ray casting: one invocation per pixel marches its ray.
// vkdvr-variant: preintegrated PREINTEGRATED
// vkdvr-variant: skipping EMPTY_SPACE_SKIPPING
// vkdvr-variant: preintegrated_skipping PREINTEGRATED,EMPTY_SPACE_SKIPPING
// vkdvr-variant-axis: bricked BRICKED_VOLUME
// vkdvr-variant-axis: streamed RAY_STREAMED BRICKED_VOLUME
// vkdvr-variant-axis: storage16|storage32f STORAGE_RGBA16|STORAGE_RGBA32F
//
// The shape of the loop is the performance (docs/performance.md). Invocations run in lock-step
// SIMD lanes: 8 per 256-bit vector on lavapipe, 32 per warp on NVIDIA. A lane group runs as
// long as its slowest lane, and both sides of a divergent branch cost every lane. So:
//   - the sample loop is one plain `for` whose body has no branch: a zero-length segment
//     contributes zero by arithmetic, the opacity is a select, early termination is part of the
//     loop condition (a terminated lane leaves the loop; the group leaves when all have);
//   - empty space is left out before the sample loop, not tested inside it: the ray leaps over
//     cubes of empty bricks (a distance map over the brick grid) from the front to its first
//     occupied brick and from the back to its last, and samples everything between in step;
//   - the lanes of a group are a compact 4x2 pixel block on lavapipe (8x4 in a warp of 32), not
//     a row, so their rays stay close (similar lengths, empty space and termination).
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_control_flow_attributes : require
#include "common.glsl"
#include "features.glsl"

layout(local_size_x = WORKGROUP_SIZE_X * WORKGROUP_SIZE_Y) in;

// Segments per iteration of the sample loop (src/render/plan.rs: ray_unroll). Lavapipe ends
// a shader's loops after 65535 iterations in total, silently; rays with more segments take
// RAY_UNROLL of them per iteration, the inner loop unrolled by the compiler (the default
// emission-absorption loop: RAY_UNROLL batches of RAY_BATCH segments, below).
layout(constant_id = SPEC_RAY_UNROLL) const uint RAY_UNROLL = 1u;

layout(set = 0, binding = BINDING_RESULT, rgba32f) uniform writeonly image2D result_image;
layout(std430, set = 0, binding = BINDING_SAMPLE_COUNTS) writeonly buffer SampleCounts {
    uint sample_counts[];
};

#ifdef RAY_STREAMED
// A streamed volume (src/render/stream.rs): the frame is one dispatch per chunk of brick layers
// along one axis, with only that chunk's bricks (and a margin) resident in the atlas. Each
// dispatch marches the segments of its rays whose midpoints lie between the chunk's two planes;
// a ray's state waits in `ray_states` for the next chunk along it. The segments, their order and
// every operation on them are those of one dispatch over the whole volume, so the image is the
// same to the bit. Mirrored by `RayChunkPushConstants` in src/render/raycast.rs.
layout(push_constant) uniform RayChunkPushConstants {
    vec4 planes;  // x, y: the chunk's low and high planes along the axis (world units)
    uvec4 chunk;  // x: the axis; y: CHUNK_* flags; z: the page-table layer of its residency
} pc;
// CHUNK_* flags and plane_crossing: common.glsl.

// RayState between dispatches, in f32 and u32: stored and loaded exactly.
struct StoredRay {
    vec4 color_transmittance;
    vec4 color_compensation_tau;
    vec4 tau_compensation_projected_covered_previous_value;
    vec4 previous_t_crossing_t_front_value;
    uvec4 samples_done;
};
layout(std430, set = 0, binding = BINDING_RAY_STATE) buffer RayStates {
    StoredRay ray_states[];
};
#endif

// The occupancy grid and classify_bricks (EMPTY_SPACE_SKIPPING builds): features.glsl.

// Segment i of [t_enter, t_exit]: boundaries t_enter + (i - jitter) * step, clamped; the last
// ends exactly at t_exit. Positions come from i, never from repeated addition. Segments past
// the last have a <= b = t_exit: zero length.
// `precise`: no fused multiply-add, so every call site (and every build: a streamed chunk
// counts segments against the midpoints another dispatch marches) computes the same bounds.
void segment_bounds(uint i, uint segments, float t_enter, float t_exit, float step, float jitter,
                    out float a, out float b) {
    precise float front = t_enter + (float(i) - jitter) * step;
    precise float back = t_enter + (float(i + 1u) - jitter) * step;
    a = max(front, t_enter);
    b = (i + 1u == segments) ? t_exit : min(back, t_exit);
}

// BOUNDED_DEPTH and segment_optical_depth (the capped sigma * len): common.glsl.

// What a ray has gathered so far, for every mode.
struct RayState {
    Accumulation acc;
    uint samples;
    float projected;        // maximum / minimum / length-weighted sum of the value
    float covered;          // length sampled (projections)
    float previous_value;   // isosurface: the value at the previous midpoint...
    float previous_t;       // ...and its t
    float crossing_t;       // isosurface: the midpoint past the first crossing
    float front_value;      // pre-integration: the value at the current segment's front
    bool done;              // isosurface crossing found, or early termination
};

RayState ray_start(int mode) {
    RayState ray;
    ray.acc = accumulation_start();
    ray.samples = 0u;
    ray.projected = mode == MODE_MINIMUM ? 3.0e38 : (mode == MODE_MAXIMUM ? -3.0e38 : 0.0);
    ray.covered = 0.0;
    ray.crossing_t = 0.0;
    ray.previous_value = 0.0;
    ray.previous_t = 0.0;
    ray.front_value = 0.0;
    ray.done = false;
    return ray;
}

#ifdef RAY_STREAMED
// The ray's state and the segments it samples, [first, last) (found once, in the first chunk).
void store_ray(uint index, RayState ray, uint first, uint last) {
    ray_states[index] = StoredRay(vec4(ray.acc.color, ray.acc.transmittance),
                                  vec4(ray.acc.color_compensation, ray.acc.tau),
                                  vec4(ray.acc.tau_compensation, ray.projected, ray.covered, ray.previous_value),
                                  vec4(ray.previous_t, ray.crossing_t, ray.front_value, 0.0),
                                  uvec4(ray.samples, ray.done ? 1u : 0u, first, last));
}

RayState load_ray(uint index, out uint first, out uint last) {
    StoredRay s = ray_states[index];
    first = s.samples_done.z;
    last = s.samples_done.w;
    RayState ray;
    ray.acc.color = s.color_transmittance.rgb;
    ray.acc.transmittance = s.color_transmittance.a;
    ray.acc.color_compensation = s.color_compensation_tau.rgb;
    ray.acc.tau = s.color_compensation_tau.a;
    ray.acc.tau_compensation = s.tau_compensation_projected_covered_previous_value.x;
    ray.projected = s.tau_compensation_projected_covered_previous_value.y;
    ray.covered = s.tau_compensation_projected_covered_previous_value.z;
    ray.previous_value = s.tau_compensation_projected_covered_previous_value.w;
    ray.previous_t = s.previous_t_crossing_t_front_value.x;
    ray.crossing_t = s.previous_t_crossing_t_front_value.y;
    ray.front_value = s.previous_t_crossing_t_front_value.z;
    ray.samples = s.samples_done.x;
    ray.done = s.samples_done.y != 0u;
    return ray;
}
#endif

// Composites segment i. No branch depends on the lane's data except through selects, so the
// loop around it stays in step across lanes.
void march_segment(inout RayState ray, int mode, uint i, uint segments, vec3 origin, vec3 direction,
                   float t_enter, float t_exit, float step, float jitter) {
    float a, b;
    segment_bounds(i, segments, t_enter, t_exit, step, jitter, a, b);
    // A zero-length segment (sigma may be 1e30: opaque) adds nothing and is not a sample.
    float len = max(b - a, 0.0);
    bool counts = len > 0.0;
    float tm = segment_midpoint(a, b);
    vec3 p = origin + tm * direction;
    ray.samples += counts ? 1u : 0u;
    if (mode == MODE_EMISSION_ABSORPTION) {
        // Only with the pre-integration table: march_run sends emission-absorption without one
        // to march_run_batched.
#ifdef PREINTEGRATED
        float back_value = sample_volume(origin + b * direction);
        if (abs(len - step) <= 1.0e-4 * step) {
            // A full step: the table holds its exact contribution for a scalar linear between
            // front and back.
            vec4 seg = preintegrated_classified(preintegrated_segment(ray.front_value, back_value), p, direction);
            accumulate_precomputed(ray.acc, seg.rgb, seg.a);
        } else {
            // Partial first or last segment (or one of zero length): the midpoint rule, exact
            // on slabs.
            vec4 tf = classified_sample(p, sample_volume(p), direction);
            accumulate_segment(ray.acc, tf.rgb, segment_optical_depth(tf.a, len));
        }
        ray.front_value = back_value;
        ray.done = early_termination_on() && ray.acc.transmittance < params.box_max.w;
#endif
    } else if (mode == MODE_ADDITIVE) {
        vec4 tf = classified_sample(p, sample_volume(p), direction);
        ray.acc.color += tf.rgb * (tf.a * len);
    } else if (mode == MODE_ISOSURFACE) {
        // The first crossing ends the ray; it is refined after the loop, so the bisection is
        // not a branch that every lane pays in every iteration.
        float value = sample_volume(p);
        float iso = features.iso.x;
        bool crossing = counts && i > 0u && (ray.previous_value - iso) * (value - iso) <= 0.0 && ray.previous_value != value;
        ray.crossing_t = crossing ? tm : ray.crossing_t;
        ray.done = crossing;
        ray.previous_value = (counts && !crossing) ? value : ray.previous_value;
        ray.previous_t = (counts && !crossing) ? tm : ray.previous_t;
    } else {
        float value = sample_volume(p);
        float projected = mode == MODE_MAXIMUM ? max(ray.projected, value)
                        : (mode == MODE_MINIMUM ? min(ray.projected, value) : ray.projected + value * len);
        ray.projected = counts ? projected : ray.projected;
        ray.covered += len;
    }
}

// Emission-absorption without a table, in batches: RAY_BATCH segments per iteration, all their
// volume fetches issued first, then all their transfer-function lookups, then their compositing
// in order. Measured 5-10 % faster than a software pipeline fetching two segments ahead, at the
// coarse steps and at the default (docs/performance.md, "Batched fetches"). Presumably (not
// counted: no hardware counters) because the loop waits on the fetches' cache misses, which an
// out-of-order core overlaps only when they sit together in its reorder window, and one
// iteration is a few hundred instructions: a batch puts eight independent gathers side by side.
// On a GPU the batch is four independent texture reads in flight per thread.
// Each segment gets the same values, classified and composited in the same order, as the
// one-segment loop did. A segment past `end` (fetched at end - 1, so a streamed chunk's
// successor is never read) or after termination keeps the state by a select: adding its zero
// contribution would leave the compensated sums unchanged too, but for a rounding tie, and the
// select makes it exact. The image is the same to the bit.
// The loop budget's RAY_UNROLL (render/plan.rs: ray_unroll) is sized for one segment per
// iteration, so with batches it is four times as cautious as it needs to be.
const uint RAY_BATCH = 4u;

// The midpoint and length of segment i, as march_segment computes them.
void segment_point(uint i, uint segments, vec3 origin, vec3 direction, float t_enter, float t_exit, float step,
                   float jitter, out vec3 p, out float len) {
    float a, b;
    segment_bounds(i, segments, t_enter, t_exit, step, jitter, a, b);
    len = max(b - a, 0.0);
    p = origin + segment_midpoint(a, b) * direction;
}

void march_batch(inout RayState ray, uint i, uint end, uint segments, vec3 origin, vec3 direction,
                 float t_enter, float t_exit, float step, float jitter) {
    vec3 p[RAY_BATCH];
    float len[RAY_BATCH];
    float value[RAY_BATCH];
    vec4 tf[RAY_BATCH];
    [[unroll]] for (uint k = 0u; k < RAY_BATCH; ++k) {
        segment_point(min(i + k, end - 1u), segments, origin, direction, t_enter, t_exit, step, jitter, p[k], len[k]);
        len[k] = i + k < end ? len[k] : 0.0;
    }
    [[unroll]] for (uint k = 0u; k < RAY_BATCH; ++k) value[k] = sample_volume(p[k]);
    [[unroll]] for (uint k = 0u; k < RAY_BATCH; ++k) tf[k] = classified_sample(p[k], value[k], direction);
    [[unroll]] for (uint k = 0u; k < RAY_BATCH; ++k) {
        // A zero-length segment (sigma may be 1e30: opaque) adds nothing and is not a sample.
        bool live = !ray.done && len[k] > 0.0;
        Accumulation next = ray.acc;
        accumulate_segment(next, tf[k].rgb, segment_optical_depth(tf[k].a, len[k]));
        ray.acc = live ? next : ray.acc;
        ray.samples += live ? 1u : 0u;
        ray.done = ray.done || (early_termination_on() && ray.acc.transmittance < params.box_max.w);
    }
}

// RAY_UNROLL batches per iteration where rays are long (the loop budget, above).
void march_run_batched(inout RayState ray, inout uint i, uint end, uint segments, vec3 origin, vec3 direction,
                       float t_enter, float t_exit, float step, float jitter) {
    for (; i < end && !ray.done; i += RAY_BATCH * RAY_UNROLL) {
        [[unroll]] for (uint k = 0u; k < RAY_UNROLL; ++k) {
            uint first = i + k * RAY_BATCH;
            if (k == 0u || (first < end && !ray.done)) {
                march_batch(ray, first, end, segments, origin, direction, t_enter, t_exit, step, jitter);
            }
        }
    }
}

// Segments [i, end) in one loop; RAY_UNROLL per iteration where rays are long (segments past
// the ray's last have zero length and add nothing).
void march_run(inout RayState ray, int mode, inout uint i, uint end, uint segments, vec3 origin, vec3 direction,
               float t_enter, float t_exit, float step, float jitter) {
    bool table = false;
#ifdef PREINTEGRATED
    table = preintegration_on();
#endif
    if (mode == MODE_EMISSION_ABSORPTION && !table) {
        march_run_batched(ray, i, end, segments, origin, direction, t_enter, t_exit, step, jitter);
        return;
    }
    for (; i < end && !ray.done; i += RAY_UNROLL) {
        [[unroll]] for (uint k = 0u; k < RAY_UNROLL; ++k) {
            // The run ends exactly at `end` (the last segment skipping keeps, or a streamed
            // chunk's last, whose successor the next chunk marches), as with RAY_UNROLL = 1.
            bool inside = i + k < end;
            if (k == 0u || (inside && !ray.done)) {
                march_segment(ray, mode, i + k, segments, origin, direction, t_enter, t_exit, step, jitter);
            }
        }
    }
}

// The segments of the ray to sample, [first, last): all of them, or with skipping those between
// the first and the last whose midpoints may be occupied.
void sampled_segments(vec3 origin, vec3 direction, float t_enter, float t_exit, float step, float jitter,
                      uint segments, out uint first, out uint last) {
    first = 0u;
    last = segments;
#ifdef EMPTY_SPACE_SKIPPING
    if (skipping_on()) {
        // Every brick that may absorb lies in the occupied bricks' box (src/render/empty_space.rs:
        // occupied_world_box): both walks start at its faces, a segment or more outside them, so a
        // ray that misses it walks not at all and the others skip the leaps to reach it.
        // Segment i > 0 has its midpoint at t_enter + (i + 0.5 - jitter) * step (the first and last
        // are clipped to the ray, which only moves their midpoints inwards).
        float box_enter, box_exit;
        bool meets = ray_box(origin, direction, features.occupied_min.xyz, features.occupied_max.xyz, box_enter, box_exit);
        float lead = floor((box_enter - t_enter) / step + jitter - 0.5) - 1.0;
        float trail = ceil((box_exit - t_enter) / step + jitter - 0.5) + 2.0;
        first = meets ? uint(clamp(lead, 0.0, float(segments))) : segments;
        last = meets ? uint(clamp(trail, float(first), float(segments))) : segments;
        vec3 voxel_origin, voxel_direction, inverse_voxel_direction;
        voxel_ray(origin, direction, voxel_origin, voxel_direction, inverse_voxel_direction);
        // Tight entry: leap from the front over cubes of empty bricks to the first segment whose
        // midpoint may be occupied.
        while (first < last) {
            float a, b;
            segment_bounds(first, segments, t_enter, t_exit, step, jitter, a, b);
            float cube_entry, cube_exit;
            bool occupied = classify_bricks(voxel_origin + (0.5 * (a + b)) * voxel_direction, voxel_origin,
                                            inverse_voxel_direction, cube_entry, cube_exit);
            if (occupied) break;
            // Every segment whose midpoint lies in the cube adds exactly nothing. Resume one
            // segment before the first beyond it (f32 rounding), never before the next one.
            float beyond = clamp(ceil((cube_exit - t_enter) / step + jitter - 0.5), 0.0, float(segments));
            first = max(uint(max(beyond - 1.0, 0.0)), first + 1u);
        }
        // Tight exit: the same from the back; `last` is one past the last segment to sample.
        while (last > first) {
            float a, b;
            segment_bounds(last - 1u, segments, t_enter, t_exit, step, jitter, a, b);
            float cube_entry, cube_exit;
            bool occupied = classify_bricks(voxel_origin + (0.5 * (a + b)) * voxel_direction, voxel_origin,
                                            inverse_voxel_direction, cube_entry, cube_exit);
            if (occupied) break;
            // The last segment whose midpoint lies before the cube, plus one for rounding.
            float before = floor((cube_entry - t_enter) / step + jitter - 0.5);
            last = min(uint(clamp(before + 2.0, 0.0, float(segments))), last - 1u);
        }
        // Between them, every lane samples in step. Leaping over the empty runs inside as well
        // (per lane, or when the whole group is empty) took up to 30 % fewer samples on the
        // shared volumes but ran 1.3-3.5x slower on lavapipe: lanes leaping at different times
        // wait for each other (docs/performance.md).
    }
#endif
}

#ifdef RAY_STREAMED
// How many of the ray's segments have their midpoint before the ray parameter `t_plane`. The
// midpoints march_segment uses do not decrease with the index, so the count is where the
// comparison flips: estimated from the step, then moved until the midpoints on either side
// agree (a segment or two at most; a binary search took ~20 iterations). Two chunks that share
// a plane therefore split the segments exactly, each segment in one.
uint segments_before(float t_plane, uint segments, float t_enter, float t_exit, float step, float jitter) {
    float estimate = clamp(ceil((t_plane - t_enter) / step + jitter - 0.5), 0.0, float(segments));
    uint k = uint(estimate);
    float a, b;
    for (; k > 0u; --k) {
        segment_bounds(k - 1u, segments, t_enter, t_exit, step, jitter, a, b);
        if (segment_midpoint(a, b) < t_plane) break;
    }
    for (; k < segments; ++k) {
        segment_bounds(k, segments, t_enter, t_exit, step, jitter, a, b);
        if (!(segment_midpoint(a, b) < t_plane)) break;
    }
    return k;
}
#endif

void main() {
    read_uniforms();
    // Only the pixels whose rays can meet what adds to the image are dispatched; the others
    // were cleared to a missing ray's result (render/renderer.rs).
    uvec2 pixel = params.pixel_rect.xy + tile_pixel();
    if (pixel.x >= params.pixel_rect.z || pixel.y >= params.pixel_rect.w) return;
    // The compositing mode: specialized, or chosen at run time by the UBER pipeline.
    int mode = UBER ? int(features.flags.z) : MODE;

    vec3 origin, direction;
    float t_min, t_enter, t_exit;
    camera_ray(pixel, origin, direction, t_min);
    bool hit = intersect_volume_box(origin, direction, t_min, t_enter, t_exit);
    if (hit && (clip_plane_count() > 0 || crop_on())) {
        clip_interval(origin, direction, t_enter, t_exit);
        hit = t_exit > t_enter;
    }
    float step = params.box_min.w;
    float jitter = jitter_on() ? jitter_offset(pixel, params.image.z) : 0.0;
    uint segments = hit ? uint(ceil((t_exit - t_enter) / step + jitter)) : 0u;

#ifdef RAY_STREAMED
    page_table_layer = int(pc.chunk.z);
    uint ray_index = pixel.y * params.image.x + pixel.x;
    bool first_chunk = (pc.chunk.y & CHUNK_FIRST) != 0u;
    bool last_chunk = (pc.chunk.y & CHUNK_LAST) != 0u;
    // This chunk's segments of the ray: [chunk_start, chunk_end).
    uint chunk_start = 0u;
    uint chunk_end = 0u;
    if (hit) {
        float t_near, t_far;
        chunk_crossings(pc.planes.xy, pc.chunk.xy, origin, direction, t_near, t_far);
        // Every midpoint lies in [t_enter, t_exit]: a chunk wholly before or after holds none.
        if (t_far > t_enter && t_near <= t_exit) {
            chunk_start = segments_before(t_near, segments, t_enter, t_exit, step, jitter);
            chunk_end = segments_before(t_far, segments, t_enter, t_exit, step, jitter);
        }
    }
    // A ray with nothing in this chunk keeps its state as it is (the first chunk starts it, the
    // last writes its pixel).
    if (chunk_start >= chunk_end && !first_chunk && !last_chunk) return;
    uint first = 0u;
    uint last = 0u;
    RayState ray;
    if (first_chunk) {
        ray = ray_start(mode);
        ray.previous_t = t_enter;
        if (hit) sampled_segments(origin, direction, t_enter, t_exit, step, jitter, segments, first, last);
    } else {
        ray = load_ray(ray_index, first, last);
        // A ray done in an earlier chunk wrote its pixel there.
        if (ray.done) return;
    }
    uint start = max(first, chunk_start);
    uint end = min(last, chunk_end);
#else
    RayState ray = ray_start(mode);
    ray.previous_t = t_enter;
    uint start = 0u;
    uint end = 0u;
    if (hit) sampled_segments(origin, direction, t_enter, t_exit, step, jitter, segments, start, end);
    uint first = start;
#endif
    if (hit) {
#ifdef PREINTEGRATED
        // The front value of the ray's first segment; later chunks carry it in the state.
        if (preintegration_on() && start == first && start < end) {
            float a, b;
            segment_bounds(first, segments, t_enter, t_exit, step, jitter, a, b);
            ray.front_value = sample_volume(origin + a * direction);
        }
#endif
        march_run(ray, mode, start, end, segments, origin, direction, t_enter, t_exit, step, jitter);
    }

#ifdef RAY_STREAMED
    if (!last_chunk) {
        store_ray(ray_index, ray, first, last);
        // A ray that goes on writes its pixel in a later chunk.
        if (!ray.done) return;
    }
#endif
    vec4 result;
    if (mode == MODE_EMISSION_ABSORPTION) {
        result = composite_over_background(ray.acc);
    } else if (mode == MODE_ADDITIVE) {
        result = vec4(ray.acc.color + params.background.rgb, 1.0);
    } else if (mode == MODE_ISOSURFACE) {
        result = ray.done ? isosurface_hit(origin, direction, ray.previous_t, ray.previous_value, ray.crossing_t)
                          : vec4(params.background.rgb, 0.0);
    } else if (ray.covered > 0.0) {
        // Projections: colour of the projected value; alpha holds the value itself.
        float value = mode == MODE_AVERAGE ? ray.projected / ray.covered : ray.projected;
        result = vec4(sample_transfer_function(value).rgb, value);
    } else {
        result = vec4(params.background.rgb, 0.0);
    }
    imageStore(result_image, ivec2(pixel), result);
    sample_counts[pixel.y * params.image.x + pixel.x] = ray.samples;
}
