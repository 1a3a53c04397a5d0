//! VTK XML image data written by VTK itself (tests/data/vti/make_vti.py, with the values it
//! wrote in expected.json): every format, encoding, byte order and several types read back.

use std::path::Path;

use vkdvr::scene::loaders::{self, Encoding, Endian, FileFormat, ScalarType, VtiFormat};

fn dir() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/vti")
}

#[test]
fn files_vtk_wrote_load_as_written() {
    let expected: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir().join("expected.json")).expect("expected.json"))
            .expect("json");
    let cases = expected.as_object().expect("object");
    assert!(cases.len() >= 15, "{}", cases.len());
    let mut formats = std::collections::BTreeSet::new();
    for (name, want) in cases {
        let (v, info) = loaders::load_with_info(dir().join(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
        let nums = |key: &str| -> Vec<f64> {
            want[key].as_array().unwrap_or_else(|| panic!("{key}")).iter().map(|x| x.as_f64().unwrap()).collect()
        };
        let dims: Vec<u32> = nums("dims").iter().map(|&d| d as u32).collect();
        assert_eq!(v.dims().to_vec(), dims, "{name}");
        assert_eq!(v.spacing().to_vec(), nums("spacing"), "{name}");
        let ty: ScalarType = want["type"].as_str().unwrap().parse().unwrap();
        assert_eq!(info.original_type, ty, "{name}");
        assert_eq!(v.voxel_type(), ty.stored_type(), "{name}");
        let values = nums("values");
        assert_eq!(values.len() as u64, v.voxel_count(), "{name}");
        for (i, &w) in values.iter().enumerate() {
            // The type policy: exact types stay, the others become the nearest f32. Every value
            // in memory is an f32 or narrower, so the reference is rounded to f32 too (which also
            // absorbs serde_json's last-digit rounding of the f64 text).
            let want = w as f32 as f64;
            assert_eq!(
                v.data().unwrap().get(i).to_bits(),
                want.to_bits(),
                "{name} voxel {i}: {} vs {want}",
                v.data().unwrap().get(i)
            );
        }
        // Placed in VTK's world: point (i, j, k) of the extent at Origin + (i, j, k) · Spacing.
        let origin = nums("origin");
        let spacing = nums("spacing");
        let header = loaders::parse_vti_header(&std::fs::read(dir().join(name)).unwrap()).unwrap();
        let first: Vec<f64> = (0..3).map(|a| origin[a] + header.extent_start[a] as f64 * spacing[a]).collect();
        let p = v.placement();
        assert_eq!(p.axes, vkdvr::glam::DMat3::IDENTITY, "{name}");
        assert_eq!(p.origin, Some(vkdvr::glam::DVec3::new(first[0], first[1], first[2])), "{name}");
        let FileFormat::VtkImageData { format } = info.format else { panic!("{name}: {:?}", info.format) };
        formats.insert(format!("{format}"));
        let compressed = name.contains("zlib");
        assert_eq!(info.encoding == Encoding::Zlib, compressed, "{name}");
        if name.contains("bigendian") {
            assert_eq!(info.endian, Some(Endian::Big), "{name}");
        }
        if name.starts_with("ascii") {
            assert_eq!((format, info.encoding), (VtiFormat::Ascii, Encoding::Ascii), "{name}");
        }
        if name.starts_with("two_arrays") {
            assert!(
                info.notes.iter().any(|n| n.contains("`density` was read (the active Scalars)")),
                "{:?}",
                info.notes
            );
        }
        assert!(info.to_string().contains("VTK XML image data"), "{name}");
    }
    assert_eq!(formats.len(), 4, "{formats:?}");
}

#[test]
fn edited_files_are_refused_with_the_reason() {
    let tmp = std::env::temp_dir().join(format!("vkdvr-vti-{}", std::process::id()));
    std::fs::create_dir_all(&tmp).unwrap();
    let read = |name: &str| std::fs::read(dir().join(name)).unwrap();
    let edit = |bytes: &[u8], from: &str, to: &str| -> Vec<u8> {
        let at = bytes.windows(from.len()).position(|w| w == from.as_bytes()).unwrap_or_else(|| panic!("{from}"));
        [&bytes[..at], to.as_bytes(), &bytes[at + from.len()..]].concat()
    };
    let zlib = read("appended_zlib_int16.vti");
    let ascii = read("ascii_uint8.vti");
    let binary = read("binary_int16.vti");
    let cases: Vec<(Vec<u8>, &str)> = vec![
        (
            edit(&zlib, "vtkZLibDataCompressor", "vtkLZ4DataCompressor"),
            "compressor `vtkLZ4DataCompressor` is not supported",
        ),
        (edit(&ascii, "type=\"UInt8\"", "type=\"Bit\""), "DataArray type `Bit` is not supported"),
        (edit(&ascii, "Spacing=\"0.5 0.75 2\"", "Spacing=\"0.5 0 2\""), "spacing along axis 1 is 0"),
        (
            edit(&ascii, "Direction=\"1 0 0 0 1 0 0 0 1\"", "Direction=\"1 0.1 0 0 1 0 0 0 1\""),
            "sheared grids are not supported",
        ),
        (edit(&ascii, "format=\"ascii\"", "format=\"ascii\" NumberOfComponents=\"3\""), "NumberOfComponents 3"),
        (edit(&ascii, "0 255 193", "0 255"), "truncated: expected 24 values, found 23"),
        (edit(&ascii, "0 255 193", "0 256 193"), "value 1 `256` is not a valid uint8"),
        (
            edit(&ascii, "<Piece Extent=\"2 5 0 2 1 2\">", "<Piece Extent=\"2 4 0 2 1 2\">"),
            "partial pieces are not supported",
        ),
        (
            edit(
                &edit(&ascii, "WholeExtent=\"2 5 0 2 1 2\"", "WholeExtent=\"5 2 0 2 1 2\""),
                "<Piece Extent=\"2 5 0 2 1 2\">",
                "<Piece Extent=\"5 2 0 2 1 2\">",
            ),
            "axis 0 runs from 5 to 2",
        ),
        (edit(&ascii, "type=\"ImageData\"", "type=\"PolyData\""), "VTKFile type `PolyData` is not ImageData"),
        (edit(&ascii, "</DataArray>", "</DataArra>"), "</DataArra> closes <DataArray>"),
        (edit(&binary, "MAAAAA", "MQAAAA"), "the data header gives 49 bytes, the extent and type need 48"),
        (edit(&binary, "MAAAAACA", "MAAAAAC*"), "`*` at character"),
        (edit(&zlib, "byte_order=\"LittleEndian\"", "byte_order=\"BigEndian\""), "blocks"),
        (zlib[..zlib.len() - 40].to_vec(), "truncated"),
    ];
    for (i, (bytes, want)) in cases.iter().enumerate() {
        let p = tmp.join(format!("case{i}.vti"));
        std::fs::write(&p, bytes).unwrap();
        match loaders::load(&p) {
            Err(vkdvr::Error::VolumeFile { path, problem }) => {
                assert_eq!(path, p);
                assert!(problem.contains(want), "case {i}: `{problem}` does not mention `{want}`");
            }
            Err(other) => panic!("case {i}: {other}"),
            Ok(v) => panic!("case {i} loaded {:?}", v.dims()),
        }
    }
    let _ = std::fs::remove_dir_all(&tmp);
}

#[test]
fn scene_files_load_vti_volumes() {
    let file = dir().join("appended_zlib_int16.vti");
    let text = format!(
        "[volume]\nfile = \"{}\"\n[transfer_function]\ncolor = [[-32768, 0,0,0], [32767, 1,1,1]]\n\
         opacity = [[-32768, 0], [32767, 0.5]]\n",
        file.display()
    );
    let scene = vkdvr::scene::Scene::parse(&text, "t", Path::new("."), Path::new("t.toml")).unwrap();
    assert_eq!((scene.volume.dims(), scene.volume.spacing()), ([4, 3, 2], [0.5, 0.75, 2.0]));
    assert_eq!(scene.volume.value_range(), (-32768.0, 32767.0));
}
