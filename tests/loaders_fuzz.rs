//! A deterministic stand-in for the cargo-fuzz targets in fuzz/: each header parser (DICOM's
//! on pydicom's MR_small, native and deflated, VTI's on files VTK wrote), and each full loader through a file, runs on thousands of mutated
//! inputs from a fixed-seed PRNG. Nothing may panic, and whatever loads must be a consistent
//! volume.

use std::io::Write;

use vkdvr::scene::loaders::{
    self, parse_dicom_header, parse_metaimage_header, parse_nifti_header, parse_nrrd_header, parse_vti_header,
};
use vkdvr::scene::volume::MAX_VOXELS;

/// xorshift64*: small, fast, and the same sequence everywhere.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }

    fn below(&mut self, n: usize) -> usize {
        if n == 0 {
            0
        } else {
            (self.next() % n as u64) as usize
        }
    }
}

const INTERESTING: &[&str] = &[
    "0",
    "-1",
    "1",
    "2",
    "4",
    "-0",
    "65536",
    "65537",
    "100000",
    "4294967296",
    "18446744073709551616",
    "99999999999999999999999",
    "nan",
    "inf",
    "-inf",
    "1e308",
    "-1e-308",
    "0.5",
    "",
    "LIST",
    "LOCAL",
    "none",
    "(1,0,0)",
    "(0.7,0.7,0)",
    "%d",
    "True",
    "gzip",
    "ascii",
    "hex",
    "big",
];

/// One mutation of `seed`: byte edits, spliced tokens, deleted or repeated ranges, truncation.
fn mutate(rng: &mut Rng, seed: &[u8]) -> Vec<u8> {
    let mut data = seed.to_vec();
    for _ in 0..1 + rng.below(4) {
        let len = data.len();
        match rng.below(8) {
            0 if len > 0 => {
                let i = rng.below(len);
                data[i] = rng.next() as u8;
            }
            1 if len > 0 => {
                let i = rng.below(len);
                data[i] ^= 1 << rng.below(8);
            }
            2 => {
                let i = rng.below(len + 1);
                let token = INTERESTING[rng.below(INTERESTING.len())].as_bytes();
                data.splice(i..i, token.iter().copied());
            }
            3 if len > 0 => {
                // Replace a run of digits (a header number) with an interesting token.
                let start = rng.below(len);
                if let Some(off) = data[start..].iter().position(|b| b.is_ascii_digit()) {
                    let a = start + off;
                    let b = a + data[a..].iter().take_while(|b| b.is_ascii_digit() || **b == b'.').count();
                    let token = INTERESTING[rng.below(INTERESTING.len())].as_bytes();
                    data.splice(a..b, token.iter().copied());
                }
            }
            4 if len > 0 => {
                let a = rng.below(len);
                let b = (a + rng.below(64)).min(len);
                data.drain(a..b);
            }
            5 if len > 0 => {
                // Repeat a range (duplicate header lines).
                let a = rng.below(len);
                let b = (a + rng.below(48)).min(len);
                let copy = data[a..b].to_vec();
                data.splice(a..a, copy);
            }
            6 => {
                let keep = rng.below(len + 1);
                data.truncate(keep);
            }
            _ => {
                let i = rng.below(len + 1);
                let noise: Vec<u8> = (0..rng.below(16)).map(|_| rng.next() as u8).collect();
                data.splice(i..i, noise);
            }
        }
    }
    data
}

fn nrrd_seed() -> Vec<u8> {
    let mut s = b"NRRD0005\n# comment\ntype: short\ndimension: 3\nsizes: 3 2 2\nendian: big\nencoding: raw\n\
                  space: left-posterior-superior\nspace directions: (0.5,0,0) (0,-0.5,0) (0,0,2)\nbyte skip: 0\n\
                  kinds: domain domain domain\nk:=v\n\n"
        .to_vec();
    s.extend((0..24u8).map(|i| i.wrapping_mul(37)));
    s
}

fn nrrd_gzip_seed() -> Vec<u8> {
    let mut s =
        b"NRRD0004\ntype: float\ndimension: 3\nsizes: 2 2 1\nendian: little\nencoding: gzip\nspacings: 1 1 1\n\n"
            .to_vec();
    let mut e = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::default());
    for v in [1.0f32, -2.0, 3.5, 0.0] {
        e.write_all(&v.to_le_bytes()).expect("gzip");
    }
    s.extend(e.finish().expect("gzip"));
    s
}

fn metaimage_seed() -> Vec<u8> {
    let mut s = b"ObjectType = Image\nNDims = 3\nDimSize = 3 2 2\nElementType = MET_USHORT\nElementSpacing = 1 0.5 2\n\
                  BinaryDataByteOrderMSB = False\nTransformMatrix = 1 0 0 0 -1 0 0 0 1\nHeaderSize = 0\n\
                  ElementDataFile = LOCAL\n"
        .to_vec();
    s.extend((0..24u8).map(|i| i.wrapping_mul(11)));
    s
}

fn nifti_seed(big: bool) -> Vec<u8> {
    let mut h = vec![0u8; 352];
    let mut put = |at: usize, le: &[u8]| {
        let mut b = le.to_vec();
        if big {
            b.reverse();
        }
        h[at..at + b.len()].copy_from_slice(&b);
    };
    put(0, &348i32.to_le_bytes());
    for (i, d) in [3i16, 3, 2, 2, 1, 1, 1, 1].iter().enumerate() {
        put(40 + 2 * i, &d.to_le_bytes());
    }
    put(70, &4i16.to_le_bytes());
    put(72, &16i16.to_le_bytes());
    for (i, p) in [1.0f32, 0.5, 1.0, 2.0].iter().enumerate() {
        put(76 + 4 * i, &p.to_le_bytes());
    }
    put(108, &352f32.to_le_bytes());
    put(112, &2f32.to_le_bytes());
    put(252, &1i16.to_le_bytes());
    put(254, &1i16.to_le_bytes());
    put(264, &1f32.to_le_bytes());
    for (i, v) in [0.5f32, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 2.0, 0.0].iter().enumerate() {
        put(280 + 4 * i, &v.to_le_bytes());
    }
    h[344..348].copy_from_slice(b"n+1\0");
    h.extend((0..24u8).map(|i| i.wrapping_mul(13)));
    h
}

/// A file VTK wrote (tests/data/vti).
fn vti_seed(name: &str) -> Vec<u8> {
    let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/vti").join(name);
    std::fs::read(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// A real DICOM file (pydicom's MR_small, tests/data/dicom) in one of its encodings: native,
/// deflated, RLE or JPEG.
fn dicom_seed(name: &str) -> Vec<u8> {
    let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/dicom").join(name);
    std::fs::read(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

#[test]
fn header_parsers_never_panic() {
    let mut rng = Rng(0x5eed_1234_abcd_0001);
    let seeds: [(&str, Vec<u8>); 10] = [
        ("nrrd", nrrd_seed()),
        ("nrrd-gzip", nrrd_gzip_seed()),
        ("metaimage", metaimage_seed()),
        ("nifti-le", nifti_seed(false)),
        ("nifti-be", nifti_seed(true)),
        ("dicom-implicit", dicom_seed("MR_small_implicit.dcm")),
        ("dicom-be", dicom_seed("MR_small_bigendian.dcm")),
        ("dicom-deflate", dicom_seed("MR_small_deflate.dcm")),
        ("vti-ascii", vti_seed("ascii_float32.vti")),
        ("vti-zlib", vti_seed("appended_zlib_blocks_uint16.vti")),
    ];
    let mut accepted = [0usize; 10];
    for (k, (name, seed)) in seeds.iter().enumerate() {
        assert!(
            match *name {
                "metaimage" => parse_metaimage_header(seed).is_ok(),
                n if n.starts_with("nifti") => parse_nifti_header(seed).is_ok(),
                n if n.starts_with("dicom") => matches!(parse_dicom_header(seed), Ok(Some(_))),
                n if n.starts_with("vti") => parse_vti_header(seed).is_ok(),
                _ => parse_nrrd_header(seed).is_ok(),
            },
            "the {name} seed must parse"
        );
        for _ in 0..4000 {
            let input = mutate(&mut rng, seed);
            // Every parser sees every input: a parser must survive the others' formats too.
            let results = [
                parse_nrrd_header(&input).map(|h| h.dims),
                parse_metaimage_header(&input).map(|h| h.dims),
                parse_nifti_header(&input).map(|h| h.dims),
            ];
            for dims in results.into_iter().flatten() {
                assert!(dims.iter().all(|&d| d > 0));
                assert!(dims.iter().map(|&d| d as u64).product::<u64>() <= MAX_VOXELS);
                accepted[k] += 1;
            }
            if let Ok(h) = parse_vti_header(&input) {
                assert!(h.dims.iter().all(|&d| d > 0));
                assert!(h.dims.iter().map(|&d| d as u64).product::<u64>() <= MAX_VOXELS);
                assert!(h.spacing.iter().all(|s| s.is_finite() && *s > 0.0));
                accepted[k] += 1;
            }
            if let Ok(Some(h)) = parse_dicom_header(&input) {
                assert!(h.rows > 0 && h.columns > 0 && matches!(h.bits_allocated, 8 | 16));
                accepted[k] += 1;
            }
        }
    }
    // The mutations are mild enough that some inputs still parse (the search is not trivial).
    assert!(accepted.iter().all(|&n| n > 100), "{accepted:?}");
}

#[test]
fn loaders_never_panic_on_mutated_files() {
    let dir = std::env::temp_dir().join(format!("vkdvr-loaders-fuzz-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let mut rng = Rng(0x5eed_1234_abcd_0002);
    let seeds: [(&str, Vec<u8>); 18] = [
        ("m.nrrd", nrrd_seed()),
        ("g.nrrd", nrrd_gzip_seed()),
        ("m.mha", metaimage_seed()),
        ("m.nii", nifti_seed(false)),
        ("b.nii", nifti_seed(true)),
        ("e.dcm", dicom_seed("MR_small.dcm")),
        ("b.dcm", dicom_seed("MR_small_bigendian.dcm")),
        ("d.dcm", dicom_seed("MR_small_deflate.dcm")),
        ("r.dcm", dicom_seed("CT_small_RLE.dcm")),
        ("j.dcm", dicom_seed("MR_small_jpeg_lossless.dcm")),
        ("p.dcm", dicom_seed("MR_small_8bit_jpeg_baseline.dcm")),
        ("l.dcm", dicom_seed("MR_small_jpeg_ls_lossless.dcm")),
        ("n.dcm", dicom_seed("jls_noise12_near2.dcm")),
        ("k.dcm", dicom_seed("MR_small_jp2klossless.dcm")),
        ("a.vti", vti_seed("ascii_uint8.vti")),
        ("i.vti", vti_seed("binary_zlib_float32.vti")),
        ("r.vti", vti_seed("two_arrays_active_second.vti")),
        ("z.vti", vti_seed("appended_base64_zlib_uint8.vti")),
    ];
    let mut loaded = 0;
    for (name, seed) in &seeds {
        let path = dir.join(name);
        std::fs::write(&path, seed).expect("write");
        loaders::load(&path).unwrap_or_else(|e| panic!("seed {name}: {e}"));
        for i in 0..400 {
            // A new file each time: truncating and rewriting one file makes ext4 flush it on
            // close (auto_da_alloc), which costs milliseconds per case.
            let path = dir.join(format!("{i}{name}"));
            std::fs::write(&path, mutate(&mut rng, seed)).expect("write");
            let result = loaders::load(&path);
            let _ = std::fs::remove_file(&path);
            if let Ok(v) = result {
                assert_eq!(v.data().unwrap().len() as u64, v.voxel_count());
                assert!(v.spacing().iter().all(|s| s.is_finite() && *s > 0.0));
                loaded += 1;
            }
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
    assert!(loaded > 50, "{loaded}");
}

#[test]
fn transfer_function_parser_never_panics() {
    let mut rng = Rng(0x5eed_1234_abcd_0003);
    let seeds = [
        br#"[[0, 0,0,0, 0], [25, 0,0,0, 0], [45, 0.85,0.55,0.45, 0.04], [255, 1,1,1, 1]]"#.to_vec(),
        br#"{"unit_distance": 2, "points": [[-1024, 0,0,0, 0], [3071, 1,1,1, 0.9]]}"#.to_vec(),
        br#"{"extinction": [[0, 1,0,0, 2], [1, 1,0,0, "inf"]]}"#.to_vec(),
        br#"[{"Name": "p", "ColorSpace": "RGB", "RGBPoints": [-1000, 0,0,0, 0, 1,0.5,0, 1000, 1,1,1],
             "Points": [-1000, 0, 0.5, 0, 200, 0.5, 0.5, 0, 1000, 1, 0.5, 0]}]"#
            .to_vec(),
    ];
    for seed in &seeds {
        for _ in 0..3000 {
            let input = mutate(&mut rng, seed);
            if let Ok(text) = std::str::from_utf8(&input) {
                if let Ok(tf) = loaders::parse_transfer_function(text) {
                    let (lo, hi) = tf.domain();
                    for i in 0..=8 {
                        assert!(!tf.extinction_at(lo + (hi - lo) * i as f64 / 8.0).is_nan());
                    }
                }
            }
        }
    }
}

/// The JPEG-LS codestream inside a DICOM file: from its SOI to its EOI.
fn jpeg_ls_stream(name: &str) -> Vec<u8> {
    let file = dicom_seed(name);
    let start = file.windows(4).position(|w| w == [0xFF, 0xD8, 0xFF, 0xF7] || w == [0xFF, 0xD8, 0xFF, 0xF8]);
    let start = start.unwrap_or_else(|| panic!("{name}: no JPEG-LS stream"));
    let end = file.windows(2).rposition(|w| w == [0xFF, 0xD9]).expect("EOI") + 2;
    file[start..end].to_vec()
}

/// The JPEG-LS decoder (hand-written, so fuzzed hardest) on thousands of mutated codestreams
/// of each coding: lossless and near-lossless, 8, 12 and 16 bits, long runs and one column.
/// Never a panic (overflow checks are on in tests); an accepted stream decodes to exactly the
/// frame's samples, each within its precision.
#[test]
fn jpeg_ls_decoder_never_panics_on_mutated_streams() {
    use vkdvr::scene::loaders::jpeg_ls;
    let mut rng = Rng(0x5eed_1234_abcd_0003);
    let mut decoded = 0usize;
    for name in [
        "MR_small_jpeg_ls_lossless.dcm",
        "CT_small_jpeg_ls_near3.dcm",
        "jls_noise12.dcm",
        "jls_runs8_near2.dcm",
        "jls_column16.dcm",
        "JPEGLSNearLossless_16.dcm",
    ] {
        let seed = jpeg_ls_stream(name);
        let size = |s: &[u8]| (u16::from_be_bytes([s[7], s[8]]) as u32, u16::from_be_bytes([s[5], s[6]]) as u32);
        let at = seed.windows(2).position(|w| w == [0xFF, 0xF7]).expect("SOF55");
        let (columns, rows) = size(&seed[at..]);
        let image = jpeg_ls::decode(&seed, (columns, rows)).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(image.samples.len(), (columns * rows) as usize);
        for _ in 0..2500 {
            let input = mutate(&mut rng, &seed);
            if let Ok(image) = jpeg_ls::decode(&input, (columns, rows)) {
                assert_eq!((image.width, image.height), (columns, rows));
                assert_eq!(image.samples.len(), (columns * rows) as usize);
                assert!(image.samples.iter().all(|&v| (v as u32) < 1 << image.precision));
                decoded += 1;
            }
        }
    }
    // Edits in the scan's entropy-coded bytes mostly still decode (to other values).
    assert!(decoded > 500, "{decoded}");
}

/// OpenJPEG through vkdvr's stream callbacks on mutated JPEG 2000 codestreams (lossless and
/// lossy): never a panic or a crash; an accepted stream decodes to exactly the frame's samples.
#[test]
fn jpeg_2000_decoder_never_fails_badly_on_mutated_streams() {
    use vkdvr::scene::loaders::jpeg2000;
    let mut rng = Rng(0x5eed_1234_abcd_0004);
    let mut decoded = 0usize;
    for (name, size) in [("MR_small_jp2klossless.dcm", (64, 64)), ("CT_small_j2k_lossy.dcm", (128, 128))] {
        let file = dicom_seed(name);
        let start = file.windows(4).position(|w| w == [0xFF, 0x4F, 0xFF, 0x51]).expect("SOC, SIZ");
        let end = file.windows(2).rposition(|w| w == [0xFF, 0xD9]).expect("EOC") + 2;
        let seed = &file[start..end];
        jpeg2000::decode(seed, size).unwrap_or_else(|e| panic!("{name}: {e}"));
        for _ in 0..600 {
            if let Ok(image) = jpeg2000::decode(&mutate(&mut rng, seed), size) {
                assert_eq!((image.width, image.height), size);
                assert_eq!(image.samples.len(), (size.0 * size.1) as usize);
                decoded += 1;
            }
        }
    }
    assert!(decoded > 100, "{decoded}");
}
