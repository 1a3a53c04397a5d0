//! The study's ground truth: [`crate::reference::render_image`] once per scene and image size,
//! cached on disk under a hash of everything it depends on.

use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::error::{Error, Result};
use crate::reference::render_image;
use crate::render::resources::volume_bytes;
use crate::scene::{Camera, Interpolation, Projection, TransferFunction, Volume};

/// Bumped whenever the reference integrator changes what it computes, so stale caches miss.
const CACHE_VERSION: &str = "vkdvr-study-reference v1";

const MAGIC: &[u8; 8] = b"VKDVRREF";

/// A reference image and where it came from.
#[derive(Debug, Clone)]
pub struct GroundTruth {
    /// Premultiplied linear RGBA per pixel, row 0 at the top, `A = 1 − T`.
    pub pixels: Vec<[f64; 4]>,
    /// The key of the cache entry (FNV-1a 64 of the inputs).
    pub key: u64,
    /// True when it was read from the cache.
    pub cached: bool,
    /// Seconds spent computing (or reading) it.
    pub seconds: f64,
}

/// 64-bit FNV-1a (Fowler, Noll, Vo): stable across runs and platforms, enough for a cache key.
#[derive(Debug, Clone, Copy)]
pub struct Fnv64(u64);

impl Default for Fnv64 {
    fn default() -> Self {
        Self(0xcbf2_9ce4_8422_2325)
    }
}

impl Fnv64 {
    /// Feeds bytes.
    pub fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 ^= b as u64;
            self.0 = self.0.wrapping_mul(0x0000_0100_0000_01b3);
        }
    }

    /// Feeds an f64 by its bits (so −0 and 0 differ, which is harmless for a cache).
    pub fn f64(&mut self, x: f64) {
        self.write(&x.to_bits().to_le_bytes());
    }

    /// The hash so far.
    pub fn finish(&self) -> u64 {
        self.0
    }
}

/// The cache key of a reference image: volume (dims, spacing, voxels), transfer function,
/// camera, image size, background and tolerance.
pub fn reference_key(
    volume: &Volume,
    tf: &TransferFunction,
    camera: &Camera,
    width: u32,
    height: u32,
    background: [f64; 3],
    tolerance: f64,
) -> u64 {
    let mut h = Fnv64::default();
    h.write(CACHE_VERSION.as_bytes());
    for d in volume.dims() {
        h.write(&d.to_le_bytes());
    }
    volume.spacing().iter().for_each(|&s| h.f64(s));
    h.write(volume.voxel_type().name().as_bytes());
    match volume.data() {
        Ok(data) => h.write(&volume_bytes(data)),
        // Only volumes in memory reach here (see `ground_truth`); any other gets a key of its
        // own that matches no cache entry.
        Err(_) => h.write(&NEXT_UNCACHED.fetch_add(1, std::sync::atomic::Ordering::Relaxed).to_le_bytes()),
    }
    for p in tf.points() {
        h.f64(p.value);
        p.color.iter().for_each(|&c| h.f64(c));
        h.f64(p.extinction);
    }
    match tf.interpolation() {
        Interpolation::Extinction => h.write(b"extinction"),
        Interpolation::Opacity { unit_distance } => {
            h.write(b"opacity");
            h.f64(unit_distance);
        }
    }
    for v in [camera.eye, camera.target, camera.up] {
        v.to_array().iter().for_each(|&c| h.f64(c));
    }
    match camera.projection {
        Projection::Perspective { fov_y_degrees } => {
            h.write(b"perspective");
            h.f64(fov_y_degrees);
        }
        Projection::Orthographic { height } => {
            h.write(b"orthographic");
            h.f64(height);
        }
    }
    h.f64(camera.near);
    h.write(&width.to_le_bytes());
    h.write(&height.to_le_bytes());
    background.iter().for_each(|&c| h.f64(c));
    h.f64(tolerance);
    h.finish()
}

/// The cache file of `key` in `dir`.
pub fn cache_path(dir: &Path, key: u64) -> PathBuf {
    dir.join(format!("reference-{key:016x}.bin"))
}

fn io(path: &Path) -> impl Fn(std::io::Error) -> Error + '_ {
    move |source| Error::Io { path: path.to_path_buf(), source }
}

/// Bytes of a cache file holding a `width × height` image: the magic, the two sizes, then four
/// f64 per pixel; `None` where that overflows (no such file can be read).
fn cache_file_bytes(width: u32, height: u32) -> Option<u64> {
    (width as u64).checked_mul(height as u64)?.checked_mul(32)?.checked_add(MAGIC.len() as u64 + 8)
}

/// Reads a cached image; `None` (a miss) if the file is missing or does not hold `width ×
/// height` pixels. Only a regular file of exactly the size such an image has is read: a FIFO
/// would block and a device like /dev/zero grow memory without bound. Anything but a missing
/// file misses with a warning, as the image is then computed again and stored over it.
fn read_cache(path: &Path, width: u32, height: u32) -> Option<Vec<[f64; 4]>> {
    let miss = |why: String| {
        log::warn!("ground-truth cache {}: {why}; computing the reference again", path.display());
        None
    };
    let expected = cache_file_bytes(width, height)?;
    let bytes = match crate::cache_file::read_cache_file(path, expected) {
        Ok(Some(bytes)) => bytes,
        Ok(None) => return None,
        Err(why) => return miss(why),
    };
    if bytes.len() as u64 != expected {
        return miss(format!("{} bytes, not the {expected} of a {width}x{height} image", bytes.len()));
    }
    let header = MAGIC.len() + 8;
    if &bytes[..8] != MAGIC {
        return miss("no vkdvr reference header".into());
    }
    let dims = |i: usize| u32::from_le_bytes([bytes[i], bytes[i + 1], bytes[i + 2], bytes[i + 3]]);
    if dims(8) != width || dims(12) != height {
        return miss(format!("holds a {}x{} image, not {width}x{height}", dims(8), dims(12)));
    }
    let values: Vec<f64> = bytes[header..]
        .chunks_exact(8)
        .map(|c| f64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]))
        .collect();
    Some(values.chunks_exact(4).map(|c| [c[0], c[1], c[2], c[3]]).collect())
}

/// Writes the image to the cache (through a temporary file, so a crash leaves no torn entry).
fn write_cache(path: &Path, width: u32, height: u32, pixels: &[[f64; 4]]) -> Result<()> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(io(dir))?;
    }
    let mut bytes = Vec::with_capacity(16 + pixels.len() * 32);
    bytes.extend_from_slice(MAGIC);
    bytes.extend_from_slice(&width.to_le_bytes());
    bytes.extend_from_slice(&height.to_le_bytes());
    for v in pixels.iter().flatten() {
        bytes.extend_from_slice(&v.to_le_bytes());
    }
    let tmp = path.with_extension(format!("tmp{}", std::process::id()));
    std::fs::write(&tmp, &bytes).map_err(io(&tmp))?;
    std::fs::rename(&tmp, path).map_err(io(path))
}

/// Keys of out-of-core volumes, unique per call so that none is ever found in the cache.
static NEXT_UNCACHED: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(1);

/// The reference image of a scene at `width × height`: from `cache_dir` if it holds one for
/// exactly these inputs, else computed with [`render_image`] (and stored there).
#[allow(clippy::too_many_arguments)]
pub fn ground_truth(
    volume: &Volume,
    tf: &TransferFunction,
    camera: &Camera,
    width: u32,
    height: u32,
    background: [f64; 3],
    tolerance: f64,
    cache_dir: Option<&Path>,
) -> Result<GroundTruth> {
    let start = Instant::now();
    // The key hashes the voxels and the reference walks them: an out-of-core volume is read
    // into memory once for both.
    let volume = &*volume.in_memory()?;
    let key = reference_key(volume, tf, camera, width, height, background, tolerance);
    let path = cache_dir.map(|d| cache_path(d, key));
    if let Some(pixels) = path.as_deref().and_then(|p| read_cache(p, width, height)) {
        return Ok(GroundTruth { pixels, key, cached: true, seconds: start.elapsed().as_secs_f64() });
    }
    let pixels = render_image(volume, tf, camera, width, height, background, tolerance)?;
    if let Some(p) = &path {
        write_cache(p, width, height, &pixels)?;
    }
    Ok(GroundTruth { pixels, key, cached: false, seconds: start.elapsed().as_secs_f64() })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::builtin;
    use glam::DVec3;

    #[test]
    fn cache_round_trip_and_key_sensitivity() {
        let volume = builtin::marschner_lobb(6).unwrap();
        let tf = TransferFunction::constant([0.5, 0.6, 0.7], 1.5).unwrap();
        let camera =
            Camera::orbit(DVec3::ZERO, 4.0, 10.0, 20.0, DVec3::Y, Projection::Perspective { fov_y_degrees: 40.0 });
        let dir = std::env::temp_dir().join(format!("vkdvr-gt-test-{}", std::process::id()));
        let bg = [0.1, 0.0, 0.0];
        let a = ground_truth(&volume, &tf, &camera, 5, 4, bg, 1e-9, Some(&dir)).unwrap();
        assert!(!a.cached);
        let b = ground_truth(&volume, &tf, &camera, 5, 4, bg, 1e-9, Some(&dir)).unwrap();
        assert!(b.cached);
        assert_eq!(a.pixels, b.pixels);
        assert_eq!(a.key, b.key);
        let key = |w, bg: [f64; 3], tol| reference_key(&volume, &tf, &camera, w, 4, bg, tol);
        assert_ne!(key(5, bg, 1e-9), key(6, bg, 1e-9));
        assert_ne!(key(5, bg, 1e-9), key(5, [0.0; 3], 1e-9));
        assert_ne!(key(5, bg, 1e-9), key(5, bg, 1e-10));
        // A torn file is a miss, not an error.
        std::fs::write(cache_path(&dir, a.key), b"VKDVRREF short").unwrap();
        assert!(!ground_truth(&volume, &tf, &camera, 5, 4, bg, 1e-9, Some(&dir)).unwrap().cached);
        std::fs::remove_dir_all(&dir).ok();
    }

    /// Only a regular file of the size a cached image has is read: a FIFO (which would block),
    /// a link to /dev/zero (which would grow memory without bound), a directory and a file of
    /// another size are misses; the image computed then replaces a FIFO or a link.
    #[test]
    fn cache_files_are_read_only_when_regular_and_of_the_image_size() {
        let dir = std::env::temp_dir().join(format!("vkdvr-gt-bound-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let (width, height) = (3u32, 2u32);
        let expected = cache_file_bytes(width, height).unwrap();
        assert_eq!(expected, 16 + 6 * 32);
        // (2^32 - 1)^2 pixels of 32 bytes pass u64: no file can hold them.
        assert_eq!(cache_file_bytes(u32::MAX, u32::MAX), None);
        let pixels = vec![[0.25, 0.5, 0.75, 1.0]; 6];
        let file = dir.join("image.bin");
        write_cache(&file, width, height, &pixels).unwrap();
        assert_eq!(std::fs::metadata(&file).unwrap().len(), expected);
        assert_eq!(read_cache(&file, width, height), Some(pixels.clone()));
        // The same bytes asked for as another size, and a file one byte longer.
        assert_eq!(read_cache(&file, 2, 3), None);
        let mut longer = std::fs::read(&file).unwrap();
        longer.push(0);
        std::fs::write(&file, &longer).unwrap();
        assert_eq!(read_cache(&file, width, height), None);
        assert_eq!(read_cache(&dir, width, height), None);
        assert_eq!(read_cache(&dir.join("missing"), width, height), None);
        let zero = dir.join("zero.bin");
        std::os::unix::fs::symlink("/dev/zero", &zero).unwrap();
        assert_eq!(read_cache(&zero, width, height), None);

        let volume = builtin::marschner_lobb(6).unwrap();
        let tf = TransferFunction::constant([0.5, 0.6, 0.7], 1.5).unwrap();
        let camera =
            Camera::orbit(DVec3::ZERO, 4.0, 10.0, 20.0, DVec3::Y, Projection::Perspective { fov_y_degrees: 40.0 });
        let key = reference_key(&volume, &tf, &camera, width, height, [0.0; 3], 1e-9);
        let fifo = cache_path(&dir, key);
        let made = std::process::Command::new("mkfifo").arg(&fifo).status().map(|s| s.success()).unwrap_or(false);
        if made {
            assert_eq!(read_cache(&fifo, width, height), None);
            let first = ground_truth(&volume, &tf, &camera, width, height, [0.0; 3], 1e-9, Some(&dir)).unwrap();
            assert!(!first.cached);
            assert!(std::fs::metadata(&fifo).unwrap().is_file());
            let second = ground_truth(&volume, &tf, &camera, width, height, [0.0; 3], 1e-9, Some(&dir)).unwrap();
            assert!(second.cached && second.pixels == first.pixels);
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
