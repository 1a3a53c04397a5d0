#version 460
// Image-order ray casting: one invocation per pixel marches its ray front to back.
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"

layout(local_size_x = WORKGROUP_SIZE_X, local_size_y = WORKGROUP_SIZE_Y) in;

layout(set = 0, binding = BINDING_RESULT, rgba32f) uniform writeonly image2D result_image;
layout(std430, set = 0, binding = BINDING_SAMPLE_COUNTS) writeonly buffer SampleCounts {
    uint sample_counts[];
};

void main() {
    uvec2 pixel = gl_GlobalInvocationID.xy;
    if (pixel.x >= params.image.x || pixel.y >= params.image.y) return;

    vec3 origin, direction;
    float t_min, t_enter, t_exit;
    camera_ray(pixel, origin, direction, t_min);

    Accumulation acc = accumulation_start();
    uint samples = 0u;
    if (intersect_volume_box(origin, direction, t_min, t_enter, t_exit)) {
        float step = params.box_min.w;
        float jitter = JITTER ? jitter_offset(pixel, params.image.z) : 0.0;
        // Segment boundaries t_enter + (i - jitter) * step, clamped to [t_enter, t_exit];
        // positions are computed from i, never by repeated addition. Each segment is sampled
        // at its midpoint (second order on smooth media).
        uint segments = uint(ceil((t_exit - t_enter) / step + jitter));
        for (uint i = 0u; i < segments; ++i) {
            float a = max(t_enter + (float(i) - jitter) * step, t_enter);
            float b = (i + 1u == segments) ? t_exit : min(t_enter + (float(i + 1u) - jitter) * step, t_exit);
            float len = b - a;
            // Zero-length segments are skipped: sigma may be 1e30 (opaque) and 0 * 1e30 is 0,
            // but an empty segment must not count as a sample.
            if (len <= 0.0) continue;
            vec3 p = origin + (0.5 * (a + b)) * direction;
            vec4 tf = sample_transfer_function(sample_volume(p));
            accumulate_segment(acc, tf.rgb, tf.a * len);
            samples += 1u;
            if (EARLY_TERMINATION && acc.transmittance < params.box_max.w) break;
        }
    }
    imageStore(result_image, ivec2(pixel), composite_over_background(acc));
    sample_counts[pixel.y * params.image.x + pixel.x] = samples;
}
