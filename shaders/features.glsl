// Optional rendering features, each compiled in only when a scene's plan needs it
// (src/render/plan.rs). Their parameters live in one small uniform block, mirrored by
// `FeatureParams` in src/render/params.rs.
//
// Specialization constants remove a feature's code; the pre-integration table, which changes
// the shader's resource interface, is a build-time variant instead (PREINTEGRATED), because a
// descriptor referenced in SPIR-V stays statically used whatever the constants say.
//
// UBER = true is the "everything compiled in" pipeline of the plan benchmark: every feature's
// code is present and chosen at run time from `features.flags`, so the benchmark measures what
// specialization saves.

#ifndef VKDVR_FEATURES_GLSL
#define VKDVR_FEATURES_GLSL

#define BINDING_FEATURE_PARAMS 6
#define BINDING_PREINTEGRATION_TABLE 7
// 8: the slice path's accumulator depth (common.glsl).
#define BINDING_OCCUPANCY 9

#define SPEC_MODE 6
#define SPEC_SHADING 7
#define SPEC_GRADIENT_OPACITY 8
#define SPEC_CLIP_PLANE_COUNT 9
#define SPEC_CROP 10
#define SPEC_UBER 11

#define MODE_EMISSION_ABSORPTION 0
#define MODE_MAXIMUM 1
#define MODE_MINIMUM 2
#define MODE_AVERAGE 3
#define MODE_ADDITIVE 4
#define MODE_ISOSURFACE 5

// Bits of features.flags.x, read only by the UBER pipeline.
#define FLAG_SHADING 1u
#define FLAG_GRADIENT_OPACITY 2u
#define FLAG_CROP 4u
#define FLAG_PREINTEGRATED 8u
#define FLAG_EARLY_TERMINATION 16u
#define FLAG_JITTER 32u
#define FLAG_EMPTY_SPACE_SKIPPING 64u

#define MAX_CLIP_PLANES 6

layout(constant_id = SPEC_MODE) const int MODE = MODE_EMISSION_ABSORPTION;
layout(constant_id = SPEC_SHADING) const bool SHADING = false;
layout(constant_id = SPEC_GRADIENT_OPACITY) const bool GRADIENT_OPACITY = false;
layout(constant_id = SPEC_CLIP_PLANE_COUNT) const int CLIP_PLANE_COUNT = 0;
layout(constant_id = SPEC_CROP) const bool CROP = false;
layout(constant_id = SPEC_UBER) const bool UBER = false;

struct FeatureParams {
    vec4 clip_planes[MAX_CLIP_PLANES]; // xyz: normal, w: offset; kept where dot(n, p) <= w
    vec4 crop_min;                     // xyz
    vec4 crop_max;                     // xyz
    vec4 light;                        // xyz: direction towards the light; w: 1 = headlight
    vec4 shading;                      // ambient, diffuse, specular, shininess
    vec4 gradient;                     // xyz: central-difference step per axis; w: gradient-opacity reference
    vec4 iso;                          // x: iso value; y: pre-integration entries; z: table value min; w: 1 / range
    uvec4 flags;                       // UBER only: x: FLAG_*; y: clip-plane count; z: mode
    vec4 occupied_min;                 // skipping: the occupied bricks' world box (xyz)...
    vec4 occupied_max;                 // ...empty (min > max on some axis) when none is occupied
};

layout(std140, set = 0, binding = BINDING_FEATURE_PARAMS) uniform FeatureBlock {
    FeatureParams uniform_features;
};

// A private copy, as `params` (common.glsl): filled by read_uniforms() at the top of main.
FeatureParams features;

// Both uniform blocks into their private copies; every main calls it first.
void read_uniforms() {
    read_params();
    features = uniform_features;
}

// Feature switches: the specialization constant, or the run-time flag in the UBER pipeline.
bool shading_on() { return UBER ? (features.flags.x & FLAG_SHADING) != 0u : SHADING; }
bool gradient_opacity_on() { return UBER ? (features.flags.x & FLAG_GRADIENT_OPACITY) != 0u : GRADIENT_OPACITY; }
bool crop_on() { return UBER ? (features.flags.x & FLAG_CROP) != 0u : CROP; }
bool early_termination_on() { return UBER ? (features.flags.x & FLAG_EARLY_TERMINATION) != 0u : EARLY_TERMINATION; }
bool jitter_on() { return UBER ? (features.flags.x & FLAG_JITTER) != 0u : JITTER; }
int clip_plane_count() { return UBER ? int(features.flags.y) : CLIP_PLANE_COUNT; }

// Clips [t0, t1] to the kept half-spaces and the crop box. Convex pieces intersected with a
// convex box stay one interval, so a clipped slab keeps its closed form.
void clip_interval(vec3 origin, vec3 direction, inout float t0, inout float t1) {
    int planes = clip_plane_count();
    for (int i = 0; i < MAX_CLIP_PLANES; ++i) {
        if (i >= planes) break;
        vec3 n = features.clip_planes[i].xyz;
        float d = features.clip_planes[i].w;
        float nd = dot(n, direction);
        float no = dot(n, origin);
        if (abs(nd) < 1.0e-30) {
            if (no > d) { t1 = t0; }
            continue;
        }
        float t = (d - no) / nd;
        if (nd > 0.0) t1 = min(t1, t); else t0 = max(t0, t);
    }
    if (crop_on()) {
        for (int axis = 0; axis < 3; ++axis) {
            float o = origin[axis];
            float dd = direction[axis];
            float lo = features.crop_min[axis];
            float hi = features.crop_max[axis];
            if (abs(dd) < 1.0e-30) {
                if (o < lo || o > hi) t1 = t0;
                continue;
            }
            float a = (lo - o) / dd;
            float b = (hi - o) / dd;
            t0 = max(t0, min(a, b));
            t1 = min(t1, max(a, b));
        }
    }
}

// Central-difference gradient in data units per world unit (anisotropic spacing honoured:
// the step per axis is one voxel of that axis).
vec3 volume_gradient(vec3 p) {
    vec3 h = features.gradient.xyz;
    return vec3(sample_volume(p + vec3(h.x, 0.0, 0.0)) - sample_volume(p - vec3(h.x, 0.0, 0.0)),
                sample_volume(p + vec3(0.0, h.y, 0.0)) - sample_volume(p - vec3(0.0, h.y, 0.0)),
                sample_volume(p + vec3(0.0, 0.0, h.z)) - sample_volume(p - vec3(0.0, 0.0, h.z))) / (2.0 * h);
}

// Two-sided Blinn–Phong on the normalized gradient. A zero gradient has no normal: the colour
// is left unshaded rather than made NaN.
vec3 shade(vec3 color, vec3 gradient, vec3 view_direction) {
    float len = length(gradient);
    if (!(len > 1.0e-20)) return color;
    vec3 n = gradient / len;
    vec3 v = -view_direction;
    if (dot(n, v) < 0.0) n = -n;
    vec3 l = features.light.w > 0.5 ? v : normalize(features.light.xyz);
    vec3 h = normalize(l + v);
    float diffuse = max(dot(n, l), 0.0);
    float specular = diffuse > 0.0 ? pow(max(dot(n, h), 0.0), features.shading.w) : 0.0;
    return color * (features.shading.x + features.shading.y * diffuse) + vec3(features.shading.z * specular);
}

// sigma scaled by min(1, |gradient| / reference).
float gradient_opacity_factor(vec3 gradient) {
    return min(1.0, length(gradient) / features.gradient.w);
}

// The TF sample at p with the optional gradient-based modifications (both paths).
vec4 classified_sample(vec3 p, float value, vec3 direction) {
    vec4 tf = sample_transfer_function(value);
    if (shading_on() || gradient_opacity_on()) {
        vec3 g = volume_gradient(p);
        if (gradient_opacity_on()) tf.a *= gradient_opacity_factor(g);
        if (shading_on()) tf.rgb = shade(tf.rgb, g, direction);
    }
    return tf;
}

// The iso crossing between the samples at t_lo (value value_lo) and t_hi, refined by bisection
// and shaded with the gradient there: rgb colour, a = 1 (both paths).
vec4 isosurface_hit(vec3 origin, vec3 direction, float t_lo, float value_lo, float t_hi) {
    float iso = features.iso.x;
    float lo = t_lo, hi = t_hi;
    float lo_value = value_lo;
    for (int k = 0; k < 12; ++k) {
        float mid = 0.5 * (lo + hi);
        float mid_value = sample_volume(origin + mid * direction);
        if ((lo_value - iso) * (mid_value - iso) <= 0.0) {
            hi = mid;
        } else {
            lo = mid;
            lo_value = mid_value;
        }
    }
    vec3 hit_point = origin + (0.5 * (lo + hi)) * direction;
    vec3 color = sample_transfer_function(iso).rgb;
    return vec4(shade(color, volume_gradient(hit_point), direction), 1.0);
}

#ifdef PREINTEGRATED
// (front value, back value) -> rgb: colour emitted by one full segment entering with T = 1;
// a: the segment's optical depth. Built by preintegrate.comp for one segment length.
layout(set = 0, binding = BINDING_PREINTEGRATION_TABLE) uniform sampler2D preintegration_table;

vec4 preintegrated_segment(float front, float back) {
    float entries = features.iso.y;
    vec2 f = clamp((vec2(front, back) - features.iso.z) * features.iso.w, 0.0, 1.0);
    return textureLod(preintegration_table, (f * (entries - 1.0) + 0.5) / entries, 0.0);
}

bool preintegration_on() { return UBER ? (features.flags.x & FLAG_PREINTEGRATED) != 0u : true; }

// A table entry `seg` for the segment whose midpoint is p, with the optional gradient-based
// modifications.
vec4 preintegrated_classified(vec4 seg, vec3 p, vec3 direction) {
    if (gradient_opacity_on() || shading_on()) {
        vec3 g = volume_gradient(p);
        if (gradient_opacity_on()) {
            float k = gradient_opacity_factor(g);
            seg *= k;
        }
        // Lighting cannot be pre-integrated: shade the segment's colour with the gradient at
        // its midpoint.
        if (shading_on()) seg.rgb = shade(seg.rgb, g, direction);
    }
    return seg;
}
#endif

#endif

#ifndef VKDVR_FEATURES_ACCUMULATE
#define VKDVR_FEATURES_ACCUMULATE
// Adds a segment whose emitted colour (entering with T = 1) and optical depth are known, as
// from a pre-integration table.
void accumulate_precomputed(inout Accumulation acc, vec3 emitted, float x) {
    x = min(x, OPTICAL_DEPTH_MAX);
    add_color(acc, acc.transmittance * emitted);
    if (TRANSMITTANCE_UPDATE == TRANSMITTANCE_PRODUCT) {
        acc.transmittance *= exp(-x);
        return;
    }
    add_optical_depth(acc, x);
}
#ifdef EMPTY_SPACE_SKIPPING
// Empty-space skipping (raycast.comp and slice.glsl). Per brick of BRICK_SIZE^3 voxels
// (src/render/empty_space.rs): bit 7 set where the transfer function may absorb; for empty
// bricks, bits 0-6 hold the Chebyshev distance d >= 1, in bricks, to the nearest occupied one,
// so the cube of bricks within d - 1 is all empty.
layout(set = 0, binding = BINDING_OCCUPANCY) uniform usampler3D occupancy_grid;
layout(constant_id = SPEC_BRICK_SIZE) const int BRICK_SIZE = 8;

bool skipping_on() {
    bool modes = MODE == MODE_EMISSION_ABSORPTION || MODE == MODE_ADDITIVE;
    return UBER ? ((features.flags.x & FLAG_EMPTY_SPACE_SKIPPING) != 0u
                   && (features.flags.z == MODE_EMISSION_ABSORPTION || features.flags.z == MODE_ADDITIVE))
                : modes;
}

// The ray in voxel units, for the walk over the brick grid: voxel(t) = voxel_origin +
// t * voxel_direction. Axes the ray does not move along never bound a cube: a huge inverse of the
// right sign (the bound minus the origin is then >= 0 for points inside).
void voxel_ray(vec3 origin, vec3 direction, out vec3 voxel_origin, out vec3 voxel_direction,
               out vec3 inverse_voxel_direction) {
    vec3 voxels_per_world = vec3(params.volume_dims.xyz) * params.inv_extent.xyz;
    voxel_origin = (origin - params.box_min.xyz) * voxels_per_world;
    voxel_direction = direction * voxels_per_world;
    inverse_voxel_direction = 1.0 / mix(voxel_direction, vec3(1.0e-30), lessThan(abs(voxel_direction), vec3(1.0e-30)));
}

// The ray's parameter interval inside the box [lo, hi]; false when it misses it or the box is
// empty (lo > hi on some axis).
bool ray_box(vec3 origin, vec3 direction, vec3 lo, vec3 hi, out float t0, out float t1) {
    vec3 inverse = 1.0 / mix(direction, vec3(1.0e-30), lessThan(abs(direction), vec3(1.0e-30)));
    vec3 a = (lo - origin) * inverse;
    vec3 b = (hi - origin) * inverse;
    vec3 near = min(a, b);
    vec3 far = max(a, b);
    t0 = max(near.x, max(near.y, near.z));
    t1 = min(far.x, min(far.y, far.z));
    return all(lessThanEqual(lo, hi)) && t1 >= t0;
}

// One step over the distance map at the point `voxel` (voxel units) of the ray
// voxel(t) = voxel_origin + t * voxel_direction: whether the brick there is occupied, and
// where the ray enters and leaves the cube of empty bricks around it.
bool classify_bricks(vec3 voxel, vec3 voxel_origin, vec3 inverse_voxel_direction,
                     out float cube_entry, out float cube_exit) {
    ivec3 grid = textureSize(occupancy_grid, 0);
    ivec3 brick = clamp(ivec3(floor(voxel / float(BRICK_SIZE))), ivec3(0), grid - 1);
    uint code = texelFetch(occupancy_grid, brick, 0).r;
    int radius = int(code & 127u) - 1;
    vec3 lo = vec3((brick - radius) * BRICK_SIZE);
    vec3 hi = vec3((brick + radius + 1) * BRICK_SIZE);
    bvec3 forward = greaterThanEqual(inverse_voxel_direction, vec3(0.0));
    vec3 exits = (mix(lo, hi, forward) - voxel_origin) * inverse_voxel_direction;
    vec3 entries = (mix(hi, lo, forward) - voxel_origin) * inverse_voxel_direction;
    cube_exit = min(exits.x, min(exits.y, exits.z));
    cube_entry = max(entries.x, max(entries.y, entries.z));
    return code >= 128u;
}
#endif

#endif
