#version 460
// Builds the pre-integration table (Engel, Kraus, Ertl 2001) for one step length: entry
// (i, j) integrates the emission-absorption model over a step whose scalar runs linearly from
// value i (front) to value j (back), from the 1D transfer-function table read with exact f32
// linear interpolation. Output: rgb = emitted colour entering with T = 1, a = optical depth.
// Midpoint sub-steps with exponential opacity: exact for a constant medium, O(M^-2) otherwise.
#extension GL_GOOGLE_include_directive : require
#include "optics.glsl"

layout(local_size_x = 8, local_size_y = 8) in;

layout(set = 0, binding = 0, rgba32f) uniform readonly image1D transfer_function;
layout(set = 0, binding = 1, rgba32f) uniform writeonly image2D table;

// Mirrored by `PreintegrationPush` in src/render/preintegration.rs.
layout(push_constant) uniform Push {
    float step;          // world length of a full step
    float value_min;     // data value of table entry 0 ...
    float value_max;     // ... and of entry entries - 1
    float lut_min;       // data value of TF entry 0 ...
    float lut_scale;     // ... 1 / (TF range), 0 for a one-point TF
    uint entries;        // table entries per axis
    uint lut_entries;    // TF table entries
    uint substeps;       // M
} push;

vec4 tf_at(float value) {
    float f = clamp((value - push.lut_min) * push.lut_scale, 0.0, 1.0);
    float x = f * float(push.lut_entries - 1u);
    int i = min(int(x), int(push.lut_entries) - 2);
    float w = x - float(i);
    return mix(imageLoad(transfer_function, i), imageLoad(transfer_function, i + 1), w);
}

void main() {
    uvec2 entry = gl_GlobalInvocationID.xy;
    if (entry.x >= push.entries || entry.y >= push.entries) return;
    float range = push.value_max - push.value_min;
    float front = push.value_min + range * float(entry.x) / float(push.entries - 1u);
    float back = push.value_min + range * float(entry.y) / float(push.entries - 1u);
    float h = push.step / float(push.substeps);
    vec3 color = vec3(0.0);
    float tau = 0.0;
    float compensation = 0.0;
    float transmittance = 1.0;
    for (uint k = 0u; k < push.substeps; ++k) {
        float value = mix(front, back, (float(k) + 0.5) / float(push.substeps));
        vec4 tf = tf_at(value);
        float x = optical_depth(tf.a, h);
        float alpha = opacity_from_optical_depth(x);
        color += transmittance * alpha * tf.rgb;
        precise float y = x - compensation;
        precise float t = tau + y;
        compensation = (t - tau) - y;
        tau = t;
        transmittance = exp(-tau);
    }
    imageStore(table, ivec2(entry), vec4(color, tau));
}
