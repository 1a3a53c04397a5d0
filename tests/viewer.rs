//! `vkdvr view` under a virtual X server (xvfb-run): the presented frame against `vkdvr render`
//! of the same scene and size, a scripted resize, and the refusal without a display. Validation
//! (with synchronization validation) is required in every run; any message fails it.
//!
//! Skipped, with the reason printed, only where `xvfb-run` is not installed; `.ci/run` installs
//! it.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::Mutex;

/// xvfb-run -a picks a free display number, but two starting at once can pick the same one.
static XVFB: Mutex<()> = Mutex::new(());

fn xvfb_run() -> Option<PathBuf> {
    let path = std::env::var_os("PATH")?;
    std::env::split_paths(&path).map(|d| d.join("xvfb-run")).find(|p| p.is_file())
}

fn temp_path(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("vkdvr-viewer-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

/// `vkdvr view ARGS` in a virtual X server, validation required.
fn view(xvfb: &Path, args: &[&str]) -> Output {
    let _serial = XVFB.lock().unwrap_or_else(|e| e.into_inner());
    Command::new(xvfb)
        .arg("-a")
        .arg(env!("CARGO_BIN_EXE_vkdvr"))
        .arg("view")
        .args(args)
        .env("VKDVR_VALIDATION", "required")
        .env("VKDVR_SYNC_VALIDATION", "1")
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("xvfb-run runs")
}

fn assert_clean(out: &Output, what: &str) {
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{what}: {}\n{stderr}", out.status);
    assert!(stderr.contains("validation: 0 error(s), 0 warning(s)"), "{what}: validation was not clean:\n{stderr}");
}

/// RMSE over RGB of two 8-bit images, in units of 1 (values / 255).
fn rmse(a: &image::RgbImage, b: &image::RgbImage) -> f64 {
    assert_eq!(a.dimensions(), b.dimensions());
    let n = a.as_raw().len() as f64;
    let sum: f64 = a.as_raw().iter().zip(b.as_raw()).map(|(&p, &q)| ((p as f64 - q as f64) / 255.0).powi(2)).sum();
    (sum / n).sqrt()
}

#[test]
fn presented_frame_matches_render() {
    let Some(xvfb) = xvfb_run() else {
        eprintln!("skipped: xvfb-run is not installed (apt-get install xvfb; .ci/run installs it)");
        return;
    };
    let shot = temp_path("view.png");
    let out = view(
        &xvfb,
        &[
            "scenes/demo.toml",
            "--width",
            "128",
            "--height",
            "128",
            "--frames",
            "10",
            "--screenshot",
            shot.to_str().unwrap(),
        ],
    );
    assert_clean(&out, "view --frames 10");
    let reference = temp_path("render.png");
    let render = Command::new(env!("CARGO_BIN_EXE_vkdvr"))
        .args(["render", "scenes/demo.toml", "--width", "128", "--height", "128", "-o", reference.to_str().unwrap()])
        .env("VKDVR_VALIDATION", "required")
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("the binary runs");
    assert!(render.status.success(), "{}", String::from_utf8_lossy(&render.stderr));
    let a = image::open(&shot).unwrap().to_rgb8();
    let b = image::open(&reference).unwrap().to_rgb8();
    assert_eq!(a.dimensions(), (128, 128));
    let e = rmse(&a, &b);
    assert!(e <= 1.0 / 510.0, "RMSE {e} against vkdvr render");
    // Not a blank window: the demo's centre is bright.
    assert!(a.get_pixel(64, 64)[0] > 100, "{:?}", a.get_pixel(64, 64));
}

#[test]
fn scripted_resize_recreates_the_swapchain() {
    let Some(xvfb) = xvfb_run() else {
        eprintln!("skipped: xvfb-run is not installed (apt-get install xvfb; .ci/run installs it)");
        return;
    };
    let shot = temp_path("resized.png");
    let out = view(
        &xvfb,
        &[
            "scenes/demo.toml",
            "--width",
            "128",
            "--height",
            "128",
            "--frames",
            "6",
            "--resize-at",
            "3",
            "160x96",
            "--orbit",
            "15",
            "--screenshot",
            shot.to_str().unwrap(),
        ],
    );
    assert_clean(&out, "view --resize-at 3 160x96");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("6 frames at 160x96"), "{stdout}");
    let img = image::open(&shot).unwrap().to_rgb8();
    assert_eq!(img.dimensions(), (160, 96), "the last frame was presented at the new size");
}

#[test]
fn reduced_resolution_is_stretched_over_the_window() {
    let Some(xvfb) = xvfb_run() else {
        eprintln!("skipped: xvfb-run is not installed (apt-get install xvfb; .ci/run installs it)");
        return;
    };
    let shot = temp_path("reduced.png");
    let out = view(
        &xvfb,
        &[
            "scenes/demo.toml",
            "--width",
            "128",
            "--height",
            "128",
            "--frames",
            "2",
            "--scale",
            "4",
            "--screenshot",
            shot.to_str().unwrap(),
        ],
    );
    assert_clean(&out, "view --scale 4");
    let img = image::open(&shot).unwrap().to_rgb8();
    assert_eq!(img.dimensions(), (128, 128));
    assert!(img.get_pixel(64, 64)[0] > 100, "{:?}", img.get_pixel(64, 64));
}

#[test]
fn without_a_display_one_line_and_failure() {
    let out = Command::new(env!("CARGO_BIN_EXE_vkdvr"))
        .args(["view", "scenes/demo.toml", "--frames", "1"])
        .env_remove("DISPLAY")
        .env_remove("WAYLAND_DISPLAY")
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("the binary runs");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert_eq!(stderr.trim_end().lines().count(), 1, "{stderr}");
    assert!(stderr.contains("no display") && !stderr.contains("panicked"), "{stderr}");
}

/// A volume streamed from host memory (bricks beyond the memory budget, several dispatches a
/// frame, each submitted on its own) is viewed, validation and synchronization validation
/// clean, and presents what `vkdvr render` gives with the same budget.
#[test]
fn a_streamed_volume_is_viewed_as_it_renders() {
    let Some(xvfb) = xvfb_run() else {
        eprintln!("skipped: xvfb-run is not installed (apt-get install xvfb; .ci/run installs it)");
        return;
    };
    let storage = ["--memory-budget", "3M", "--brick-size", "16"];
    let shot = temp_path("view-streamed.png");
    let mut args = vec!["scenes/demo.toml", "--width", "96", "--height", "96", "--frames", "3"];
    args.extend(storage);
    args.extend(["--screenshot", shot.to_str().unwrap()]);
    let out = view(&xvfb, &args);
    assert_clean(&out, "view of a streamed volume");
    let reference = temp_path("render-streamed.png");
    let render = Command::new(env!("CARGO_BIN_EXE_vkdvr"))
        .args(["render", "scenes/demo.toml", "--width", "96", "--height", "96", "--explain"])
        .args(storage)
        .args(["-o", reference.to_str().unwrap()])
        .env("VKDVR_VALIDATION", "required")
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("the binary runs");
    let explain = String::from_utf8_lossy(&render.stdout);
    assert!(render.status.success(), "{}", String::from_utf8_lossy(&render.stderr));
    assert!(explain.contains("streamed each frame"), "not streamed:\n{explain}");
    assert!(explain.contains("ray state 96x96 x 80 bytes") && explain.contains("737280"), "{explain}");
    let a = image::open(&shot).unwrap().to_rgb8();
    let b = image::open(&reference).unwrap().to_rgb8();
    let e = rmse(&a, &b);
    assert!(e <= 1.0 / 510.0, "RMSE {e} against vkdvr render");
    assert!(a.get_pixel(48, 48)[0] > 100, "{:?}", a.get_pixel(48, 48));
}

/// `--step-error` in the viewer chooses the step once, for the opening view at the scene's size:
/// the same choice, and the same frame, as `vkdvr render` with the same budget.
#[test]
fn step_error_in_the_viewer_is_the_renders_choice() {
    let Some(xvfb) = xvfb_run() else {
        eprintln!("skipped: xvfb-run is not installed (apt-get install xvfb; .ci/run installs it)");
        return;
    };
    let shot = temp_path("view-step-error.png");
    let size = ["--width", "96", "--height", "96"];
    let out = view(
        &xvfb,
        &[
            &["scenes/demo.toml", "--step-error", "0.003", "--frames", "2", "--screenshot", shot.to_str().unwrap()],
            &size[..],
        ]
        .concat(),
    );
    assert_clean(&out, "view --step-error");
    let viewer_choice = String::from_utf8_lossy(&out.stderr)
        .lines()
        .find(|l| l.starts_with("step from error budget"))
        .map(str::to_owned)
        .expect("the viewer prints its choice");
    let reference = temp_path("render-step-error.png");
    let render = Command::new(env!("CARGO_BIN_EXE_vkdvr"))
        .args(
            [&["--step-error", "0.003", "render", "scenes/demo.toml", "-o", reference.to_str().unwrap()], &size[..]]
                .concat(),
        )
        .env("VKDVR_VALIDATION", "required")
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("the binary runs");
    assert!(render.status.success(), "{}", String::from_utf8_lossy(&render.stderr));
    let stdout = String::from_utf8_lossy(&render.stdout);
    let render_choice = stdout.lines().find(|l| l.starts_with("step from error budget")).expect("render prints it");
    // The same multiple and estimate (the GPU times after them differ).
    let head = |l: &str| l.split("; ").next().unwrap().to_owned();
    assert_eq!(head(&viewer_choice), head(render_choice));
    assert!(!render_choice.contains(" 1x the scene's step"), "the demo at 0.003 should coarsen: {render_choice}");
    let e = rmse(&image::open(&shot).unwrap().to_rgb8(), &image::open(&reference).unwrap().to_rgb8());
    assert!(e <= 1.0 / 510.0, "RMSE {e} against vkdvr render at the same budget");
}
