//! Scene transformations a study may ask for on top of a scene file.

use crate::error::{Error, Result};
use crate::scene::{ControlPoint, Scene, TransferFunction, Volume, VoxelData};

/// The scene with its volume quantized to 8 bits: the value range `[lo, hi]` mapped linearly
/// onto `0 ..= 255` and rounded, and the transfer function's control points mapped the same
/// way, so the optical properties of each voxel change only by the rounding. Both the GPU and
/// the reference then see the same u8 voxels; the GPU stores them as `R8_UNORM`, where a
/// hardware linear filter works with `subTexelPrecisionBits` fixed-point weights (float
/// volumes may be filtered in float, as lavapipe does, which hides that error).
pub fn quantize_u8(scene: &Scene) -> Result<Scene> {
    let volume = &scene.volume;
    let (lo, hi) = volume.value_range();
    if hi.partial_cmp(&lo) != Some(std::cmp::Ordering::Greater) {
        return Err(Error::InvalidVolume(format!(
            "volume `{}` is constant ({lo}); there is nothing to quantize",
            volume.name()
        )));
    }
    let to_u8 = |v: f64| ((v - lo) / (hi - lo) * 255.0).round().clamp(0.0, 255.0) as u8;
    let n = volume.voxel_count() as usize;
    let voxels = volume.data()?;
    let data: Vec<u8> = (0..n).map(|i| to_u8(voxels.get(i))).collect();
    let quantized = Volume::new(format!("{}-u8", volume.name()), volume.dims(), volume.spacing(), VoxelData::U8(data))?;
    let points: Vec<ControlPoint> = scene
        .transfer_function
        .points()
        .iter()
        .map(|p| ControlPoint { value: (p.value - lo) / (hi - lo) * 255.0, ..*p })
        .collect();
    let transfer_function = TransferFunction::new(points, scene.transfer_function.interpolation())?;
    Ok(Scene { name: format!("{}-u8", scene.name), volume: quantized, transfer_function, ..scene.clone() })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantized_scene_keeps_optics_up_to_rounding() {
        let text = "[volume]\nbuiltin = \"marschner-lobb\"\nsize = 9\n[transfer_function]\n\
                    extinction = [[0.0, 0, 0, 1, 0.0], [0.5, 1, 0, 0, 4.0], [1.0, 1, 1, 1, 1.0]]\n";
        let scene = Scene::parse(text, "t", std::path::Path::new("."), std::path::Path::new("t.toml")).unwrap();
        let q = quantize_u8(&scene).unwrap();
        assert_eq!(q.volume.voxel_type(), crate::scene::VoxelType::U8);
        assert_eq!(q.volume.value_range(), (0.0, 255.0));
        let (lo, hi) = scene.volume.value_range();
        for i in 0..scene.volume.voxel_count() as usize {
            let v = scene.volume.data().unwrap().get(i);
            let (_, s0) = scene.transfer_function.evaluate(v);
            let (_, s1) = q.transfer_function.evaluate(q.volume.data().unwrap().get(i));
            // Half a level of rounding moves σ by at most its slope (8 per unit) × (hi − lo)/510.
            assert!((s0 - s1).abs() <= 8.0 * (hi - lo) / 510.0 + 1e-12, "{s0} vs {s1}");
        }
        let flat = Scene { volume: crate::scene::builtin::constant([2, 2, 2], [1.0; 3], 0.5).unwrap(), ..scene };
        assert!(quantize_u8(&flat).is_err());
    }
}
