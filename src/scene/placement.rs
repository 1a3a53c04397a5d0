//! Where a volume's grid lies in the world of its file: the direction of each index axis, the
//! position of the first voxel, and what the world axes mean (LPS, RAS, or nothing anatomical).
//!
//! # Frames
//!
//! Both GPU paths and the reference render in the *volume frame*: the cell box centred on the
//! origin with the index axes as coordinate axes (see [`crate::scene::volume`]). A file's
//! placement maps that frame into its *world*:
//!
//! ```text
//! p_world = origin + A · (q + E/2 − s/2)
//! ```
//!
//! where `q` is a volume-frame point, `A` the matrix of unit index-axis directions (columns),
//! `E = dims · spacing` and `s = spacing`, so voxel `(0, 0, 0)`'s centre (`q = −E/2 + s/2`) lands
//! on `origin`. The map is rigid (spacing lives in `E`), so lengths, steps and opacities are the
//! same in both frames. A scene in world coordinates (camera, clip planes, crop box, light) is
//! carried into the volume frame by the inverse map before anything renders
//! ([`crate::scene::Scene`]), so neither path knows about placements.
//!
//! A grid whose axes form a left-handed set (`det A < 0`: one axis flipped relative to the
//! world, as in the LPS files whose `y` direction is negative) cannot be carried by a rotation:
//! [`Volume::right_handed`](crate::scene::Volume::right_handed) reverses the voxels along one
//! axis and negates that axis's direction, which describes the same field in the same place.

use std::fmt;

use glam::{DAffine3, DMat3, DVec3};

/// What the world axes of a file mean.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Space {
    /// Patient coordinates, +x towards the patient's left, +y posterior, +z superior (DICOM,
    /// ITK, MetaImage, NRRD `left-posterior-superior`).
    Lps,
    /// +x towards the patient's right, +y anterior, +z superior (NIfTI, NRRD
    /// `right-anterior-superior`).
    Ras,
    /// A world without anatomical meaning (VTK image data, NRRD `scanner-xyz`, or a file that
    /// names no space).
    Unnamed,
}

impl Space {
    /// The anatomical direction each world axis points towards, or `None` for [`Space::Unnamed`].
    pub fn axis_letters(self) -> Option<[char; 3]> {
        match self {
            Space::Lps => Some(['L', 'P', 'S']),
            Space::Ras => Some(['R', 'A', 'S']),
            Space::Unnamed => None,
        }
    }

    /// The world direction of the patient's front (anterior) and top (superior), for the
    /// default view of anatomical data: looking at the patient's face, head up.
    pub fn anterior_superior(self) -> Option<(DVec3, DVec3)> {
        match self {
            Space::Lps => Some((DVec3::NEG_Y, DVec3::Z)),
            Space::Ras => Some((DVec3::Y, DVec3::Z)),
            Space::Unnamed => None,
        }
    }
}

impl fmt::Display for Space {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Space::Lps => "LPS (+x left, +y posterior, +z superior)",
            Space::Ras => "RAS (+x right, +y anterior, +z superior)",
            Space::Unnamed => "unnamed (no anatomical meaning)",
        })
    }
}

/// Largest `|u_i · u_j|` between two index-axis directions taken as orthogonal (about 0.006°,
/// what six significant digits of a DICOM or NRRD header leave); a larger one is a sheared grid.
pub const ORTHOGONALITY_TOLERANCE: f64 = 1e-4;

/// Off-axis components below this fraction of the main one are rounding noise: such a grid is
/// axis-aligned.
pub const AXIS_ALIGNED_TOLERANCE: f64 = 1e-6;

/// Whether every column of `m` has exactly one non-zero entry: a map that keeps boxes boxes.
pub(crate) fn is_signed_permutation(m: &DMat3) -> bool {
    (0..3).all(|c| {
        let col = m.col(c);
        (0..3).filter(|&r| col[r] != 0.0).count() == 1
    })
}

/// A grid's placement in its file's world.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Placement {
    /// Unit direction of index axes x, y and z in world coordinates (the columns), orthonormal.
    pub axes: DMat3,
    /// World position of the centre of voxel `(0, 0, 0)`; `None` when the file gives none: the
    /// box is then centred on the world origin.
    pub origin: Option<DVec3>,
    /// What the world axes mean.
    pub space: Space,
}

impl Default for Placement {
    /// Index axes along the world axes, the box centred on the origin: the volume frame itself.
    fn default() -> Self {
        Self { axes: DMat3::IDENTITY, origin: None, space: Space::Unnamed }
    }
}

impl Placement {
    /// Whether this is the volume frame itself (identity axes, no origin).
    pub fn is_identity(&self) -> bool {
        self.origin.is_none() && self.axes == DMat3::IDENTITY
    }

    /// Whether every index axis runs along a world axis (a signed permutation).
    pub fn is_axis_aligned(&self) -> bool {
        is_signed_permutation(&self.axes)
    }

    /// Whether the axes form a right-handed set (a rotation, not a reflection).
    pub fn is_right_handed(&self) -> bool {
        self.axes.determinant() > 0.0
    }

    /// The largest angle, in degrees, between an index axis and the world axis nearest to it.
    pub fn obliquity_degrees(&self) -> f64 {
        (0..3)
            .map(|c| {
                let col = self.axes.col(c);
                let m = col.abs().max_element().clamp(-1.0, 1.0);
                m.acos().to_degrees()
            })
            .fold(0.0, f64::max)
    }

    /// The map from the volume frame of a grid of `dims` voxels of `spacing` into the world.
    pub fn volume_to_world(&self, dims: [u32; 3], spacing: [f64; 3]) -> DAffine3 {
        let s = DVec3::from(spacing);
        let extent = DVec3::new(dims[0] as f64, dims[1] as f64, dims[2] as f64) * s;
        // Volume-frame position of voxel (0, 0, 0)'s centre.
        let first = -extent * 0.5 + s * 0.5;
        DAffine3 { matrix3: self.axes, translation: self.first_voxel(dims, spacing) - self.axes * first }
    }

    /// World position of voxel `(0, 0, 0)`'s centre (the origin, or where centring put it).
    pub fn first_voxel(&self, dims: [u32; 3], spacing: [f64; 3]) -> DVec3 {
        let s = DVec3::from(spacing);
        let extent = DVec3::new(dims[0] as f64, dims[1] as f64, dims[2] as f64) * s;
        self.origin.unwrap_or(self.axes * (-extent * 0.5 + s * 0.5))
    }

    /// The anatomical direction each index axis points towards (nearest world axis), e.g.
    /// `"LPS"` or `"LAS"`; `None` in an unnamed space.
    pub fn orientation_code(&self) -> Option<String> {
        let letters = self.space.axis_letters()?;
        let opposite = |c: char| match c {
            'L' => 'R',
            'R' => 'L',
            'P' => 'A',
            'A' => 'P',
            'S' => 'I',
            _ => 'S',
        };
        Some(
            (0..3)
                .map(|c| {
                    let col = self.axes.col(c);
                    let (row, value) = (0..3).map(|r| (r, col[r])).fold((0, 0.0f64), |best, (r, v)| {
                        if v.abs() > best.1.abs() {
                            (r, v)
                        } else {
                            best
                        }
                    });
                    if value >= 0.0 {
                        letters[row]
                    } else {
                        opposite(letters[row])
                    }
                })
                .collect(),
        )
    }

    /// The world bounding box of the cell box of a grid (its eight corners through the map).
    pub fn world_box(&self, dims: [u32; 3], spacing: [f64; 3]) -> (DVec3, DVec3) {
        let map = self.volume_to_world(dims, spacing);
        let half = DVec3::new(dims[0] as f64, dims[1] as f64, dims[2] as f64) * DVec3::from(spacing) * 0.5;
        let mut lo = DVec3::splat(f64::INFINITY);
        let mut hi = DVec3::splat(f64::NEG_INFINITY);
        for corner in 0..8 {
            let sign = DVec3::new(
                if corner & 1 == 0 { -1.0 } else { 1.0 },
                if corner & 2 == 0 { -1.0 } else { 1.0 },
                if corner & 4 == 0 { -1.0 } else { 1.0 },
            );
            let p = map.transform_point3(half * sign);
            lo = lo.min(p);
            hi = hi.max(p);
        }
        (lo, hi)
    }
}

/// Index-axis directions as a file gives them (one vector per axis, its length the spacing),
/// checked and split into spacings and an orthonormal frame.
///
/// Refused: non-finite or zero vectors, two axes along one line, and sheared grids (axes more
/// than [`ORTHOGONALITY_TOLERANCE`] from orthogonal). Fewer than three vectors (a 2-D image)
/// are completed by unit vectors orthogonal to the given ones (spacing 1). Off-axis components
/// below [`AXIS_ALIGNED_TOLERANCE`] of the main one are set to zero so that an axis-aligned
/// grid is exactly axis-aligned (and the returned notes say so).
pub(crate) fn grid_axes(
    directions: &[[f64; 3]],
    what: &str,
) -> std::result::Result<(Vec<f64>, DMat3, Vec<String>), String> {
    let mut lengths = Vec::with_capacity(3);
    let mut units: Vec<DVec3> = Vec::with_capacity(3);
    let mut notes = Vec::new();
    let mut noise = 0.0f64;
    for (axis, d) in directions.iter().enumerate().take(3) {
        if d.iter().any(|c| !c.is_finite()) {
            return Err(format!("{what}: the direction of axis {axis} is {d:?}, which is not finite"));
        }
        let v = DVec3::from(*d);
        let m = v.abs().max_element();
        if m == 0.0 {
            return Err(format!("{what}: the direction of axis {axis} is zero"));
        }
        // Scaled by the largest component so that neither 1e200 nor 1e-200 over/underflows.
        let length = m * (v / m).length();
        if !(length.is_finite() && length > 0.0) {
            return Err(format!("{what}: axis {axis} has length {length}, which is not a usable spacing"));
        }
        let mut u = (v / m).normalize();
        let main = u.abs().max_element();
        let mut cleaned = false;
        for c in 0..3 {
            if u[c] != 0.0 && u[c].abs() < AXIS_ALIGNED_TOLERANCE * main {
                noise = noise.max(u[c].abs() / main);
                u[c] = 0.0;
                cleaned = true;
            }
        }
        if cleaned {
            u = u.normalize();
        }
        lengths.push(length);
        units.push(u);
    }
    for i in 0..units.len() {
        for j in i + 1..units.len() {
            let cos = units[i].dot(units[j]);
            if cos.abs() > 1.0 - 1e-9 {
                return Err(format!("{what}: axes {i} and {j} run along one line: the directions are degenerate"));
            }
            if cos.abs() > ORTHOGONALITY_TOLERANCE {
                return Err(format!(
                    "{what}: axes {i} and {j} are {:.4}° apart, not 90°: sheared grids are not supported (resample \
                     to an orthogonal grid first)",
                    cos.clamp(-1.0, 1.0).acos().to_degrees()
                ));
            }
        }
    }
    // Gram–Schmidt in axis order: the corrections are below the orthogonality tolerance.
    let mut frame: Vec<DVec3> = Vec::with_capacity(3);
    for u in &units {
        let mut w = *u;
        for f in &frame {
            w -= *f * w.dot(*f);
        }
        frame.push(w.normalize());
    }
    while frame.len() < 3 {
        let w = match frame.len() {
            0 => DVec3::X,
            1 => frame[0].any_orthonormal_vector(),
            _ => frame[0].cross(frame[1]),
        };
        frame.push(w);
        lengths.push(1.0);
    }
    if noise > 0.0 {
        notes.push(format!("{what}: off-axis components up to {noise:.1e} of the main ones were taken as zero"));
    }
    Ok((lengths, DMat3::from_cols(frame[0], frame[1], frame[2]), notes))
}

/// Notes for `vkdvr info` and the loaders: how the grid lies in its world.
pub(crate) fn placement_notes(placement: &Placement, what: &str) -> Vec<String> {
    let mut notes = Vec::new();
    if !placement.is_axis_aligned() {
        notes.push(format!(
            "{what}: the grid is oblique ({:.2}° from the nearest world axes); both paths render it through its \
             placement",
            placement.obliquity_degrees()
        ));
    }
    if !placement.is_right_handed() {
        notes.push(format!(
            "{what}: the index axes form a left-handed set in the world; for rendering in world coordinates the voxels \
             are reversed along one axis (the same field in the same place)"
        ));
    }
    notes
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn directions_split_into_spacing_and_frame() {
        let (l, a, notes) = grid_axes(&[[2.0, 0.0, 0.0], [0.0, -3.0, 0.0], [0.0, 0.0, 4.0]], "d").unwrap();
        assert_eq!(l, [2.0, 3.0, 4.0]);
        assert_eq!(a, DMat3::from_diagonal(DVec3::new(1.0, -1.0, 1.0)));
        assert!(notes.is_empty());
        let p = Placement { axes: a, origin: None, space: Space::Lps };
        assert!(p.is_axis_aligned() && !p.is_right_handed());
        assert_eq!(p.orientation_code().as_deref(), Some("LAS"));

        let (_, a, notes) = grid_axes(&[[1.0, 1e-9, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], "d").unwrap();
        assert_eq!(a, DMat3::IDENTITY);
        assert!(notes[0].contains("taken as zero"), "{notes:?}");

        let c = 30f64.to_radians().cos();
        let s = 30f64.to_radians().sin();
        let (_, a, _) = grid_axes(&[[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]], "d").unwrap();
        let p = Placement { axes: a, origin: None, space: Space::Unnamed };
        assert!(!p.is_axis_aligned() && p.is_right_handed());
        assert!((p.obliquity_degrees() - 30.0).abs() < 1e-9);

        let err = grid_axes(&[[1.0, 0.1, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], "d").unwrap_err();
        assert!(err.contains("sheared"), "{err}");
        let err = grid_axes(&[[1.0, 0.0, 0.0], [2.0, 0.0, 0.0], [0.0, 0.0, 1.0]], "d").unwrap_err();
        assert!(err.contains("degenerate"), "{err}");
        assert!(grid_axes(&[[0.0; 3]], "d").unwrap_err().contains("zero"));
        let (l, a, _) = grid_axes(&[[0.0, 2.0, 0.0], [3.0, 0.0, 0.0]], "d").unwrap();
        assert_eq!(l, [2.0, 3.0, 1.0]);
        assert!((a.determinant() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn the_map_puts_the_first_voxel_on_the_origin() {
        let dims = [4, 5, 6];
        let spacing = [0.5, 1.0, 2.0];
        let axes = DMat3::from_cols(DVec3::Y, DVec3::NEG_X, DVec3::Z);
        let origin = DVec3::new(10.0, -20.0, 30.0);
        let p = Placement { axes, origin: Some(origin), space: Space::Lps };
        let map = p.volume_to_world(dims, spacing);
        let s = DVec3::from(spacing);
        let half = DVec3::new(4.0, 5.0, 6.0) * s * 0.5;
        let first = -half + s * 0.5;
        assert!((map.transform_point3(first) - origin).length() < 1e-12);
        // One voxel along index x moves 0.5 along world +y.
        let next = map.transform_point3(first + DVec3::new(0.5, 0.0, 0.0));
        assert!((next - origin - DVec3::new(0.0, 0.5, 0.0)).length() < 1e-12);
        // Without an origin the box is centred on the world origin.
        let centred = Placement { origin: None, ..p }.volume_to_world(dims, spacing);
        assert!(centred.transform_point3(DVec3::ZERO).length() < 1e-12);
        assert_eq!(Placement::default().volume_to_world(dims, spacing), DAffine3::IDENTITY);
        let (lo, hi) = p.world_box(dims, spacing);
        assert!((hi - lo - DVec3::new(5.0, 2.0, 12.0)).length() < 1e-12);
        assert_eq!(p.orientation_code().as_deref(), Some("PRS"));
    }
}
