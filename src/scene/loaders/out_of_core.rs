//! Voxels left in their file and read box by box when a frame needs them ("out of core"), so a
//! volume larger than host memory renders: raw files and raw-encoded NRRD data (attached,
//! detached, or a list of data files).
//!
//! Reads are positioned reads (`pread`) into buffers the caller sizes, not a memory map: the
//! host keeps only what a step needs (a row of bricks while bricking, one brick per upload), the
//! page cache is the kernel's to reclaim, and a file truncated underneath gives an error instead
//! of the `SIGBUS` a mapped page past the new end would raise.

use std::fs::File;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use super::common::{decode, Endian, ScalarType};
use crate::error::{Error, Result};
use crate::scene::volume::VoxelData;

/// Whether a loader leaves the voxels in the file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum OutOfCore {
    /// Out of core when the voxels in memory would take more than half of the host memory
    /// available now (`MemAvailable`), and the file allows it; in memory otherwise.
    #[default]
    Auto,
    /// Always out of core; files that cannot be read so (compressed or text encodings) are
    /// refused, naming why.
    Always,
    /// Always in memory.
    Never,
}

impl std::str::FromStr for OutOfCore {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "auto" => Ok(Self::Auto),
            "always" => Ok(Self::Always),
            "never" => Ok(Self::Never),
            other => Err(format!("out of core `{other}`: expected auto, always or never")),
        }
    }
}

impl OutOfCore {
    /// Whether a volume of `memory_bytes` in memory stays in its file under this policy.
    pub fn reads_from_file(self, memory_bytes: u64) -> bool {
        match self {
            OutOfCore::Always => true,
            OutOfCore::Never => false,
            OutOfCore::Auto => available_host_memory().is_some_and(|available| memory_bytes > available / 2),
        }
    }
}

/// The host memory available to new allocations (`MemAvailable` of `/proc/meminfo`), where the
/// system says.
pub fn available_host_memory() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    kib.checked_mul(1024)
}

/// One file's share of the voxels: `voxels` values from byte `offset`.
#[derive(Debug)]
struct Segment {
    path: PathBuf,
    file: File,
    offset: u64,
    voxels: u64,
}

/// Voxels of a `dims` grid (x fastest) stored in one or more files, read on demand. Axes may be
/// read reversed ([`VoxelFile::reverse`]), so a flipped grid is made right-handed without
/// rewriting the file.
#[derive(Debug, Clone)]
pub struct VoxelFile {
    segments: Arc<Vec<Segment>>,
    scalar_type: ScalarType,
    endian: Endian,
    dims: [u32; 3],
    reversed: [bool; 3],
}

/// Largest read a scan of the whole file makes at once.
const SCAN_CHUNK_BYTES: u64 = 32 << 20;

impl VoxelFile {
    /// The voxels of `dims` (x fastest) of `scalar_type` in `endian` order, split over
    /// `files` (path, first byte), each holding the same number of voxels. Each file's length
    /// must cover its share.
    pub(crate) fn open(
        files: &[(PathBuf, u64)],
        dims: [u32; 3],
        scalar_type: ScalarType,
        endian: Endian,
    ) -> std::result::Result<Self, String> {
        let total: u64 = dims.iter().map(|&d| d as u64).product();
        let count = files.len().max(1) as u64;
        let per_file = total / count;
        let size = scalar_type.size_bytes() as u64;
        let mut segments = Vec::with_capacity(files.len());
        for (path, offset) in files {
            let file = File::open(path).map_err(|e| format!("{} cannot be opened: {e}", path.display()))?;
            let len = file.metadata().map_err(|e| format!("{}: cannot read its size: {e}", path.display()))?.len();
            let needed = offset.saturating_add(per_file * size);
            if len < needed {
                return Err(format!(
                    "truncated: {} holds {len} bytes, but {per_file} {scalar_type} voxels from byte {offset} need {needed}",
                    path.display()
                ));
            }
            segments.push(Segment { path: path.clone(), file, offset: *offset, voxels: per_file });
        }
        if segments.is_empty() || per_file * count != total {
            return Err(format!("{total} voxels do not split evenly over {} data file(s)", files.len()));
        }
        Ok(Self { segments: Arc::new(segments), scalar_type, endian, dims, reversed: [false; 3] })
    }

    /// The file holding the first voxels (for messages).
    pub fn path(&self) -> &Path {
        &self.segments[0].path
    }

    /// The scalar type in the file.
    pub fn scalar_type(&self) -> ScalarType {
        self.scalar_type
    }

    /// Reads axis `axis` the other way from now on.
    pub(crate) fn reverse(&mut self, axis: usize) {
        self.reversed[axis] = !self.reversed[axis];
    }

    /// The voxels of the box of `size` from `origin` (volume coordinates, x fastest), in memory.
    /// The box must lie inside the grid.
    pub fn read_box(&self, origin: [u32; 3], size: [u32; 3]) -> Result<VoxelData> {
        let [nx, ny, nz] = self.dims.map(|d| d as u64);
        if (0..3).any(|a| origin[a] as u64 + size[a] as u64 > self.dims[a] as u64) || size.contains(&0) {
            return Err(Error::InvalidSettings(format!(
                "reading voxels {origin:?} + {size:?} outside the {}x{}x{} grid of {}",
                nx,
                ny,
                nz,
                self.path().display()
            )));
        }
        let element = self.scalar_type.size_bytes();
        let [sx, sy, sz] = size.map(|s| s as u64);
        let bytes = usize::try_from(sx * sy * sz * element as u64)
            .map_err(|_| Error::InvalidSettings(format!("a box of {sx}x{sy}x{sz} voxels does not fit in memory")))?;
        let mut buf = Vec::new();
        buf.try_reserve_exact(bytes).map_err(|_| Error::TooLarge {
            what: format!("voxels of {}", self.path().display()),
            asked: format!("{bytes} bytes in host memory"),
            limit: "the memory the host could allocate".into(),
        })?;
        buf.resize(bytes, 0);
        // The file coordinate of volume coordinate c along an axis of n voxels.
        let file_at = |axis: usize, c: u64, n: u64| if self.reversed[axis] { n - 1 - c } else { c };
        let [x0, y0, z0] = origin.map(|c| c as u64);
        let file_x0 = if self.reversed[0] { nx - x0 - sx } else { x0 };
        let row_bytes = (sx as usize) * element;
        // Whole planes in file order come in one read each.
        let plane_read = sx == nx && !self.reversed[0] && !self.reversed[1];
        let mut at = 0usize;
        for z in z0..z0 + sz {
            let fz = file_at(2, z, nz);
            if plane_read {
                let first = nx * (y0 + ny * fz);
                let len = row_bytes * sy as usize;
                self.read_voxels(first, &mut buf[at..at + len])?;
                at += len;
                continue;
            }
            for y in y0..y0 + sy {
                let first = file_x0 + nx * (file_at(1, y, ny) + ny * fz);
                let row = &mut buf[at..at + row_bytes];
                self.read_voxels(first, row)?;
                if self.reversed[0] {
                    reverse_elements(row, element);
                }
                at += row_bytes;
            }
        }
        let (data, _) = decode(buf, self.scalar_type, self.endian, size)
            .map_err(|problem| Error::VolumeFile { path: self.path().to_path_buf(), problem })?;
        Ok(data)
    }

    /// Calls `visit` with consecutive runs of whole planes (z from 0), each at most
    /// [`SCAN_CHUNK_BYTES`] (one plane at least), in memory one at a time.
    pub fn scan_planes(&self, mut visit: impl FnMut(u32, &VoxelData) -> Result<()>) -> Result<()> {
        let [nx, ny, nz] = self.dims;
        let plane = nx as u64 * ny as u64 * self.scalar_type.size_bytes() as u64;
        let step = (SCAN_CHUNK_BYTES / plane.max(1)).clamp(1, nz as u64) as u32;
        let mut z = 0;
        while z < nz {
            let n = step.min(nz - z);
            let planes = self.read_box([0, 0, z], [nx, ny, n])?;
            visit(z, &planes)?;
            z += n;
        }
        Ok(())
    }

    /// Reads the bytes of consecutive voxels from voxel `first` (file order) into `out`.
    fn read_voxels(&self, first: u64, out: &mut [u8]) -> Result<()> {
        let element = self.scalar_type.size_bytes() as u64;
        let mut voxel = first;
        let mut done = 0usize;
        let mut start = 0u64;
        for segment in self.segments.iter() {
            let end = start + segment.voxels;
            if done < out.len() && voxel < end {
                let take = ((end - voxel) as usize * element as usize).min(out.len() - done);
                let offset = segment.offset + (voxel - start) * element;
                read_exact_at(&segment.file, &mut out[done..done + take], offset).map_err(|e| Error::VolumeFile {
                    path: segment.path.clone(),
                    problem: format!("reading {take} bytes of voxels at byte {offset} failed: {e}"),
                })?;
                done += take;
                voxel += (take as u64) / element;
            }
            start = end;
        }
        if done < out.len() {
            return Err(Error::VolumeFile {
                path: self.path().to_path_buf(),
                problem: format!("voxel {voxel} is beyond the data files"),
            });
        }
        Ok(())
    }
}

/// Reverses the order of `element`-byte values in `bytes`.
fn reverse_elements(bytes: &mut [u8], element: usize) {
    let n = bytes.len() / element;
    for i in 0..n / 2 {
        let (low, high) = bytes.split_at_mut((n - 1 - i) * element);
        low[i * element..(i + 1) * element].swap_with_slice(&mut high[..element]);
    }
}

#[cfg(unix)]
fn read_exact_at(file: &File, buf: &mut [u8], offset: u64) -> std::io::Result<()> {
    std::os::unix::fs::FileExt::read_exact_at(file, buf, offset)
}

#[cfg(windows)]
fn read_exact_at(file: &File, mut buf: &mut [u8], mut offset: u64) -> std::io::Result<()> {
    use std::os::windows::fs::FileExt;
    while !buf.is_empty() {
        match file.seek_read(buf, offset)? {
            0 => return Err(std::io::ErrorKind::UnexpectedEof.into()),
            n => {
                buf = &mut buf[n..];
                offset += n as u64;
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn boxes_read_from_the_file_equal_the_same_boxes_in_memory_in_every_orientation() {
        let dir = std::env::temp_dir().join(format!("vkdvr-ooc-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let dims = [5u32, 4, 3];
        let values: Vec<u16> = (0..60).map(|i| i * 7 + 1).collect();
        let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_be_bytes()).collect();
        // Two data files of 30 voxels each, the first after a 3-byte header.
        let (a, b) = (dir.join("a.raw"), dir.join("b.raw"));
        std::fs::write(&a, [&[9u8, 9, 9][..], &bytes[..60]].concat()).unwrap();
        std::fs::write(&b, &bytes[60..]).unwrap();
        let mut file =
            VoxelFile::open(&[(a.clone(), 3), (b.clone(), 0)], dims, ScalarType::UInt16, Endian::Big).unwrap();
        let value = |x: u32, y: u32, z: u32, rev: [bool; 3]| {
            let c = [x, y, z];
            let f: Vec<u32> = (0..3).map(|i| if rev[i] { dims[i] - 1 - c[i] } else { c[i] }).collect();
            values[(f[0] + 5 * (f[1] + 4 * f[2])) as usize]
        };
        for rev in [[false; 3], [true, false, false], [false, true, true], [true, true, true]] {
            for (axis, &r) in rev.iter().enumerate() {
                if r != file.reversed[axis] {
                    file.reverse(axis);
                }
            }
            for (origin, size) in [([0, 0, 0], [5, 4, 3]), ([1, 2, 1], [3, 2, 2]), ([0, 1, 0], [5, 2, 3])] {
                let VoxelData::U16(got) = file.read_box(origin, size).unwrap() else { panic!("u16") };
                let mut expected = Vec::new();
                for z in origin[2]..origin[2] + size[2] {
                    for y in origin[1]..origin[1] + size[1] {
                        for x in origin[0]..origin[0] + size[0] {
                            expected.push(value(x, y, z, rev));
                        }
                    }
                }
                assert_eq!(got, expected, "box {origin:?} {size:?}, reversed {rev:?}");
            }
        }
        assert!(file.read_box([4, 0, 0], [2, 1, 1]).is_err());
        // A data file shorter than its share is refused when opened.
        std::fs::write(&b, &bytes[60..100]).unwrap();
        let err = VoxelFile::open(&[(a, 3), (b, 0)], dims, ScalarType::UInt16, Endian::Big).unwrap_err();
        assert!(err.contains("truncated"), "{err}");
        std::fs::remove_dir_all(&dir).ok();
    }
}
