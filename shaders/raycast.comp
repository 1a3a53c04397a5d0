#version 460
// Image-order ray casting: one invocation per pixel marches its ray.
// vkdvr-variant: preintegrated PREINTEGRATED
// vkdvr-variant: skipping EMPTY_SPACE_SKIPPING
// vkdvr-variant: preintegrated_skipping PREINTEGRATED,EMPTY_SPACE_SKIPPING
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_control_flow_attributes : require
#include "common.glsl"
#include "features.glsl"

layout(local_size_x = WORKGROUP_SIZE_X, local_size_y = WORKGROUP_SIZE_Y) in;

// Segments per iteration of the ray loop (src/render/plan.rs: ray_unroll). Lavapipe ends every
// loop of an invocation after 65535 iterations in total, silently; rays with more segments take
// RAY_UNROLL of them per iteration of the outer loop, the inner loop unrolled by the compiler.
layout(constant_id = SPEC_RAY_UNROLL) const uint RAY_UNROLL = 1u;

layout(set = 0, binding = BINDING_RESULT, rgba32f) uniform writeonly image2D result_image;
layout(std430, set = 0, binding = BINDING_SAMPLE_COUNTS) writeonly buffer SampleCounts {
    uint sample_counts[];
};

#ifdef EMPTY_SPACE_SKIPPING
// 1 per brick of BRICK_SIZE^3 voxels that may absorb, 0 for empty ones (src/render/empty_space.rs).
layout(set = 0, binding = BINDING_OCCUPANCY) uniform usampler3D occupancy_grid;

bool skipping_on() { return UBER ? (features.flags.x & FLAG_EMPTY_SPACE_SKIPPING) != 0u : true; }

// The brick holding the point at t.
ivec3 brick_at(vec3 origin, vec3 direction, float t) {
    vec3 voxel = volume_coordinate(origin + t * direction) * vec3(params.volume_dims.xyz);
    return clamp(ivec3(floor(voxel / float(BRICK_SIZE))), ivec3(0), textureSize(occupancy_grid, 0) - 1);
}

// Where the ray leaves `brick`.
float brick_exit(vec3 origin, vec3 direction, ivec3 brick) {
    vec3 dims = vec3(params.volume_dims.xyz);
    vec3 extent = 1.0 / params.inv_extent.xyz;
    vec3 lo = params.box_min.xyz + vec3(brick * BRICK_SIZE) / dims * extent;
    vec3 hi = params.box_min.xyz + min(vec3((brick + 1) * BRICK_SIZE), dims) / dims * extent;
    float exit = 3.0e38;
    for (int axis = 0; axis < 3; ++axis) {
        float d = direction[axis];
        if (abs(d) < 1.0e-30) continue;
        exit = min(exit, ((d > 0.0 ? hi[axis] : lo[axis]) - origin[axis]) / d);
    }
    return exit;
}
#endif

// Segment i of [t_enter, t_exit]: boundaries t_enter + (i - jitter) * step, clamped; the last
// ends exactly at t_exit. Positions come from i, never from repeated addition.
void segment_bounds(uint i, uint segments, float t_enter, float t_exit, float step, float jitter,
                    out float a, out float b) {
    a = max(t_enter + (float(i) - jitter) * step, t_enter);
    b = (i + 1u == segments) ? t_exit : min(t_enter + (float(i + 1u) - jitter) * step, t_exit);
}

void main() {
    uvec2 pixel = gl_GlobalInvocationID.xy;
    if (pixel.x >= params.image.x || pixel.y >= params.image.y) return;
    // The compositing mode: specialized, or chosen at run time by the UBER pipeline.
    int mode = UBER ? int(features.flags.z) : MODE;

    vec3 origin, direction;
    float t_min, t_enter, t_exit;
    camera_ray(pixel, origin, direction, t_min);

    Accumulation acc = accumulation_start();
    uint samples = 0u;
    // Projections: running max / min / length-weighted sum of the value.
    float projected = mode == MODE_MINIMUM ? 3.0e38 : (mode == MODE_MAXIMUM ? -3.0e38 : 0.0);
    float covered = 0.0;
    vec4 surface = vec4(0.0);
    bool hit = intersect_volume_box(origin, direction, t_min, t_enter, t_exit);
    if (hit && (clip_plane_count() > 0 || crop_on())) {
        clip_interval(origin, direction, t_enter, t_exit);
        hit = t_exit > t_enter;
    }
    if (hit) {
        float step = params.box_min.w;
        float jitter = jitter_on() ? jitter_offset(pixel, params.image.z) : 0.0;
        uint segments = uint(ceil((t_exit - t_enter) / step + jitter));
#ifdef PREINTEGRATED
        bool use_table = preintegration_on();
        float front_value = use_table ? sample_volume(origin + t_enter * direction) : 0.0;
#endif
        float previous_value = 0.0;
        float previous_t = t_enter;
#ifdef EMPTY_SPACE_SKIPPING
        ivec3 occupied_brick = ivec3(-1);
#endif
        // RAY_UNROLL segments per iteration of the outer loop (lavapipe's loop budget, above);
        // `continue` moves to segment i + 1 (or past a skipped brick), `ray_done` ends the ray.
        bool ray_done = false;
        uint i = 0u;
        while (i < segments && !ray_done)
        [[unroll]] for (uint unrolled = 0u; unrolled < RAY_UNROLL; ++unrolled, ++i) {
            if (i >= segments) break;
            float a, b;
            segment_bounds(i, segments, t_enter, t_exit, step, jitter, a, b);
            float len = b - a;
            // Zero-length segments are skipped: sigma may be 1e30 (opaque), and an empty
            // segment must not count as a sample.
            if (len <= 0.0) continue;
            float tm = 0.5 * (a + b);
#ifdef EMPTY_SPACE_SKIPPING
            // The occupancy is read once per brick entered, not per sample.
            if (skipping_on() && (mode == MODE_EMISSION_ABSORPTION || mode == MODE_ADDITIVE)) {
                ivec3 brick = brick_at(origin, direction, tm);
                if (brick != occupied_brick) {
                    if (texelFetch(occupancy_grid, brick, 0).r != 0u) {
                        occupied_brick = brick;
                    } else {
                        // Every segment whose midpoint lies in the brick adds exactly nothing.
                        // Resume one segment early (rounding), never before the next one.
                        float exit = brick_exit(origin, direction, brick);
                        float first_beyond = ceil((exit - t_enter) / step + jitter - 0.5);
                        uint next = uint(max(first_beyond - 1.0, float(i + 1u)));
#ifdef PREINTEGRATED
                        if (use_table && next < segments) {
                            float next_a, next_b;
                            segment_bounds(next, segments, t_enter, t_exit, step, jitter, next_a, next_b);
                            front_value = sample_volume(origin + next_a * direction);
                        }
#endif
                        i = next - 1u;
                        continue;
                    }
                }
            }
#endif
            vec3 p = origin + tm * direction;
            samples += 1u;
            if (mode == MODE_EMISSION_ABSORPTION) {
#ifdef PREINTEGRATED
                if (use_table) {
                    float back_value = sample_volume(origin + b * direction);
                    if (abs(len - step) <= 1.0e-4 * step) {
                        // A full step: the table holds its exact contribution for a scalar
                        // linear between front and back.
                        vec4 seg = preintegrated_classified(preintegrated_segment(front_value, back_value), p, direction);
                        accumulate_precomputed(acc, seg.rgb, seg.a);
                    } else {
                        // Partial first or last segment: the midpoint rule, exact on slabs.
                        vec4 tf = classified_sample(p, sample_volume(p), direction);
                        accumulate_segment(acc, tf.rgb, optical_depth(tf.a, len));
                    }
                    front_value = back_value;
                } else
#endif
                {
                    vec4 tf = classified_sample(p, sample_volume(p), direction);
                    accumulate_segment(acc, tf.rgb, optical_depth(tf.a, len));
                }
                if (early_termination_on() && acc.transmittance < params.box_max.w) {
                    ray_done = true;
                    break;
                }
            } else if (mode == MODE_ADDITIVE) {
                vec4 tf = classified_sample(p, sample_volume(p), direction);
                acc.color += tf.rgb * (tf.a * len);
            } else if (mode == MODE_ISOSURFACE) {
                float value = sample_volume(p);
                float iso = features.iso.x;
                if (i > 0u && (previous_value - iso) * (value - iso) <= 0.0 && previous_value != value) {
                    surface = isosurface_hit(origin, direction, previous_t, previous_value, tm);
                    ray_done = true;
                    break;
                }
                previous_value = value;
                previous_t = tm;
            } else {
                float value = sample_volume(p);
                if (mode == MODE_MAXIMUM) projected = max(projected, value);
                else if (mode == MODE_MINIMUM) projected = min(projected, value);
                else projected += value * len;
                covered += len;
            }
        }
    }

    vec4 result;
    if (mode == MODE_EMISSION_ABSORPTION) {
        result = composite_over_background(acc);
    } else if (mode == MODE_ADDITIVE) {
        result = vec4(acc.color + params.background.rgb, 1.0);
    } else if (mode == MODE_ISOSURFACE) {
        result = surface.a > 0.0 ? surface : vec4(params.background.rgb, 0.0);
    } else if (covered > 0.0) {
        // Projections: colour of the projected value; alpha holds the value itself.
        float value = mode == MODE_AVERAGE ? projected / covered : projected;
        result = vec4(sample_transfer_function(value).rgb, value);
    } else {
        result = vec4(params.background.rgb, 0.0);
    }
    imageStore(result_image, ivec2(pixel), result);
    sample_counts[pixel.y * params.image.x + pixel.x] = samples;
}
