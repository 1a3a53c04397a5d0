//! Scalar volumes on a regular grid, and the reconstruction both GPU paths and the reference use.
//!
//! # Coordinate conventions
//!
//! A volume of `dims` voxels with `spacing` world units per voxel occupies the world box
//! `[-E/2, E/2]` with `E = dims * spacing`, centred on the origin. Voxel `(i, j, k)` is a sample
//! at its *centre*, world position `((i, j, k) + 0.5) * spacing - E/2`. This is Vulkan's
//! texel-centre convention: the normalized texture coordinate of world point `p` is
//! `u = p / E + 0.5`, and unnormalized coordinate `u * dims - 0.5` lands on voxel centres at
//! integers. Outside the outermost centres the value is clamped (`CLAMP_TO_EDGE`), so the half
//! voxel next to each face is constant along the face normal.

use std::borrow::Cow;
use std::sync::Arc;

use glam::{DAffine3, DVec3};

use crate::error::{Error, Result};
use crate::scene::loaders::VoxelFile;
use crate::scene::placement::Placement;

/// Largest voxel count along one axis a [`Volume`] accepts before any device is asked.
/// Devices refuse far smaller sizes (`maxImageDimension3D`); this only keeps absurd headers
/// from reaching an allocation.
pub const MAX_DIMENSION: u32 = 1 << 16;

/// Largest total voxel count accepted (4 Gi voxels).
pub const MAX_VOXELS: u64 = 1 << 32;

/// The scalar type of the stored voxels.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum VoxelType {
    /// Unsigned 8-bit, stored on the GPU as `R8_UNORM` (exact).
    U8,
    /// Unsigned 16-bit, stored as `R16_UNORM` (exact).
    U16,
    /// Signed 16-bit (CT Hounsfield units), stored offset-binary as `R16_UNORM` (exact).
    I16,
    /// 32-bit float, stored as `R32_SFLOAT` (exact).
    F32,
}

impl VoxelType {
    /// Bytes per voxel.
    pub fn size_bytes(self) -> usize {
        match self {
            VoxelType::U8 => 1,
            VoxelType::U16 | VoxelType::I16 => 2,
            VoxelType::F32 => 4,
        }
    }

    /// Lower-case name, as used in scene files.
    pub fn name(self) -> &'static str {
        match self {
            VoxelType::U8 => "u8",
            VoxelType::U16 => "u16",
            VoxelType::I16 => "i16",
            VoxelType::F32 => "f32",
        }
    }
}

/// Voxel storage, x fastest, then y, then z.
#[derive(Debug, Clone, PartialEq)]
pub enum VoxelData {
    /// Unsigned 8-bit voxels.
    U8(Vec<u8>),
    /// Unsigned 16-bit voxels.
    U16(Vec<u16>),
    /// Signed 16-bit voxels.
    I16(Vec<i16>),
    /// 32-bit float voxels (always finite: see [`Volume::new`]).
    F32(Vec<f32>),
}

impl VoxelData {
    /// Reverses the voxels of a `dims` grid along `axis` (x fastest).
    fn reverse_along(&mut self, dims: [u32; 3], axis: usize) {
        fn reverse<T: Copy>(v: &mut [T], dims: [u32; 3], axis: usize) {
            let (nx, ny, nz) = (dims[0] as usize, dims[1] as usize, dims[2] as usize);
            match axis {
                0 => v.chunks_exact_mut(nx).for_each(|row| row.reverse()),
                1 => {
                    for slice in v.chunks_exact_mut(nx * ny) {
                        for y in 0..ny / 2 {
                            let (low, high) = slice.split_at_mut((ny - 1 - y) * nx);
                            low[y * nx..(y + 1) * nx].swap_with_slice(&mut high[..nx]);
                        }
                    }
                }
                _ => {
                    for z in 0..nz / 2 {
                        let plane = nx * ny;
                        let (low, high) = v.split_at_mut((nz - 1 - z) * plane);
                        low[z * plane..(z + 1) * plane].swap_with_slice(&mut high[..plane]);
                    }
                }
            }
        }
        match self {
            VoxelData::U8(v) => reverse(v, dims, axis),
            VoxelData::U16(v) => reverse(v, dims, axis),
            VoxelData::I16(v) => reverse(v, dims, axis),
            VoxelData::F32(v) => reverse(v, dims, axis),
        }
    }

    /// The voxel type.
    pub fn voxel_type(&self) -> VoxelType {
        match self {
            VoxelData::U8(_) => VoxelType::U8,
            VoxelData::U16(_) => VoxelType::U16,
            VoxelData::I16(_) => VoxelType::I16,
            VoxelData::F32(_) => VoxelType::F32,
        }
    }

    /// Number of voxels.
    pub fn len(&self) -> usize {
        match self {
            VoxelData::U8(v) => v.len(),
            VoxelData::U16(v) => v.len(),
            VoxelData::I16(v) => v.len(),
            VoxelData::F32(v) => v.len(),
        }
    }

    /// True when there are no voxels.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Voxel `index` in the data's own units.
    #[inline]
    pub fn get(&self, index: usize) -> f64 {
        match self {
            VoxelData::U8(v) => v[index] as f64,
            VoxelData::U16(v) => v[index] as f64,
            VoxelData::I16(v) => v[index] as f64,
            VoxelData::F32(v) => v[index] as f64,
        }
    }
}

/// How the GPU's normalized texel value maps back to data units:
/// `data = texel * scale + offset`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TexelMapping {
    /// Multiplier applied to the sampled texel.
    pub scale: f64,
    /// Added after scaling.
    pub offset: f64,
}

impl VoxelType {
    /// The mapping from the sampled texel (UNORM in [0, 1], or the float itself) to data units.
    pub fn texel_mapping(self) -> TexelMapping {
        match self {
            VoxelType::U8 => TexelMapping { scale: 255.0, offset: 0.0 },
            VoxelType::U16 => TexelMapping { scale: 65535.0, offset: 0.0 },
            // Offset binary: stored = value + 32768, so value = texel * 65535 - 32768.
            VoxelType::I16 => TexelMapping { scale: 65535.0, offset: -32768.0 },
            VoxelType::F32 => TexelMapping { scale: 1.0, offset: 0.0 },
        }
    }
}

/// Where a volume's voxels are: in memory (shared, so clones are cheap), or in their file.
#[derive(Debug, Clone)]
enum Storage {
    Memory(Arc<VoxelData>),
    File(VoxelFile),
}

/// A scalar volume: dimensions, spacing, voxels and their value range.
#[derive(Debug, Clone)]
pub struct Volume {
    dims: [u32; 3],
    spacing: [f64; 3],
    data: Storage,
    voxel_type: VoxelType,
    range: (f64, f64),
    name: String,
    placement: Placement,
}

impl Volume {
    /// Builds a volume, checking dimensions, spacing and voxel count.
    ///
    /// Policy for non-finite data: a float volume containing NaN or ±Inf is refused, with the
    /// count and the first position of the bad voxels, because neither GPU path nor the
    /// reference can give a meaningful pixel for them.
    pub fn new(name: impl Into<String>, dims: [u32; 3], spacing: [f64; 3], data: VoxelData) -> Result<Self> {
        let name = name.into();
        check_shape(dims, spacing)?;
        let expected = dims.iter().map(|&d| d as u64).product::<u64>();
        if data.len() as u64 != expected {
            return Err(Error::InvalidVolume(format!(
                "{}x{}x{} needs {expected} voxels but {} were given",
                dims[0],
                dims[1],
                dims[2],
                data.len()
            )));
        }
        check_finite(&data, dims, 0)?;
        let range = value_range(&data);
        let voxel_type = data.voxel_type();
        Ok(Self {
            dims,
            spacing,
            data: Storage::Memory(Arc::new(data)),
            voxel_type,
            range,
            name,
            placement: Placement::default(),
        })
    }

    /// A volume whose voxels stay in `file` and are read when needed (out of core). The file is
    /// read through once here, plane run by plane run, for the value range and the finiteness
    /// check of [`Volume::new`].
    pub fn from_file(name: impl Into<String>, dims: [u32; 3], spacing: [f64; 3], file: VoxelFile) -> Result<Self> {
        let name = name.into();
        check_shape(dims, spacing)?;
        let mut range = (f64::INFINITY, f64::NEG_INFINITY);
        file.scan_planes(|z, planes| {
            check_finite(planes, dims, z)?;
            let (lo, hi) = value_range(planes);
            range = (range.0.min(lo), range.1.max(hi));
            Ok(())
        })?;
        let voxel_type = file.scalar_type().stored_type();
        Ok(Self { dims, spacing, data: Storage::File(file), voxel_type, range, name, placement: Placement::default() })
    }

    /// The same volume placed in a file's world (see [`crate::scene::placement`]). The axes
    /// must be orthonormal (within 1e-9) and the origin finite.
    pub fn with_placement(mut self, placement: Placement) -> Result<Self> {
        let a = placement.axes;
        let gram = a.transpose() * a;
        let off = (0..3).flat_map(|i| (0..3).map(move |j| (i, j))).map(|(i, j)| {
            let expected = if i == j { 1.0 } else { 0.0 };
            (gram.col(i)[j] - expected).abs()
        });
        if !a.is_finite() || off.fold(0.0, f64::max) > 1e-9 {
            return Err(Error::InvalidVolume(format!("placement axes {a} are not orthonormal")));
        }
        if let Some(o) = placement.origin {
            if !o.is_finite() {
                return Err(Error::InvalidVolume(format!("placement origin {o} is not finite")));
            }
        }
        self.placement = placement;
        Ok(self)
    }

    /// Where the grid lies in its file's world (the default: the volume frame itself).
    pub fn placement(&self) -> &Placement {
        &self.placement
    }

    /// The map from the volume frame (the cell box centred on the origin, index axes as
    /// coordinate axes) into the world of the file.
    pub fn volume_to_world(&self) -> DAffine3 {
        self.placement.volume_to_world(self.dims, self.spacing)
    }

    /// The same field in the same place with right-handed axes: when the placement's axes are
    /// a reflection (`det < 0`), the voxels are reversed along one axis and that axis's
    /// direction negated (the axis whose direction points most against its world axis, so an
    /// axis-aligned flip becomes the identity). Returns the axis reversed, if any.
    pub fn right_handed(mut self) -> (Self, Option<usize>) {
        if self.placement.is_right_handed() {
            return (self, None);
        }
        let axes = self.placement.axes;
        let dominant = |c: usize| {
            let col = axes.col(c);
            let r = (0..3).fold(0, |best, r| if col[r].abs() > col[best].abs() { r } else { best });
            col[r]
        };
        let axis = (0..3).fold(0, |best, c| if dominant(c) < dominant(best) { c } else { best });
        let map = self.volume_to_world();
        let s = DVec3::from(self.spacing);
        let first = -self.extent() * 0.5 + s * 0.5;
        let mut last = first;
        last[axis] = -first[axis];
        // The new first voxel is the old last one along `axis`.
        let origin = map.transform_point3(last);
        let mut cols = [axes.col(0), axes.col(1), axes.col(2)];
        cols[axis] = -cols[axis];
        match &mut self.data {
            Storage::Memory(data) => Arc::make_mut(data).reverse_along(self.dims, axis),
            Storage::File(file) => file.reverse(axis),
        }
        self.placement.axes = glam::DMat3::from_cols(cols[0], cols[1], cols[2]);
        self.placement.origin = Some(origin);
        (self, Some(axis))
    }

    /// A short name for reports.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Voxel counts along x, y, z.
    pub fn dims(&self) -> [u32; 3] {
        self.dims
    }

    /// World units per voxel along x, y, z.
    pub fn spacing(&self) -> [f64; 3] {
        self.spacing
    }

    /// The voxels, for a volume in memory; an out-of-core volume ([`Volume::from_file`]) gives
    /// an error saying so (see [`Volume::in_memory`]).
    pub fn data(&self) -> Result<&VoxelData> {
        match &self.data {
            Storage::Memory(data) => Ok(data),
            Storage::File(file) => Err(Error::Unsupported(format!(
                "volume `{}` is read from {} as frames need it (out of core); this needs its voxels in memory \
                 (--out-of-core never, [volume] out_of_core = \"never\")",
                self.name,
                file.path().display()
            ))),
        }
    }

    /// True when the voxels stay in their file and are read as needed.
    pub fn is_out_of_core(&self) -> bool {
        matches!(self.data, Storage::File(_))
    }

    /// This volume with its voxels in memory: itself, or for an out-of-core volume a copy read
    /// from its file (an error where the host cannot hold it).
    pub fn in_memory(&self) -> Result<Cow<'_, Volume>> {
        match &self.data {
            Storage::Memory(_) => Ok(Cow::Borrowed(self)),
            Storage::File(_) => {
                let data = self.read_box([0; 3], self.dims)?;
                let mut copy = Volume::new(self.name.clone(), self.dims, self.spacing, data)?;
                copy.placement = self.placement;
                Ok(Cow::Owned(copy))
            }
        }
    }

    /// The voxels of the box of `size` voxels from `origin` (x fastest), copied from memory or
    /// read from the file. The box must lie inside the grid.
    pub fn read_box(&self, origin: [u32; 3], size: [u32; 3]) -> Result<VoxelData> {
        if (0..3).any(|a| origin[a] as u64 + size[a] as u64 > self.dims[a] as u64) || size.contains(&0) {
            return Err(Error::InvalidSettings(format!(
                "voxels {origin:?} + {size:?} lie outside the {:?} grid of `{}`",
                self.dims, self.name
            )));
        }
        let data = match &self.data {
            Storage::File(file) => return file.read_box(origin, size),
            Storage::Memory(data) => data,
        };
        fn copy<T: Copy>(v: &[T], dims: [u32; 3], origin: [u32; 3], size: [u32; 3]) -> Vec<T> {
            let [nx, ny, _] = dims.map(|d| d as usize);
            let [x0, y0, z0] = origin.map(|c| c as usize);
            let [sx, sy, sz] = size.map(|c| c as usize);
            let mut out = Vec::with_capacity(sx * sy * sz);
            for z in z0..z0 + sz {
                for y in y0..y0 + sy {
                    let at = x0 + nx * (y + ny * z);
                    out.extend_from_slice(&v[at..at + sx]);
                }
            }
            out
        }
        let (d, o) = (self.dims, origin);
        Ok(match data.as_ref() {
            VoxelData::U8(v) => VoxelData::U8(copy(v, d, o, size)),
            VoxelData::U16(v) => VoxelData::U16(copy(v, d, o, size)),
            VoxelData::I16(v) => VoxelData::I16(copy(v, d, o, size)),
            VoxelData::F32(v) => VoxelData::F32(copy(v, d, o, size)),
        })
    }

    /// The voxel type.
    pub fn voxel_type(&self) -> VoxelType {
        self.voxel_type
    }

    /// Smallest and largest voxel value, in data units.
    pub fn value_range(&self) -> (f64, f64) {
        self.range
    }

    /// Total voxel count.
    pub fn voxel_count(&self) -> u64 {
        self.dims.iter().map(|&d| d as u64).product()
    }

    /// Bytes of voxel data.
    pub fn size_bytes(&self) -> u64 {
        self.voxel_count() * self.voxel_type().size_bytes() as u64
    }

    /// World-space size of the box, `dims * spacing`.
    pub fn extent(&self) -> DVec3 {
        DVec3::new(
            self.dims[0] as f64 * self.spacing[0],
            self.dims[1] as f64 * self.spacing[1],
            self.dims[2] as f64 * self.spacing[2],
        )
    }

    /// The world box `(min, max)`, centred on the origin.
    pub fn world_box(&self) -> (DVec3, DVec3) {
        let half = self.extent() * 0.5;
        (-half, half)
    }

    /// Smallest spacing: the world length of a step of one voxel.
    pub fn min_spacing(&self) -> f64 {
        self.spacing.iter().copied().fold(f64::INFINITY, f64::min)
    }

    /// Voxel value at integer coordinates (clamped to the grid), in data units.
    ///
    /// Meant for volumes in memory. An out-of-core volume reads the voxel from its file on each
    /// call, and gives NaN where that read fails: the reference renderer and the study take
    /// [`Volume::in_memory`] first, and the renderer reads such volumes box by box.
    #[inline]
    pub fn voxel(&self, x: i64, y: i64, z: i64) -> f64 {
        let cx = x.clamp(0, self.dims[0] as i64 - 1) as usize;
        let cy = y.clamp(0, self.dims[1] as i64 - 1) as usize;
        let cz = z.clamp(0, self.dims[2] as i64 - 1) as usize;
        let nx = self.dims[0] as usize;
        let ny = self.dims[1] as usize;
        match &self.data {
            Storage::Memory(data) => data.get(cx + nx * (cy + ny * cz)),
            Storage::File(file) => file.read_box([cx, cy, cz].map(|c| c as u32), [1; 3]).map_or(f64::NAN, |v| v.get(0)),
        }
    }

    /// Continuous grid coordinates of world point `p`: voxel centres at integers.
    #[inline]
    pub fn grid_coordinates(&self, p: DVec3) -> DVec3 {
        let e = self.extent();
        let u = p / e + DVec3::splat(0.5);
        u * DVec3::new(self.dims[0] as f64, self.dims[1] as f64, self.dims[2] as f64) - DVec3::splat(0.5)
    }

    /// Trilinear reconstruction at world point `p` with clamp-to-edge, in f64: the continuous
    /// field both GPU paths approximate.
    pub fn sample(&self, p: DVec3) -> f64 {
        let g = self.grid_coordinates(p);
        let f = g.floor();
        let w = g - f;
        let (x, y, z) = (f.x as i64, f.y as i64, f.z as i64);
        let c000 = self.voxel(x, y, z);
        let c100 = self.voxel(x + 1, y, z);
        let c010 = self.voxel(x, y + 1, z);
        let c110 = self.voxel(x + 1, y + 1, z);
        let c001 = self.voxel(x, y, z + 1);
        let c101 = self.voxel(x + 1, y, z + 1);
        let c011 = self.voxel(x, y + 1, z + 1);
        let c111 = self.voxel(x + 1, y + 1, z + 1);
        let c00 = c000 + (c100 - c000) * w.x;
        let c10 = c010 + (c110 - c010) * w.x;
        let c01 = c001 + (c101 - c001) * w.x;
        let c11 = c011 + (c111 - c011) * w.x;
        let c0 = c00 + (c10 - c00) * w.y;
        let c1 = c01 + (c11 - c01) * w.y;
        c0 + (c1 - c0) * w.z
    }
}

/// Checks dimensions and spacing.
fn check_shape(dims: [u32; 3], spacing: [f64; 3]) -> Result<()> {
    check_dims(dims)?;
    for (axis, s) in spacing.iter().enumerate() {
        if !(s.is_finite() && *s > 0.0) {
            return Err(Error::InvalidVolume(format!(
                "spacing along axis {axis} is {s}; it must be finite and positive"
            )));
        }
        // The shaders get the spacing and the world box in f32: both must survive the cast.
        let extent = dims[axis] as f64 * s;
        if !((*s as f32) >= f32::MIN_POSITIVE && crate::scene::fits_f32(extent)) {
            return Err(Error::InvalidVolume(format!(
                "spacing along axis {axis} is {s:e}, {} voxels {extent:e} long; spacing and extent must be \
                 normal and finite in f32 (about 1.2e-38 to 3.4e38)",
                dims[axis]
            )));
        }
    }
    Ok(())
}

/// Refuses float voxels that are NaN or infinite, naming the count and the first one; `data`
/// holds whole planes of `dims` from plane `first_plane`.
fn check_finite(data: &VoxelData, dims: [u32; 3], first_plane: u32) -> Result<()> {
    if let VoxelData::F32(values) = data {
        let mut bad = values.iter().enumerate().filter(|(_, v)| !v.is_finite());
        if let Some((first, value)) = bad.next() {
            let count = 1 + bad.count();
            let (x, y, z) = unflatten(first, dims);
            let z = z + first_plane as usize;
            let whole = if first_plane == 0 && values.len() as u64 == dims.iter().map(|&d| d as u64).product::<u64>() {
                ""
            } else {
                " (counted in the planes read with it)"
            };
            return Err(Error::InvalidVolume(format!(
                "{count} non-finite voxel(s) (NaN or infinity){whole}; the first is {value} at ({x}, {y}, {z})"
            )));
        }
    }
    Ok(())
}

/// Checks that dimensions are positive and not absurd, before anything is allocated.
pub fn check_dims(dims: [u32; 3]) -> Result<()> {
    if dims.contains(&0) {
        return Err(Error::InvalidVolume(format!("dimensions {}x{}x{} include a zero", dims[0], dims[1], dims[2])));
    }
    if let Some(d) = dims.iter().find(|&&d| d > MAX_DIMENSION) {
        return Err(Error::InvalidVolume(format!("dimension {d} exceeds the largest accepted ({MAX_DIMENSION})")));
    }
    let count = dims.iter().map(|&d| d as u64).product::<u64>();
    if count > MAX_VOXELS {
        return Err(Error::InvalidVolume(format!("{count} voxels exceed the largest accepted count ({MAX_VOXELS})")));
    }
    Ok(())
}

fn unflatten(index: usize, dims: [u32; 3]) -> (usize, usize, usize) {
    let nx = dims[0] as usize;
    let ny = dims[1] as usize;
    (index % nx, (index / nx) % ny, index / (nx * ny))
}

fn value_range(data: &VoxelData) -> (f64, f64) {
    fn fold<T: Copy + Into<f64>>(v: &[T]) -> (f64, f64) {
        v.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &x| {
            let x = x.into();
            (lo.min(x), hi.max(x))
        })
    }
    match data {
        VoxelData::U8(v) => fold(v),
        VoxelData::U16(v) => fold(v),
        VoxelData::I16(v) => fold(v),
        VoxelData::F32(v) => fold(v),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ramp_x(n: u32) -> Volume {
        let data = (0..n * 2 * 2).map(|i| (i % n) as f32).collect();
        Volume::new("ramp", [n, 2, 2], [1.0, 1.0, 1.0], VoxelData::F32(data)).unwrap()
    }

    /// Spacing and extent reach the shaders in f32: 8 voxels of 3e38 (2.4e39 long) or a
    /// spacing of 1e-50 (0 in f32) are refused, naming the spacing.
    #[test]
    fn spacing_beyond_f32_is_refused() {
        for spacing in [3e38, 1e-50] {
            let data = VoxelData::F32(vec![0.0; 8 * 2 * 2]);
            let err = Volume::new("v", [8, 2, 2], [spacing, 1.0, 1.0], data).unwrap_err().to_string();
            assert!(err.contains("spacing along axis 0") && err.contains("f32"), "{err}");
        }
        assert!(Volume::new("v", [8, 2, 2], [1e37, 1.0, 1.0], VoxelData::F32(vec![0.0; 32])).is_ok());
    }

    #[test]
    fn texel_centres_are_voxel_values() {
        let v = ramp_x(4);
        // Centre of voxel 2 along x: (2 + 0.5) - 2 = 0.5.
        assert_eq!(v.sample(DVec3::new(0.5, 0.0, 0.0)), 2.0);
        // Halfway between voxel 1 and 2 centres.
        assert!((v.sample(DVec3::new(0.0, 0.0, 0.0)) - 1.5).abs() < 1e-15);
        // Clamped in the border half voxel.
        assert_eq!(v.sample(DVec3::new(1.99, 0.0, 0.0)), 3.0);
        assert_eq!(v.sample(DVec3::new(-1.99, 0.0, 0.0)), 0.0);
    }

    #[test]
    fn refuses_bad_shapes_and_values() {
        assert!(matches!(Volume::new("z", [0, 1, 1], [1.0; 3], VoxelData::U8(vec![])), Err(Error::InvalidVolume(_))));
        assert!(Volume::new("n", [2, 1, 1], [1.0; 3], VoxelData::U8(vec![1])).is_err());
        assert!(Volume::new("s", [1, 1, 1], [0.0, 1.0, 1.0], VoxelData::U8(vec![1])).is_err());
        let err = Volume::new("nan", [3, 1, 1], [1.0; 3], VoxelData::F32(vec![0.0, f32::NAN, f32::INFINITY]))
            .unwrap_err()
            .to_string();
        assert!(err.contains("2 non-finite") && err.contains("(1, 0, 0)"), "{err}");
        assert!(Volume::new("big", [MAX_DIMENSION + 1, 1, 1], [1.0; 3], VoxelData::U8(vec![])).is_err());
    }

    #[test]
    fn range_and_extent() {
        let v = Volume::new("i", [2, 1, 1], [0.5, 2.0, 3.0], VoxelData::I16(vec![-1000, 3000])).unwrap();
        assert_eq!(v.value_range(), (-1000.0, 3000.0));
        assert_eq!(v.extent(), DVec3::new(1.0, 2.0, 3.0));
        assert_eq!(v.min_spacing(), 0.5);
    }
}
