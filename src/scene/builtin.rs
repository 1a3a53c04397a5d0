//! Built-in volumes: analytic test signals and the demo scene's data.

use glam::DVec3;

use crate::error::Result;
use crate::scene::volume::{Volume, VoxelData};

/// Samples `f` at the voxel centres of a `dims` grid spanning the box `[-1, 1]³`
/// (spacing `2 / dims` per axis, so the world box is exactly `[-1, 1]³`).
pub fn sample_field(name: &str, dims: [u32; 3], f: impl Fn(DVec3) -> f64) -> Result<Volume> {
    crate::scene::volume::check_dims(dims)?;
    let spacing = [2.0 / dims[0] as f64, 2.0 / dims[1] as f64, 2.0 / dims[2] as f64];
    let mut data = Vec::with_capacity(dims.iter().map(|&d| d as usize).product());
    for k in 0..dims[2] {
        for j in 0..dims[1] {
            for i in 0..dims[0] {
                let p = DVec3::new(
                    (i as f64 + 0.5) * spacing[0] - 1.0,
                    (j as f64 + 0.5) * spacing[1] - 1.0,
                    (k as f64 + 0.5) * spacing[2] - 1.0,
                );
                data.push(f(p) as f32);
            }
        }
    }
    Volume::new(name, dims, spacing, VoxelData::F32(data))
}

/// The Marschner–Lobb signal (Vis '94) at `p ∈ [−1, 1]³`, values in [0, 1]:
/// `ρ = [1 − sin(πz/2) + α(1 + cos(2π f_M cos(πr/2)))] / [2(1 + α)]`, `f_M = 6`, `α = 0.25`.
pub fn marschner_lobb_value(p: DVec3) -> f64 {
    use std::f64::consts::PI;
    let (f_m, alpha) = (6.0, 0.25);
    let r = (p.x * p.x + p.y * p.y).sqrt();
    let rho_r = (2.0 * PI * f_m * (PI * r / 2.0).cos()).cos();
    (1.0 - (PI * p.z / 2.0).sin() + alpha * (1.0 + rho_r)) / (2.0 * (1.0 + alpha))
}

/// Marschner–Lobb sampled on an `n³` grid over `[−1, 1]³` (40 is about Nyquist).
pub fn marschner_lobb(n: u32) -> Result<Volume> {
    sample_field("marschner-lobb", [n, n, n], marschner_lobb_value)
}

/// A constant volume: every voxel `value`, box `[−1, 1]³` unless `spacing` says otherwise.
pub fn constant(dims: [u32; 3], spacing: [f64; 3], value: f32) -> Result<Volume> {
    crate::scene::volume::check_dims(dims)?;
    let n = dims.iter().map(|&d| d as usize).product();
    Volume::new("constant", dims, spacing, VoxelData::F32(vec![value; n]))
}

/// A linear ramp along `axis` (0 = x): voxel value = its grid index along the axis divided by
/// `dims[axis] − 1`, so the trilinear field runs from 0 at the first voxel centre to 1 at the
/// last, linearly, and is clamped in the half voxel next to each face.
pub fn linear_ramp(dims: [u32; 3], spacing: [f64; 3], axis: usize) -> Result<Volume> {
    crate::scene::volume::check_dims(dims)?;
    let axis = axis.min(2);
    let denom = (dims[axis].max(2) - 1) as f64;
    let mut data = Vec::with_capacity(dims.iter().map(|&d| d as usize).product());
    for k in 0..dims[2] {
        for j in 0..dims[1] {
            for i in 0..dims[0] {
                let index = [i, j, k][axis] as f64;
                data.push((index / denom) as f32);
            }
        }
    }
    Volume::new("linear-ramp", dims, spacing, VoxelData::F32(data))
}

/// An isotropic Gaussian blob `A · exp(−|p − centre|² / (2 s²))`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GaussianBlob {
    /// Centre in `[−1, 1]³`.
    pub centre: DVec3,
    /// Standard deviation `s`.
    pub sigma: f64,
    /// Peak value `A`.
    pub amplitude: f64,
}

impl GaussianBlob {
    /// The blob's value at `p`.
    pub fn value(&self, p: DVec3) -> f64 {
        self.amplitude * (-(p - self.centre).length_squared() / (2.0 * self.sigma * self.sigma)).exp()
    }
}

/// A sum of Gaussian blobs sampled on a `dims` grid over `[−1, 1]³`.
pub fn gaussian_blobs(dims: [u32; 3], blobs: &[GaussianBlob]) -> Result<Volume> {
    sample_field("gaussian-blobs", dims, |p| blobs.iter().map(|b| b.value(p)).sum())
}

/// The demo's blobs: a few overlapping lobes of different sizes.
pub fn demo_blobs() -> Vec<GaussianBlob> {
    vec![
        GaussianBlob { centre: DVec3::new(0.0, 0.0, 0.0), sigma: 0.35, amplitude: 0.9 },
        GaussianBlob { centre: DVec3::new(0.45, 0.35, -0.2), sigma: 0.18, amplitude: 0.8 },
        GaussianBlob { centre: DVec3::new(-0.5, -0.3, 0.3), sigma: 0.22, amplitude: 0.7 },
        GaussianBlob { centre: DVec3::new(0.1, -0.55, -0.45), sigma: 0.12, amplitude: 1.0 },
    ]
}

/// Value noise on an `n³` u8 grid over `[−1, 1]³`: random lattice values every `cell` voxels,
/// trilinearly interpolated, fixed `seed`. The volume of `shared/LAVAPIPE.md`'s throughput
/// measurements (256³, u8), so benchmarks can be compared with them.
pub fn value_noise(n: u32, cell: u32, seed: u32) -> Result<Volume> {
    use crate::scene::settings::pcg_hash;
    crate::scene::volume::check_dims([n; 3])?;
    let cell = cell.max(1);
    let lattice = n / cell + 2;
    let at = |i: u32, j: u32, k: u32| {
        let h = pcg_hash(i.wrapping_add(pcg_hash(j.wrapping_add(pcg_hash(k.wrapping_add(pcg_hash(seed)))))));
        (h >> 8) as f64 / (1u32 << 24) as f64
    };
    let mut data = Vec::with_capacity((n as usize).pow(3));
    for z in 0..n {
        for y in 0..n {
            for x in 0..n {
                let (gx, gy, gz) = (x as f64 / cell as f64, y as f64 / cell as f64, z as f64 / cell as f64);
                let (ix, iy, iz) = (gx as u32, gy as u32, gz as u32);
                let (fx, fy, fz) = (gx.fract(), gy.fract(), gz.fract());
                let mut v = 0.0;
                for (dz, wz) in [(0, 1.0 - fz), (1, fz)] {
                    for (dy, wy) in [(0, 1.0 - fy), (1, fy)] {
                        for (dx, wx) in [(0, 1.0 - fx), (1, fx)] {
                            v += wx
                                * wy
                                * wz
                                * at((ix + dx).min(lattice), (iy + dy).min(lattice), (iz + dz).min(lattice));
                        }
                    }
                }
                data.push((v * 255.0).round() as u8);
            }
        }
    }
    let s = 2.0 / n as f64;
    Volume::new("value-noise", [n; 3], [s; 3], VoxelData::U8(data))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn marschner_lobb_range_and_grid() {
        let v = marschner_lobb(16).unwrap();
        let (lo, hi) = v.value_range();
        assert!(lo >= 0.0 && hi <= 1.0 && hi > lo);
        let (bmin, bmax) = v.world_box();
        assert!((bmin + DVec3::ONE).length() < 1e-12 && (bmax - DVec3::ONE).length() < 1e-12);
    }

    #[test]
    fn ramp_is_linear_between_centres() {
        let v = linear_ramp([8, 2, 2], [0.25, 1.0, 1.0], 0).unwrap();
        // First centre at x = −1 + 0.125, last at 1 − 0.125.
        assert!((v.sample(DVec3::new(-0.875, 0.0, 0.0))).abs() < 1e-7);
        assert!((v.sample(DVec3::new(0.875, 0.0, 0.0)) - 1.0).abs() < 1e-7);
        assert!((v.sample(DVec3::new(0.0, 0.0, 0.0)) - 0.5).abs() < 1e-7);
    }
}
