//! The command line, end to end: the README's first command, scene files, errors.

use std::process::Command;

/// Runs the binary with the validation layer required. Every command that renders reports
/// `validation: E error(s), W warning(s)` on stderr; any non-zero count fails the test.
fn vkdvr(args: &[&str]) -> std::process::Output {
    let out = Command::new(env!("CARGO_BIN_EXE_vkdvr"))
        .args(args)
        .env("VKDVR_VALIDATION", "required")
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("the binary runs");
    let stderr = String::from_utf8_lossy(&out.stderr);
    for line in stderr.lines().filter(|l| l.starts_with("validation:")) {
        assert_eq!(line, "validation: 0 error(s), 0 warning(s)", "{args:?}:\n{stderr}");
    }
    out
}

fn temp_path(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("vkdvr-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

#[test]
fn demo_renders_and_reports_timings() {
    let out_png = temp_path("demo.png");
    let out = vkdvr(&["--json", "demo", "-o", out_png.to_str().unwrap()]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(stderr.contains("validation: 0 error(s), 0 warning(s)"), "{stderr}");
    let summary: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(summary["samples"].as_u64().unwrap() > 1_000_000);
    assert!(summary["wall_ms"].as_f64().unwrap() > 0.0);
    assert!(summary["gpu_ns"].as_u64().is_some());
    assert_eq!(summary["width"], 512);
    let img = image::open(&out_png).unwrap().to_rgb8();
    assert_eq!(img.dimensions(), (512, 512));
    // The centre of the demo is bright; the corner is background.
    let centre = img.get_pixel(256, 256);
    let corner = img.get_pixel(2, 2);
    assert!(centre[0] > 150, "{centre:?}");
    assert!(corner[0] < 20, "{corner:?}");
}

#[test]
fn render_scene_file_with_overrides_and_exr() {
    let out_exr = temp_path("ml.exr");
    let out = vkdvr(&[
        "render",
        "scenes/marschner-lobb.toml",
        "-o",
        out_exr.to_str().unwrap(),
        "--width",
        "40",
        "--height",
        "30",
        "--transfer",
        "staged",
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("40x30") && text.contains("GPU time"), "{text}");
    let img = image::open(&out_exr).unwrap().to_rgba32f();
    assert_eq!(img.dimensions(), (40, 30));
    assert!(img.pixels().all(|p| p.0.iter().all(|c| c.is_finite())));
    assert!(img.pixels().any(|p| p.0[3] > 0.1), "alpha holds 1 − T");
}

#[test]
fn bad_scene_files_are_clear_errors() {
    let bad = temp_path("bad.toml");
    std::fs::write(&bad, "[volume]\nbuiltin = \"constant\"\n[transfer_function]\nopacity = [[0, 1, 1, 1, 2.0]]\n")
        .unwrap();
    let out = vkdvr(&["render", bad.to_str().unwrap()]);
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("bad.toml") && stderr.contains("opacity 2 is outside [0, 1]"), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    let missing = vkdvr(&["render", "no/such/scene.toml"]);
    assert!(!missing.status.success());
    assert!(String::from_utf8_lossy(&missing.stderr).contains("no/such/scene.toml"));
}

/// Scene and transfer-function files are read only when they are regular files of a sane size:
/// `/dev/zero` would grow memory without bound and a FIFO with no writer would block forever.
#[cfg(unix)]
#[test]
fn scene_and_tf_files_that_are_not_regular_or_too_large_are_refused() {
    let zero = temp_path("zero.toml");
    let _ = std::fs::remove_file(&zero);
    std::os::unix::fs::symlink("/dev/zero", &zero).unwrap();
    let fifo = temp_path("fifo.toml");
    let _ = std::fs::remove_file(&fifo);
    assert!(Command::new("mkfifo").arg(&fifo).status().unwrap().success());
    for path in [&zero, &fifo] {
        let out = vkdvr(&["render", path.to_str().unwrap()]);
        assert!(!out.status.success());
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(stderr.contains(path.to_str().unwrap()) && stderr.contains("is not a regular file"), "{stderr}");
    }
    // A sparse file one byte over 64 MiB: refused after reading no more than the cap.
    let big = temp_path("big.toml");
    std::fs::File::create(&big).unwrap().set_len((64 << 20) + 1).unwrap();
    let out = vkdvr(&["render", big.to_str().unwrap()]);
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("big.toml") && stderr.contains("larger than 67108864 bytes"), "{stderr}");
    for tf in ["/dev/zero", fifo.to_str().unwrap()] {
        let out = vkdvr(&["render", "../shared/data/brainsmall_128x128x84_uint8.nhdr", "--tf", tf, "--size", "8"]);
        assert!(!out.status.success());
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(stderr.contains(tf) && stderr.contains("is not a regular file"), "{stderr}");
    }
}

/// Unknown values of the environment variables are errors naming them, as the flags' are.
#[test]
fn bad_environment_values_are_clear_errors() {
    for (name, value) in
        [("VKDVR_TRANSFER", "bogus"), ("VKDVR_VALIDATION", "maybe"), ("VKDVR_SYNC_VALIDATION", "yes please")]
    {
        let out = Command::new(env!("CARGO_BIN_EXE_vkdvr")).arg("devices").env(name, value).output().unwrap();
        assert!(!out.status.success(), "{name}={value}");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(stderr.contains(&format!("{name} = `{value}`: use")), "{stderr}");
    }
    // A value that is not UTF-8 is refused too, not taken for an unset variable.
    use std::os::unix::ffi::OsStrExt;
    let not_utf8 = std::ffi::OsStr::from_bytes(&[b'o', 0xff, b'n']);
    for name in ["VKDVR_TRANSFER", "VKDVR_VALIDATION", "VKDVR_SYNC_VALIDATION"] {
        let out = Command::new(env!("CARGO_BIN_EXE_vkdvr")).arg("devices").env(name, not_utf8).output().unwrap();
        assert!(!out.status.success(), "{name} not UTF-8");
        assert!(String::from_utf8_lossy(&out.stderr).contains(name), "{name}");
    }
}

#[test]
fn devices_lists_a_usable_device() {
    let out = vkdvr(&["devices", "--json"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let list: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let devices = list.as_array().unwrap();
    assert!(devices.iter().any(|d| d["chosen"] == true && d["problems"].as_array().unwrap().is_empty()));
}

#[test]
fn info_describes_a_shared_volume_and_refuses_garbage() {
    let out = vkdvr(&["info", "../shared/data/stent_128x128x256_uint8.nhdr"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("128 x 128 x 256") && text.contains("0 .. 32"), "{text}");
    let garbage = vkdvr(&["info", "Cargo.toml"]);
    assert!(!garbage.status.success());
    assert!(String::from_utf8_lossy(&garbage.stderr).contains("unrecognised volume format"));
}

#[test]
fn shared_data_scenes_render() {
    for scene in ["scenes/data/stent.toml", "scenes/data/brainsmall.toml", "scenes/data/lung1_ct.toml"] {
        let out_png = temp_path(&format!("{}.png", scene.replace('/', "_")));
        let out =
            vkdvr(&["--json", "render", scene, "-o", out_png.to_str().unwrap(), "--width", "48", "--height", "40"]);
        assert!(out.status.success(), "{scene}: {}", String::from_utf8_lossy(&out.stderr));
        let summary: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        assert!(summary["samples"].as_u64().unwrap() > 0, "{scene}");
        let img = image::open(&out_png).unwrap().to_rgb8();
        assert!(img.pixels().any(|p| p[0] > 60), "{scene}: the volume must be visible");
    }
}

#[test]
fn render_both_paths_writes_two_images_and_two_summaries() {
    let out_png = temp_path("both.png");
    let out = vkdvr(&[
        "--json",
        "render",
        "scenes/marschner-lobb.toml",
        "--path",
        "both",
        "-o",
        out_png.to_str().unwrap(),
        "--width",
        "32",
        "--height",
        "24",
    ]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(stderr.contains("validation: 0 error(s), 0 warning(s)"), "{stderr}");
    let summaries: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let list = summaries.as_array().expect("--path both prints an array of two summaries");
    assert_eq!(list.len(), 2);
    assert_eq!(list[0]["path"], "raycast");
    assert_eq!(list[1]["path"], "slice");
    assert!(list[0].get("slice").is_none(), "{}", list[0]);
    let slice = &list[1]["slice"];
    assert_eq!(slice["geometry"], "object-aligned");
    assert_eq!(slice["accumulator"], "rgba32f");
    assert_eq!(slice["slices_per_dispatch"], 1024, "the default K (SliceSettings::DEFAULT_SLICES_PER_DISPATCH)");
    assert_eq!(slice["slices"], 41, "one slab per voxel layer of the 41³ volume: {slice}");
    for (summary, suffix) in list.iter().zip(["raycast", "slice"]) {
        assert!(summary["samples"].as_u64().unwrap() > 0);
        let path = temp_path(&format!("both-{suffix}.png"));
        assert_eq!(summary["output"].as_str().unwrap(), path.to_str().unwrap());
        let img = image::open(&path).unwrap().to_rgb8();
        assert_eq!(img.dimensions(), (32, 24));
        assert!(img.pixels().any(|p| p[0] > 60), "{suffix}: the volume must be visible");
    }
    assert!(!out_png.exists(), "--path both writes only the suffixed files");
    // Text mode prints both summaries.
    let text = vkdvr(&[
        "render",
        "scenes/marschner-lobb.toml",
        "--path",
        "both",
        "-o",
        out_png.to_str().unwrap(),
        "--width",
        "16",
        "--height",
        "16",
    ]);
    let stdout = String::from_utf8_lossy(&text.stdout);
    assert!(text.status.success(), "{}", String::from_utf8_lossy(&text.stderr));
    assert!(stdout.contains("by ray casting") && stdout.contains("by slice compositing"), "{stdout}");
    assert_eq!(stdout.matches("GPU time").count(), 2, "{stdout}");
}

/// `vkdvr bench` reports each pass of the frame (the clear to the background, the ray march
/// over the pixels its rays can reach, the output) with the median of its GPU times. The
/// frame's GPU time is its rendering passes' (the clear and the ray march; the output is outside
/// it), so those two medians add up to about the frame's (each a median of its own, so within a
/// few per cent).
#[test]
fn bench_reports_the_time_of_each_pass() {
    let out = vkdvr(&["--json", "bench", "scenes/bench/peer-brainsmall.toml", "--runs", "3", "--warmup", "1"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let summary: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let passes = summary["passes"].as_array().unwrap();
    let names: Vec<&str> = passes.iter().map(|p| p["name"].as_str().unwrap()).collect();
    assert_eq!(names.len(), 3, "{names:?}");
    assert_eq!(names[0], "clear", "{names:?}");
    assert!(names[1].starts_with("ray march, pixels ["), "{names:?}");
    assert!(names[2].starts_with("output"), "{names:?}");
    let frame = summary["gpu_ms_median"].as_f64().unwrap();
    let sum: f64 = passes[..2].iter().map(|p| p["gpu_ms_median"].as_f64().unwrap()).sum();
    assert!(passes.iter().all(|p| p["gpu_ms_median"].as_f64().unwrap() > 0.0), "{passes:?}");
    assert!((sum - frame).abs() <= frame * 0.1, "passes {sum} ms against the frame's {frame} ms: {passes:?}");
    // The text form prints the same passes.
    let text = vkdvr(&["bench", "scenes/bench/peer-brainsmall.toml", "--runs", "1", "--warmup", "0"]);
    let stdout = String::from_utf8_lossy(&text.stdout);
    assert!(text.status.success(), "{}", String::from_utf8_lossy(&text.stderr));
    assert_eq!(stdout.matches("  pass ").count(), 3, "{stdout}");
    assert!(stdout.contains("ms median  ray march, pixels ["), "{stdout}");
}

#[test]
fn compare_prints_both_paths_and_their_difference() {
    let scene = temp_path("compare.toml");
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/marschner-lobb.toml")).unwrap();
    let scene_text =
        text + "\n[slice]\ngeometry = \"view\"\nslices_per_dispatch = \"all\"\naccumulator = \"rgba16f\"\n";
    std::fs::write(&scene, scene_text).unwrap();
    let out = vkdvr(&["--json", "compare", scene.to_str().unwrap(), "--width", "24", "--height", "24", "--runs", "2"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(stderr.contains("validation: 0 error(s), 0 warning(s)"), "{stderr}");
    let summary: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!((summary["width"].as_u64(), summary["runs"].as_u64()), (Some(24), Some(2)));
    for path in ["raycast", "slice"] {
        let t = &summary[path];
        assert_eq!(t["path"], path);
        assert!(t["samples"].as_u64().unwrap() > 0, "{t}");
        assert!(t["wall_ms_median"].as_f64().unwrap() > 0.0, "{t}");
        assert!(t["gpu_ms_median"].as_f64().is_some(), "{t}");
    }
    let slice = &summary["slice"]["slice"];
    assert_eq!(slice["geometry"], "view-aligned");
    assert_eq!(slice["slices_per_dispatch"], "all");
    assert_eq!(slice["accumulator"], "rgba16f");
    assert_eq!(slice["dispatches"], 1);
    // The time ratio per interleaved pair, and whether its interval leaves out 1.
    let r = &summary["slice_over_raycast"];
    let (median, lo, hi) = (r["median"].as_f64().unwrap(), r["min"].as_f64().unwrap(), r["max"].as_f64().unwrap());
    assert!(0.0 < lo && lo <= median && median <= hi, "{r}");
    assert_eq!(r["resolved"].as_bool(), Some(lo > 1.0 || hi < 1.0), "{r}");
    let d = &summary["difference"];
    let (rmse, max) = (d["rmse"].as_f64().unwrap(), d["max_abs"].as_f64().unwrap());
    // Two discretizations of one integral: close, not identical.
    assert!(rmse > 0.0 && rmse <= max && max < 0.25, "{d}");
    // Text mode names both paths and the difference.
    let text = vkdvr(&["compare", scene.to_str().unwrap(), "--width", "16", "--height", "16", "--runs", "1"]);
    let stdout = String::from_utf8_lossy(&text.stdout);
    assert!(text.status.success(), "{}", String::from_utf8_lossy(&text.stderr));
    assert!(stdout.contains("raycast") && stdout.contains("slice") && stdout.contains("RMSE"), "{stdout}");
    assert!(stdout.contains("slice / raycast GPU time per pair"), "{stdout}");
    // Features run in both paths: a shaded, clipped scene compares too.
    let shaded = vkdvr(&["compare", "scenes/modes/ml-shaded.toml", "--width", "8", "--height", "8", "--runs", "1"]);
    assert!(shaded.status.success(), "{}", String::from_utf8_lossy(&shaded.stderr));
    // What the slice path cannot do is refused with the reason: jitter (planes are shared).
    let jittered = temp_path("jittered.toml");
    std::fs::write(
        &jittered,
        "[volume]\nbuiltin = \"constant\"\n[transfer_function]\nopacity = [[0, 1, 1, 1, 0.5]]\n[render]\njitter_seed = 3\n",
    )
    .unwrap();
    let refused = vkdvr(&["render", jittered.to_str().unwrap(), "--path", "slice", "--width", "8", "--height", "8"]);
    assert!(!refused.status.success());
    let stderr = String::from_utf8_lossy(&refused.stderr);
    assert!(stderr.contains("jitter"), "{stderr}");
}

#[test]
fn bad_slice_sections_are_clear_errors() {
    let base = "[volume]\nbuiltin = \"constant\"\n[transfer_function]\nopacity = [[0, 1, 1, 1, 0.5]]\n[slice]\n";
    let cases = [
        ("geometry = \"oblique\"", "geometry `oblique`: use \"object\", \"object-step\" or \"view\""),
        ("geometry = \"object-step\"\nslices_per_voxel = 2", "\"object-step\" slabs follow [render] step"),
        ("accumulator = \"rgba64f\"", "accumulator `rgba64f`"),
        ("slices_per_dispatch = 0", "slices_per_dispatch 0"),
        ("geometry = \"view\"\nslices_per_voxel = 4", "`slices_per_voxel` is for geometry = \"object\""),
    ];
    for (i, (section, needle)) in cases.iter().enumerate() {
        let path = temp_path(&format!("bad-slice-{i}.toml"));
        std::fs::write(&path, format!("{base}{section}\n")).unwrap();
        let out = vkdvr(&["render", path.to_str().unwrap(), "--path", "slice", "--width", "8", "--height", "8"]);
        assert!(!out.status.success(), "{section}");
        let stderr = String::from_utf8_lossy(&out.stderr);
        let name = format!("bad-slice-{i}.toml");
        assert!(stderr.contains(&name) && stderr.contains("[slice]") && stderr.contains(needle), "{stderr}");
        assert!(!stderr.contains("panicked"), "{stderr}");
    }
}

/// A tiny step at one slab per dispatch would record ~10 M dispatches (and abort out of
/// memory): refused from the plan, naming the count and what to change.
#[test]
fn a_slice_plan_of_too_many_dispatches_is_a_clear_error() {
    let path = temp_path("many-dispatches.toml");
    std::fs::write(
        &path,
        "[volume]\nbuiltin = \"marschner-lobb\"\nsize = 16\n[transfer_function]\nopacity = [[0, 0, 0, 0, 0], [1, 1, 1, 1, 0.5]]\n\
         [render]\nstep_world = 3e-7\n[slice]\ngeometry = \"view\"\nslices_per_dispatch = 1\n",
    )
    .unwrap();
    let out = vkdvr(&["render", path.to_str().unwrap(), "--path", "slice", "--width", "8", "--height", "8"]);
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("slab dispatches") && stderr.contains("slices_per_dispatch 1; raise it"), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
}

/// `vkdvr render VOLUME_FILE`: a volume file with a preset or a transfer-function file, a
/// camera framing it, a square size; a scene file refuses the volume options; a volume without
/// a transfer function is a clear error.
#[test]
fn a_volume_file_renders_without_a_scene() {
    let volume = "../shared/data/brainsmall_128x128x84_uint8.nhdr";
    let png = temp_path("brainsmall.png");
    let out = vkdvr(&[
        "--json",
        "render",
        volume,
        "--tf",
        "../shared/data/tf/brainsmall.json",
        "--size",
        "40",
        "--azimuth",
        "-30",
        "--elevation",
        "15",
        "-o",
        png.to_str().unwrap(),
    ]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let summary: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!((summary["width"].as_u64(), summary["height"].as_u64()), (Some(40), Some(40)));
    assert_eq!(summary["voxels"], serde_json::json!([128, 128, 84]));
    assert!(summary["samples"].as_u64().unwrap() > 0, "{summary}");
    // The camera frames the volume: it covers the middle of the image, not its corners.
    let img = image::open(&png).unwrap().to_rgb8();
    let lum = |x: u32, y: u32| img.get_pixel(x, y).0.iter().map(|&c| c as u32).sum::<u32>();
    assert!(lum(20, 20) > lum(0, 0) + 30, "centre {} corner {}", lum(20, 20), lum(0, 0));
    // A preset too, at --width/--height.
    let out = vkdvr(&[
        "render",
        volume,
        "--preset",
        "mri-head",
        "--width",
        "24",
        "--height",
        "16",
        "-o",
        png.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(image::open(&png).unwrap().to_rgb8().dimensions(), (24, 16));

    let out = vkdvr(&["render", volume, "-o", png.to_str().unwrap()]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && stderr.contains("needs a transfer function: --preset NAME"), "{stderr}");
    let out = vkdvr(&["render", "scenes/demo.toml", "--preset", "ct-bone", "-o", png.to_str().unwrap()]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && stderr.contains("are for volume files"), "{stderr}");
    // A Hounsfield preset on the stent's 8-bit values (0..32) is transparent everywhere: said,
    // not silent.
    let stent = "../shared/data/stent_128x128x256_uint8.nhdr";
    let out = vkdvr(&["render", stent, "--preset", "ct-bone", "--size", "8", "-o", png.to_str().unwrap()]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success() && stderr.contains("transparent over the whole data range"), "{stderr}");
}

/// `vkdvr info --json` is the text report as JSON.
#[test]
fn info_prints_json() {
    let out = vkdvr(&["--json", "info", "../shared/data/lung1_ct_512x512x48_int16.nhdr"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let info: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(info["dims"], serde_json::json!([512, 512, 48]));
    assert_eq!(info["stored_type"], "i16");
    assert_eq!(info["value_range"], serde_json::json!([-1024.0, 3071.0]));
    assert_eq!(info["spacing"][2], 5.0);
}

/// The LPS export: `info` says where the grid lies (space, world box, first voxel, axes,
/// orientation), as text and as JSON, and the scene-less render takes it.
#[test]
fn info_prints_the_placement() {
    let path = temp_path("lps-ct.nrrd");
    let mut bytes = b"NRRD0004\ntype: uint8\ndimension: 3\nsizes: 4 4 2\nencoding: raw\n\
                      space: left-posterior-superior\nspace directions: (0.78,0,0) (0,-0.78,0) (0,0,6.5)\n\
                      space origin: (-120,80.5,-300)\n\n"
        .to_vec();
    bytes.extend((0..32u8).map(|v| v * 8));
    std::fs::write(&path, bytes).unwrap();
    let out = vkdvr(&["info", path.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8_lossy(&out.stdout);
    for want in [
        "space:     LPS",
        "origin:    (-120, 80.5, -300)",
        "orientation LAS",
        "left-handed",
        "world box: (-120.39, 77.77, -303.25) .. (-117.27, 80.89, -290.25)",
    ] {
        assert!(text.contains(want), "`{want}` missing from:\n{text}");
    }
    let out = vkdvr(&["--json", "info", path.to_str().unwrap()]);
    let info: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let p = &info["placement"];
    assert_eq!((p["space"].as_str(), p["orientation"].as_str()), (Some("lps"), Some("LAS")));
    assert_eq!(p["axes"][1], serde_json::json!([0.0, -1.0, 0.0]));
    assert_eq!((p["right_handed"].as_bool(), p["axis_aligned"].as_bool()), (Some(false), Some(true)));
    let png = temp_path("lps-ct.png");
    let out = vkdvr(&[
        "--json",
        "render",
        path.to_str().unwrap(),
        "--preset",
        "grayscale",
        "--size",
        "16",
        "-o",
        png.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let summary: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    // The grid as rendered: its left-handed y reversed, so it now runs posterior.
    assert_eq!((summary["frame"].as_str(), summary["orientation"].as_str()), (Some("world"), Some("LPS")));
}

#[test]
fn brick_size_and_memory_budget_brick_the_volume_and_the_summary_says_how() {
    let single = temp_path("stent-single.exr");
    let bricked = temp_path("stent-bricked.exr");
    let common = ["render", "scenes/data/stent.toml", "--width", "48", "--height", "48", "--json"];
    let out = vkdvr(&[&common[..], &["-o", single.to_str().unwrap()]].concat());
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let summary: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(summary["bricks"].is_null(), "{summary}");
    let args = ["--brick-size", "24", "--memory-budget", "64M", "--explain", "-o", bricked.to_str().unwrap()];
    let out = vkdvr(&[&common[..], &args[..]].concat());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let summary: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    // The stent is 128 x 128 x 256 voxels: 6 x 6 x 11 bricks of 24.
    let bricks = &summary["bricks"];
    assert_eq!(bricks["count"], 396, "{summary}");
    assert_eq!(bricks["grid"], serde_json::json!([6, 6, 11]));
    assert_eq!(bricks["brick_size"], 24);
    assert_eq!(summary["memory_budget"], 64 << 20);
    assert!(summary["volume_bytes_resident"].as_u64().unwrap() <= 64 << 20);
    // --explain (on stderr under --json) names the atlas, the page table and the bricks.
    assert!(
        stderr.contains("brick atlas") && stderr.contains("page table 6x6x11") && stderr.contains("bricks: 396"),
        "{stderr}"
    );
    // The same image, to the bit.
    let a = image::open(&single).unwrap().to_rgba32f();
    let b = image::open(&bricked).unwrap().to_rgba32f();
    assert_eq!(a.as_raw(), b.as_raw());

    let out = vkdvr(&[&common[..], &["--brick-size", "8", "--memory-budget", "1K"]].concat());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && stderr.contains("memory budget of 1024 bytes"), "{stderr}");
    let out = vkdvr(&[&common[..], &["--memory-budget", "lots"]].concat());
    assert!(!out.status.success() && String::from_utf8_lossy(&out.stderr).contains("lots"));
    let out = vkdvr(&[&common[..], &["--brick-size", "1"]].concat());
    assert!(!out.status.success() && String::from_utf8_lossy(&out.stderr).contains("at least 2"));
}

/// `--step-error` (and `[render] step_error`) chooses the step before rendering: the summary
/// says which multiple, its estimate and every multiple measured; the image is rendered at it.
/// A bad budget, and the flag on a command that does not render at a step, are clear errors.
#[test]
fn step_error_chooses_the_step_and_reports_it() {
    let out_png = temp_path("step-error.png");
    let args =
        ["--json", "--step-error", "0.004", "render", "scenes/marschner-lobb.toml", "--width", "48", "--height", "40"];
    let out = vkdvr(&[&args[..], &["-o", out_png.to_str().unwrap()]].concat());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(stderr.contains("step from error budget 4.000e-3"), "{stderr}");
    let summary: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let choice = &summary["step_choice"];
    assert_eq!(choice["budget"], 0.004);
    let (multiple, estimate) = (choice["multiple"].as_f64().unwrap(), choice["estimate"].as_f64().unwrap());
    assert!(estimate <= 0.004, "{choice}");
    let rungs = choice["rungs"].as_array().unwrap();
    assert!(rungs.iter().any(|r| r["multiple"].as_f64() == Some(multiple)), "{choice}");
    // The climb stopped at the first multiple above the budget, unless it reached the top, and
    // the bisections below it kept the coarsest within: every multiple measured coarser than
    // the chosen one is above the budget.
    let coarsest = rungs.iter().map(|r| r["multiple"].as_f64().unwrap()).fold(0.0, f64::max);
    assert!(coarsest > multiple || multiple == 16.0, "{choice}");
    for r in rungs.iter().filter(|r| r["multiple"].as_f64().unwrap() > multiple) {
        assert!(r["estimate"].as_f64().unwrap() > 0.004, "{choice}");
    }
    assert_eq!(choice["frames"].as_u64().unwrap(), rungs.len() as u64 + 1, "the rungs and one pilot");
    // The frame rendered at the chosen step: its samples are the chosen rung's.
    let chosen = rungs.iter().find(|r| r["multiple"].as_f64() == Some(multiple)).unwrap();
    assert_eq!(summary["samples"], chosen["samples"], "{summary}");
    assert_eq!(image::open(&out_png).unwrap().to_rgb8().dimensions(), (48, 40));

    // --step-filter fastest: the rule also tries the sampler's filter at the chosen step and
    // reports both; the one it renders with is within the budget.
    let out =
        vkdvr(&[&args[..1], &["--step-filter", "fastest"], &args[1..], &["-o", out_png.to_str().unwrap()]].concat());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(stderr.contains("filter packed") && stderr.contains("filter hardware"), "{stderr}");
    let summary: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let choice = &summary["step_choice"];
    let trials = choice["filter_trials"].as_array().unwrap();
    let names: Vec<&str> = trials.iter().map(|t| t["filtering"].as_str().unwrap()).collect();
    assert_eq!(names, ["packed", "hardware"], "{choice}");
    let chosen = trials.iter().find(|t| t["filtering"] == choice["filtering"]).unwrap();
    assert!(chosen["estimate"].as_f64().unwrap() <= 0.004 && chosen["estimate"] == choice["estimate"], "{choice}");
    // The frames: the pilot, the rungs, the sampler's filter's, and 3 more of each filter where
    // both were within the budget (then both timed, else neither).
    let both = trials.iter().all(|t| t["estimate"].as_f64().unwrap() <= 0.004);
    assert!(trials.iter().all(|t| t["gpu_ms"].is_f64() == both), "{choice}");
    let rungs = choice["rungs"].as_array().unwrap().len() as u64;
    assert_eq!(choice["frames"].as_u64().unwrap(), 1 + rungs + 1 + if both { 6 } else { 0 }, "{choice}");

    // The same budget from the scene file, with object-step slices: compare renders both paths
    // at the chosen step and its summary carries the choice; plan-bench, which times each
    // scene at its own step, refuses the key.
    let scene = temp_path("step-error.toml");
    let text = std::fs::read_to_string("scenes/marschner-lobb.toml").unwrap().replace(
        "[render]\nstep = 0.25",
        "[render]\nstep = 0.25\nstep_error = 0.004\n\n[slice]\ngeometry = \"object-step\"",
    );
    assert!(text.contains("step_error = 0.004"), "the scene file's [render] section moved");
    std::fs::write(&scene, text).unwrap();
    let scene = scene.to_str().unwrap();
    let out = vkdvr(&["--json", "compare", scene, "--width", "32", "--height", "32", "--runs", "1"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let summary: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(summary["step_choice"]["budget"], 0.004, "{summary}");
    let out = vkdvr(&["plan-bench", scene, "--runs", "1", "-o", temp_path("plan.md").to_str().unwrap()]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("does not take [render] step_error"));
    // The study sweeps its own steps: it refuses the key rather than ignore it.
    let out = vkdvr(&["study", scene, "-o", temp_path("study").to_str().unwrap(), "--quick"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("does not take [render] step_error or step_filter"));
    // A step filter with no budget anywhere is refused, however it is given.
    let no_budget = temp_path("step-filter.toml");
    std::fs::write(
        &no_budget,
        std::fs::read_to_string("scenes/marschner-lobb.toml")
            .unwrap()
            .replace("[render]\nstep = 0.25", "[render]\nstep = 0.25\nstep_filter = \"fastest\""),
    )
    .unwrap();
    let out = vkdvr(&["render", no_budget.to_str().unwrap(), "-o", out_png.to_str().unwrap()]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("there is no step error budget"));
    // With the budget from the command line, the scene's step_filter applies.
    let out = vkdvr(&[
        "--json",
        "--step-error",
        "0.004",
        "render",
        no_budget.to_str().unwrap(),
        "--width",
        "32",
        "--height",
        "32",
        "-o",
        out_png.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let summary: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(!summary["step_choice"]["filter_trials"].as_array().unwrap().is_empty(), "{summary}");

    // --explain says which pixels the ray caster dispatches: the MRI head fills about half.
    let out = vkdvr(&[
        "render",
        "scenes/bench/peer-brainsmall.toml",
        "--explain",
        "--width",
        "64",
        "--height",
        "64",
        "-o",
        out_png.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8_lossy(&out.stdout);
    let line = text.lines().find(|l| l.contains("pixels dispatched")).unwrap_or_else(|| panic!("{text}"));
    let count: u64 = line.split('(').nth(1).and_then(|t| t.split(' ').next()).and_then(|n| n.parse().ok()).unwrap();
    assert!(line.ends_with("of 4096)") && count > 0 && count * 4 <= 4096 * 3, "{line}");

    // Without the flag there is no choice in the summary.
    let plain = vkdvr(&[
        "--json",
        "render",
        "scenes/marschner-lobb.toml",
        "--width",
        "8",
        "--height",
        "8",
        "-o",
        out_png.to_str().unwrap(),
    ]);
    let summary: serde_json::Value = serde_json::from_slice(&plain.stdout).unwrap();
    assert!(summary.get("step_choice").is_none(), "{summary}");

    for (args, needle) in [
        (
            vec!["--step-error", "0", "render", "scenes/marschner-lobb.toml"],
            "step error budget 0 must be finite and positive",
        ),
        (vec!["--step-error", "nan", "bench", "scenes/marschner-lobb.toml"], "step error budget NaN"),
        (
            vec!["--step-error", "0.01", "info", "../shared/data/brainsmall_128x128x84_uint8.nhdr"],
            "--step-error is for render, demo, bench, compare and view",
        ),
        (
            vec!["--step-error", "0.01", "bench", "scenes/marschner-lobb.toml", "--bricks", "16"],
            "does not take a step error budget",
        ),
        (vec!["--step-error", "0.01", "compare", "scenes/marschner-lobb.toml"], "are spaced by slices per voxel"),
        (
            vec!["--step-filter", "fastest", "render", "scenes/marschner-lobb.toml"],
            "says what the step rule may do, and there is no step error budget",
        ),
        (
            vec!["--step-error", "0.01", "--step-filter", "quick", "render", "scenes/marschner-lobb.toml"],
            "`quick`: use \"scene\" or \"fastest\"",
        ),
        (
            vec!["--step-filter", "fastest", "bench", "scenes/marschner-lobb.toml", "--bricks", "16"],
            "it does not take a step filter",
        ),
        (
            vec!["--step-filter", "fastest", "info", "../shared/data/brainsmall_128x128x84_uint8.nhdr"],
            "--step-filter is for render, demo, bench, compare and view",
        ),
        (vec!["--step-error", "0.01", "render", "scenes/marschner-lobb.toml", "--path", "slice"], "not by the step"),
    ] {
        let out = vkdvr(&args);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?}");
        assert!(stderr.contains(needle), "{args:?}: {stderr}");
        assert!(!stderr.contains("panicked"), "{stderr}");
    }
}
