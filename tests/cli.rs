//! The command line, end to end: the README's first command, scene files, errors.

use std::process::Command;

fn vkdvr(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_vkdvr"))
        .args(args)
        .env("VKDVR_VALIDATION", "required")
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("the binary runs")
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
