#version 460
// Image-order ray casting: one invocation per pixel marches its ray.
// vkdvr-variant: preintegrated PREINTEGRATED
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"
#include "features.glsl"

layout(local_size_x = WORKGROUP_SIZE_X, local_size_y = WORKGROUP_SIZE_Y) in;

layout(set = 0, binding = BINDING_RESULT, rgba32f) uniform writeonly image2D result_image;
layout(std430, set = 0, binding = BINDING_SAMPLE_COUNTS) writeonly buffer SampleCounts {
    uint sample_counts[];
};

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
        for (uint i = 0u; i < segments; ++i) {
            float a, b;
            segment_bounds(i, segments, t_enter, t_exit, step, jitter, a, b);
            float len = b - a;
            // Zero-length segments are skipped: sigma may be 1e30 (opaque), and an empty
            // segment must not count as a sample.
            if (len <= 0.0) continue;
            float tm = 0.5 * (a + b);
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
                        accumulate_segment(acc, tf.rgb, tf.a * len);
                    }
                    front_value = back_value;
                } else
#endif
                {
                    vec4 tf = classified_sample(p, sample_volume(p), direction);
                    accumulate_segment(acc, tf.rgb, tf.a * len);
                }
                if (early_termination_on() && acc.transmittance < params.box_max.w) break;
            } else if (mode == MODE_ADDITIVE) {
                vec4 tf = classified_sample(p, sample_volume(p), direction);
                acc.color += tf.rgb * (tf.a * len);
            } else if (mode == MODE_ISOSURFACE) {
                float value = sample_volume(p);
                float iso = features.iso.x;
                if (i > 0u && (previous_value - iso) * (value - iso) <= 0.0 && previous_value != value) {
                    surface = isosurface_hit(origin, direction, previous_t, previous_value, tm);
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
