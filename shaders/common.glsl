// Shared by every compute shader and mirrored on the host by src/render/params.rs
// (`RenderParams`, binding and constant numbers). Change both together: the host side has
// compile-time size asserts.
//
// Optical model: emission–absorption with associated colour (Max 1995), front to back.
// A segment of length len with extinction sigma and colour c contributes T * alpha * c with
// alpha = 1 - exp(-sigma * len): exact for a piecewise-constant medium at any step, so no
// separate opacity correction is needed (it is built in: sigma is per world unit).

#ifndef VKDVR_COMMON_GLSL
#define VKDVR_COMMON_GLSL

// The `_storage16` and `_storage32f` builds read the neighbour-packed volume as a storage image.
#if defined(STORAGE_RGBA16) || defined(STORAGE_RGBA32F)
#define STORAGE_VOLUME 1
#endif

#define WORKGROUP_SIZE_X 8
#define WORKGROUP_SIZE_Y 8

// Descriptor set 0.
#define BINDING_VOLUME 0
#define BINDING_TRANSFER_FUNCTION 1
#define BINDING_RESULT 2
#define BINDING_PARAMS 3
#define BINDING_SAMPLE_COUNTS 4
#define BINDING_ACCUMULATOR 5
// 6 and 7: features.glsl.
#define BINDING_ACCUMULATOR_DEPTH 8
// 9: features.glsl.
#define BINDING_PAGE_TABLE 10
#define BINDING_RAY_STATE 11
#define BINDING_SLAB_RANGES 12

// Flags of a streamed frame's chunk (src/render/raycast.rs: chunk_flags; see plane_crossing).
#define CHUNK_LOW_OPEN 1u   // the low plane is the volume's end: no segment lies before it
#define CHUNK_HIGH_OPEN 2u  // the high plane is the volume's other end
#define CHUNK_FIRST 4u      // the frame's first dispatch: every ray starts here
#define CHUNK_LAST 8u       // the frame's last dispatch: every ray that is not done ends here
#define CHUNK_SLABS 16u     // slice.glsl: the dispatch is a chunk (view-aligned slabs streamed)

// Specialization constant ids (src/render/params.rs: `SpecId`).
#define SPEC_PERSPECTIVE 0
#define SPEC_MANUAL_TRILINEAR 1
#define SPEC_MANUAL_TF_FILTER 2
#define SPEC_EARLY_TERMINATION 3
#define SPEC_JITTER 4
#define SPEC_TRANSMITTANCE_UPDATE 5
// 6 to 11: features.glsl.
#define SPEC_BACK_TO_FRONT 12
#define SPEC_RAY_UNROLL 13
#define SPEC_BRICK_SIZE 14
#define SPEC_PACKED_VOLUME 15
#define SPEC_BOUNDED_DEPTH 16
#define SPEC_VOLUME_BRICK 17

// How transmittance is updated per segment (src/render/params.rs: TransmittanceUpdate).
#define TRANSMITTANCE_COMPENSATED 0
#define TRANSMITTANCE_PRODUCT 1

layout(constant_id = SPEC_PERSPECTIVE) const bool PERSPECTIVE = true;
layout(constant_id = SPEC_MANUAL_TRILINEAR) const bool MANUAL_TRILINEAR = false;
layout(constant_id = SPEC_PACKED_VOLUME) const bool PACKED_VOLUME = false;
layout(constant_id = SPEC_MANUAL_TF_FILTER) const bool MANUAL_TF_FILTER = false;
layout(constant_id = SPEC_EARLY_TERMINATION) const bool EARLY_TERMINATION = true;
layout(constant_id = SPEC_JITTER) const bool JITTER = false;
layout(constant_id = SPEC_TRANSMITTANCE_UPDATE) const int TRANSMITTANCE_UPDATE = TRANSMITTANCE_COMPENSATED;

// std140; every member is a 16-byte vector so the layout is the same as #[repr(C)].
struct RenderParams {
    vec4 eye;          // xyz: eye (orthographic: centre of the ray plane); w: near distance
    vec4 forward;      // xyz: unit view direction
    vec4 right;        // xyz: right * half image width (at unit distance for perspective)
    vec4 up;           // xyz: up * half image height
    vec4 box_min;      // xyz: world box min; w: world step
    vec4 box_max;      // xyz: world box max; w: early-termination threshold on T
    vec4 inv_extent;   // xyz: 1 / (box_max - box_min)
    vec4 background;   // rgb: background colour
    vec4 value_map;    // data = texel * x + y; LUT coordinate = (data - z) * w
    uvec4 image;       // x: width, y: height, z: jitter seed, w: LUT entries
    ivec4 volume_dims; // xyz: voxels per axis
    uvec4 pixel_rect;  // the ray caster's dispatched pixels: xy the first, zw one past the last
};

layout(std140, set = 0, binding = BINDING_PARAMS) uniform ParamsBlock {
    RenderParams uniform_params;
};

// The shaders read a private copy of the block, filled once by read_params() at the top of main.
// llvmpipe does not treat a uniform's fields as the same in every lane: each read inside a loop
// was a gather, lane by lane with a bounds check (16 of them per ray-cast sample, ~40 % of the
// loop's instructions). Read once, the fields stay in registers (docs/performance.md).
RenderParams params;

void read_params() {
    params = uniform_params;
}

#ifdef STORAGE_VOLUME
// The neighbour-packed copy of a 16-bit or f32 volume (PACKED_VOLUME plans only), read with
// imageLoad (render/resources.rs: packed_volume_storage). llvmpipe inlines a texel fetch only
// from RGBA8 formats and calls a sampling function for the others; a storage image load is
// always inlined.
#ifdef STORAGE_RGBA16
layout(set = 0, binding = BINDING_VOLUME, rgba16) uniform readonly image3D packed_volume;
#else
layout(set = 0, binding = BINDING_VOLUME, rgba32f) uniform readonly image3D packed_volume;
#endif
#else
layout(set = 0, binding = BINDING_VOLUME) uniform sampler3D volume_texture;
#endif
// The transfer function's table (RGBA32F: colour, extinction; render/resources.rs: upload_table),
// one image read two ways. The ray caster loads it as a storage image, two imageLoads and an f32
// lerp, where llvmpipe would call a sampling function per linear fetch (a call per sample,
// spilling the loop's registers): about 3 % faster in-process (medians 0.93-1.01 on nine
// scenes). The weights are f32 either way here (llvmpipe filters this format in f32; a device
// may use subTexelPrecisionBits-bit weights: tests/raycast.rs ray_caster_lerps_the_table_in_f32).
// The slices (TRANSFER_FUNCTION_SAMPLED) keep the sampler: the same loads measured 1.06-1.22
// there, where they double the slab loop's register spills (docs/performance.md, technique 10).
// On a GPU either is a cached read beside the volume's fetches.
#ifdef TRANSFER_FUNCTION_SAMPLED
layout(set = 0, binding = BINDING_TRANSFER_FUNCTION) uniform sampler1D transfer_function;
#else
layout(set = 0, binding = BINDING_TRANSFER_FUNCTION, rgba32f) uniform readonly image1D transfer_function;
#endif

#ifdef BRICKED_VOLUME
// A bricked volume (src/render/bricks.rs): volume_texture is the atlas, and the page table holds
// per brick of VOLUME_BRICK^3 voxels the offset from its voxels to their atlas texels. Each slot
// has a one-voxel apron on the high side, so a sample's eight voxels are all in the slot of the
// brick that owns the first.
// A storage image: llvmpipe calls a sampling function for every texel fetch from a format that
// is not RGBA8, and this one is read on every sample; an image load is inlined.
layout(set = 0, binding = BINDING_PAGE_TABLE, rgba32i) uniform readonly iimage3D page_table;
layout(constant_id = SPEC_VOLUME_BRICK) const int VOLUME_BRICK = 64;

// The brick of a voxel, voxel / VOLUME_BRICK: in f32, since SIMD units have no integer division
// (llvmpipe divides lane by lane). (v + 0.5) / B is at least 0.5 / B from an integer and its f32
// error is below v * 2^-23 / B, so the floor is exact for v < 2^22.
ivec3 brick_of(ivec3 voxel) {
    return ivec3((vec3(voxel) + 0.5) * (1.0 / float(VOLUME_BRICK)));
}

// A streamed volume's page table holds one version per residency of the frame, stacked along z
// (src/render/stream.rs); slice.glsl and raycast.comp set the first layer of their dispatch's
// version.
int page_table_layer = 0;

ivec3 atlas_offset(ivec3 voxel) {
    return imageLoad(page_table, brick_of(voxel) + ivec3(0, 0, page_table_layer)).xyz;
}

// A streamed frame is cut into chunks of brick layers along one axis, one dispatch each
// (src/render/stream.rs); a dispatch takes the segments whose midpoints lie between its chunk's
// two planes (CHUNK_* flags: above).
// The ray parameter where it crosses the plane `plane` along the chunk axis: -huge / +huge for
// an open end before / after every segment, and for a ray parallel to the planes by its side.
float plane_crossing(float plane, bool open_end, bool low_plane, float o, float d, bool forward) {
    if (open_end) return (low_plane == forward) ? -3.0e38 : 3.0e38;
    if (abs(d) < 1.0e-30) return (o < plane) ? 3.0e38 : -3.0e38;
    return (plane - o) / d;
}

// Where the ray crosses a chunk's planes (`planes`; `chunk`: its axis and flags), in ray order:
// a segment is the chunk's when t_near <= its midpoint < t_far. Two chunks that share a plane
// compute the same f32 crossing, so every segment is in exactly one.
void chunk_crossings(vec2 planes, uvec2 chunk, vec3 origin, vec3 direction, out float t_near, out float t_far) {
    uint axis = chunk.x;
    float o = origin[axis];
    float d = direction[axis];
    bool forward = d >= 0.0 || abs(d) < 1.0e-30;
    float t_low = plane_crossing(planes.x, (chunk.y & CHUNK_LOW_OPEN) != 0u, true, o, d, forward);
    float t_high = plane_crossing(planes.y, (chunk.y & CHUNK_HIGH_OPEN) != 0u, false, o, d, forward);
    t_near = min(t_low, t_high);
    t_far = max(t_low, t_high);
}
#endif

// The midpoint of a segment [a, b], the same wherever it is computed (`precise`: a streamed
// chunk assigns segments by it, so every dispatch must round it alike).
float segment_midpoint(float a, float b) {
    precise float m = 0.5 * (a + b);
    return m;
}

// ---- Rays -------------------------------------------------------------------------------

// The tile row that workgroup row r of `rows` covers: a permutation of [0, rows) that sends the
// first half of the workgroup rows to the even tile rows and the second half to the odd ones,
// each half permuted the same way in turn (bit reversal, for any number of rows). Why: lavapipe
// (Mesa's lp_cs_tpool) hands each of its N threads one contiguous range of a dispatch's
// workgroups, in order, with no stealing, so in the identity order one thread rendered the top
// of the image and the other the bottom, and the dispatch took as long as the heavier half: on
// the peer views two threads ran 1.61-1.98x as fast as one, 1.88-2.02x now
// (docs/performance.md, technique 7). Interleaved, every contiguous range of 1/2, 1/4, 1/8... of the workgroups covers
// the whole image evenly. A pure permutation of whole tiles: every pixel is computed as before,
// so images do not change. A GPU schedules workgroups dynamically, and a tile row is still
// contiguous. Unrolled: no loop (lavapipe counts loop iterations against a budget); 13 levels
// cover 8192 rows of tiles, beyond any device's largest image.
#define SPREAD_LEVEL(level) \
    { \
        uint half_rows = (rows + 1u) >> 1u; \
        bool second = r >= half_rows; \
        row |= (second ? 1u : 0u) << (level); \
        r = second ? r - half_rows : r; \
        rows = second ? rows - half_rows : half_rows; \
    }
uint spread_tile_row(uint r, uint rows) {
    uint row = 0u;
    SPREAD_LEVEL(0u) SPREAD_LEVEL(1u) SPREAD_LEVEL(2u) SPREAD_LEVEL(3u) SPREAD_LEVEL(4u) SPREAD_LEVEL(5u)
    SPREAD_LEVEL(6u) SPREAD_LEVEL(7u) SPREAD_LEVEL(8u) SPREAD_LEVEL(9u) SPREAD_LEVEL(10u) SPREAD_LEVEL(11u)
    SPREAD_LEVEL(12u)
    return row;
}
#undef SPREAD_LEVEL

// The pixel of an invocation, relative to the dispatch's first. Both paths run 1D workgroups of
// 64 invocations, dispatched as a grid of 8x8 tiles; the invocations cover their tile in Morton
// order, so any 8 consecutive ones (a SIMD group on lavapipe) form a 4x2 block and any 32 (a
// warp) an 8x4 block: neighbouring rays, similar lengths, empty space and termination. The
// grid's rows are spread over the image's tile rows (spread_tile_row).
uvec2 tile_pixel() {
    uint i = gl_LocalInvocationIndex;
    uvec2 local = uvec2((i & 1u) | ((i >> 1u) & 2u) | ((i >> 2u) & 4u),
                        ((i >> 1u) & 1u) | ((i >> 2u) & 2u) | ((i >> 3u) & 4u));
    uvec2 tile = uvec2(gl_WorkGroupID.x, spread_tile_row(gl_WorkGroupID.y, gl_NumWorkGroups.y));
    return tile * uvec2(WORKGROUP_SIZE_X, WORKGROUP_SIZE_Y) + local;
}

// The ray through the centre of pixel `pixel`; the same formulas as Camera::ray on the host.
void camera_ray(uvec2 pixel, out vec3 origin, out vec3 direction, out float t_min) {
    vec2 ndc = vec2(2.0 * (float(pixel.x) + 0.5) / float(params.image.x) - 1.0,
                    1.0 - 2.0 * (float(pixel.y) + 0.5) / float(params.image.y));
    if (PERSPECTIVE) {
        vec3 d = params.forward.xyz + params.right.xyz * ndc.x + params.up.xyz * ndc.y;
        float len = length(d);
        origin = params.eye.xyz;
        direction = d / len;
        t_min = params.eye.w * len;
    } else {
        origin = params.eye.xyz + params.right.xyz * ndc.x + params.up.xyz * ndc.y;
        direction = params.forward.xyz;
        t_min = params.eye.w;
    }
    // Re-base the ray at its closest approach to the volume's centre, the world origin: ray
    // parameters then have the size of the box however far the eye is. Measured from a distant
    // eye they carried its distance, and the f32 length inside the box lost ulp(distance), 1e-3
    // at 1e4 (stability report). The near plane moves with the origin.
    float t_centre = -dot(origin, direction);
    origin += t_centre * direction;
    t_min -= t_centre;
}

// Slab test without infinities: a ray parallel to a slab is inside it for every t or none.
bool intersect_volume_box(vec3 origin, vec3 direction, float t_min, out float t_enter, out float t_exit) {
    t_enter = t_min;
    t_exit = 3.0e38;
    for (int axis = 0; axis < 3; ++axis) {
        float o = origin[axis];
        float d = direction[axis];
        float lo = params.box_min[axis];
        float hi = params.box_max[axis];
        if (abs(d) < 1.0e-30) {
            if (o < lo || o > hi) return false;
            continue;
        }
        float a = (lo - o) / d;
        float b = (hi - o) / d;
        t_enter = max(t_enter, min(a, b));
        t_exit = min(t_exit, max(a, b));
    }
    return t_exit > t_enter;
}

// ---- Sampling ---------------------------------------------------------------------------

// Normalized texture coordinate of a world point (texel-centre convention, see volume.rs).
vec3 volume_coordinate(vec3 p) {
    return (p - params.box_min.xyz) * params.inv_extent.xyz;
}

// Trilinear reconstruction in data units: the sampler's linear filter, or f32 weights (exact to
// f32; the filter's weights have only subTexelPrecisionBits) over eight fetches or, from the
// neighbour-packed copy (render/resources.rs: texel (x, y, z) holds voxels x..x+1, y..y+1 of
// slice z), two. On lavapipe the sampler's filter loads its eight texels one lane at a time;
// the two packed fetches load four at once, so they beat the filter (docs/performance.md).
float sample_volume(vec3 p) {
    vec3 u = volume_coordinate(p);
    float texel;
    if (PACKED_VOLUME) {
        // Clamping the coordinate to the outermost centres is CLAMP_TO_EDGE; the copy's last
        // row and column repeat the edge, so f + 1 never leaves the volume.
        ivec3 dims = params.volume_dims.xyz;
        vec3 g = clamp(u * vec3(dims) - 0.5, vec3(0.0), vec3(dims - 1));
        vec3 f = floor(g);
        vec3 w = g - f;
        ivec3 i0 = ivec3(f);
        ivec3 i1 = ivec3(i0.xy, min(i0.z + 1, dims.z - 1));
#ifdef BRICKED_VOLUME
        // The same voxels, from the atlas slot of i0's brick.
        ivec3 offset = atlas_offset(i0);
        i0 += offset;
        i1 += offset;
#endif
#ifdef STORAGE_VOLUME
        vec4 front = imageLoad(packed_volume, i0);
        vec4 back = imageLoad(packed_volume, i1);
#else
        vec4 front = texelFetch(volume_texture, i0, 0);
        vec4 back = texelFetch(volume_texture, i1, 0);
#endif
        vec4 c = mix(front, back, w.z);       // (x0 y0, x1 y0, x0 y1, x1 y1) at z
        vec2 row = mix(c.xz, c.yw, w.x);      // (y0, y1) at x
        texel = mix(row.x, row.y, w.y);
    }
#ifdef STORAGE_VOLUME
    else {
        // Storage builds are made only for packed plans (render/plan.rs: storage_volume).
        texel = 0.0;
    }
#else
    else if (MANUAL_TRILINEAR) {
        ivec3 dims = params.volume_dims.xyz;
        vec3 g = u * vec3(dims) - 0.5;
        vec3 f = floor(g);
        vec3 w = g - f;
        ivec3 i0 = clamp(ivec3(f), ivec3(0), dims - 1);
        ivec3 i1 = clamp(ivec3(f) + 1, ivec3(0), dims - 1);
#ifdef BRICKED_VOLUME
        ivec3 offset = atlas_offset(i0);
        i0 += offset;
        i1 += offset;
#endif
        float c000 = texelFetch(volume_texture, ivec3(i0.x, i0.y, i0.z), 0).r;
        float c100 = texelFetch(volume_texture, ivec3(i1.x, i0.y, i0.z), 0).r;
        float c010 = texelFetch(volume_texture, ivec3(i0.x, i1.y, i0.z), 0).r;
        float c110 = texelFetch(volume_texture, ivec3(i1.x, i1.y, i0.z), 0).r;
        float c001 = texelFetch(volume_texture, ivec3(i0.x, i0.y, i1.z), 0).r;
        float c101 = texelFetch(volume_texture, ivec3(i1.x, i0.y, i1.z), 0).r;
        float c011 = texelFetch(volume_texture, ivec3(i0.x, i1.y, i1.z), 0).r;
        float c111 = texelFetch(volume_texture, ivec3(i1.x, i1.y, i1.z), 0).r;
        float c00 = mix(c000, c100, w.x);
        float c10 = mix(c010, c110, w.x);
        float c01 = mix(c001, c101, w.x);
        float c11 = mix(c011, c111, w.x);
        texel = mix(mix(c00, c10, w.y), mix(c01, c11, w.y), w.z);
    } else {
#ifdef BRICKED_VOLUME
        // Bricked plans always weight in f32 (render/plan.rs): the filter would blend slots.
        texel = 0.0;
#else
        texel = textureLod(volume_texture, u, 0.0).r;
#endif
    }
#endif
    return texel * params.value_map.x + params.value_map.y;
}

// Transfer function at a data value: rgb colour, a = extinction per world unit. Entry 0 is the
// first control point and entry N-1 the last; clamped outside.
vec4 sample_transfer_function(float value) {
    float f = clamp((value - params.value_map.z) * params.value_map.w, 0.0, 1.0);
    uint entries = params.image.w;
#ifdef TRANSFER_FUNCTION_SAMPLED
    if (!MANUAL_TF_FILTER) {
        return textureLod(transfer_function, (f * float(entries - 1u) + 0.5) / float(entries), 0.0);
    }
#endif
    float x = f * float(entries - 1u);
    int i = min(int(x), int(entries) - 2);
    float w = x - float(i);
#ifdef TRANSFER_FUNCTION_SAMPLED
    return mix(texelFetch(transfer_function, i, 0), texelFetch(transfer_function, i + 1, 0), w);
#else
    return mix(imageLoad(transfer_function, i), imageLoad(transfer_function, i + 1), w);
#endif
}

// ---- Optical model ----------------------------------------------------------------------

#include "optics.glsl"

// True when no segment's sigma * len can overflow f32 (sigma <= SIGMA_MAX, and the plan bounds
// len: the ray caster's step, the slabs' segments by the volume's diagonal; SIGMA_MAX times
// that bound below 1e37, src/render/plan.rs: bounded_optical_depth). The product is then capped
// directly, without the division optical_depth needs to stay finite for any length (~5 % of a
// sample on lavapipe).
layout(constant_id = SPEC_BOUNDED_DEPTH) const bool BOUNDED_DEPTH = false;

// sigma * len capped at OPTICAL_DEPTH_MAX, as optical_depth.
float segment_optical_depth(float sigma, float len) {
    return BOUNDED_DEPTH ? min(sigma * len, OPTICAL_DEPTH_MAX) : optical_depth(sigma, len);
}

// Front-to-back accumulation state. Transmittance is exp(-tau) with tau summed by Kahan
// compensation, not the product of (1 - alpha) factors: with many small steps the product
// forms 1 - alpha next to 1 where f32 spacing is 6e-8 (NUMERICS.md: 1.4e-2 relative error at
// 1e6 steps), while the compensated sum keeps about 7 digits.
//
// The colour is a compensated sum too: with 1e6 segments each term is ~1e-6 of the sum, and
// plain f32 addition lost 3.6e-4 of a pixel (stability report, N = 1e6 slab).
struct Accumulation {
    vec3 color;
    float transmittance;
    float tau;
    float tau_compensation;
    vec3 color_compensation;
};

Accumulation accumulation_start() {
    return Accumulation(vec3(0.0), 1.0, 0.0, 0.0, vec3(0.0));
}

// color += term, with Kahan compensation.
void add_color(inout Accumulation acc, vec3 term) {
    precise vec3 y = term - acc.color_compensation;
    precise vec3 t = acc.color + y;
    acc.color_compensation = (t - acc.color) - y;
    acc.color = t;
}

// tau += x with Kahan compensation, then T = exp(-tau).
void add_optical_depth(inout Accumulation acc, float x) {
    precise float y = x - acc.tau_compensation;
    precise float t = acc.tau + y;
    acc.tau_compensation = (t - acc.tau) - y;
    acc.tau = t;
    acc.transmittance = exp(-acc.tau);
}

// Adds a segment of optical depth x = sigma * len (see optical_depth) and colour c.
void accumulate_segment(inout Accumulation acc, vec3 c, float x) {
    x = min(x, OPTICAL_DEPTH_MAX);
    float alpha = opacity_from_optical_depth(x);
    add_color(acc, acc.transmittance * alpha * c);
    if (TRANSMITTANCE_UPDATE == TRANSMITTANCE_PRODUCT) {
        // The textbook update, kept only as the demonstrated bad case (stability report).
        acc.transmittance *= 1.0 - alpha;
        return;
    }
    add_optical_depth(acc, x);
}

// Back to front: the segment lies in front of everything accumulated so far, so
// color <- alpha c + (1 - alpha) color (the over operator with the new segment on top), and
// transmittance is that of the part behind. Written as color + alpha (c - color) so that
// 1 - alpha is never formed next to 1 (the cancellation the front-to-back state avoids with tau).
void accumulate_segment_behind(inout Accumulation acc, vec3 c, float x) {
    x = min(x, OPTICAL_DEPTH_MAX);
    float alpha = opacity_from_optical_depth(x);
    acc.color += alpha * (c - acc.color);
    add_optical_depth(acc, x);
}

vec4 composite_over_background(Accumulation acc) {
    return vec4((acc.color - acc.color_compensation) + acc.transmittance * params.background.rgb,
                1.0 - acc.transmittance);
}

// ---- Jitter -----------------------------------------------------------------------------

// PCG hash (Jarzynski & Olano, JCGT 2020); the host has the same (settings.rs: pcg_hash).
uint pcg_hash(uint v) {
    uint state = v * 747796405u + 2891336453u;
    uint word = ((state >> ((state >> 28u) + 4u)) ^ state) * 277803737u;
    return (word >> 22u) ^ word;
}

// Random start offset in [0, 1) for a pixel: 24 bits, exact in f32.
float jitter_offset(uvec2 pixel, uint seed) {
    uint h = pcg_hash(pixel.x + pcg_hash(pixel.y + pcg_hash(seed)));
    return float(h >> 8u) * (1.0 / 16777216.0);
}

#endif
