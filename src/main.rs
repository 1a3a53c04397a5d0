//! The `vkdvr` command line.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;
use std::time::Instant;

mod study_cli;
mod viewer;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand, ValueEnum};
use serde::Serialize;

use vkdvr::render::{
    choose_step, image_difference, FramePlan, FrameTrace, RenderOutput, RenderPath, Renderer, SceneResources,
    SliceGeometry, SlicePlan, SliceSettings, StepChoice, StepRule,
};
use vkdvr::scene::loaders::OutOfCore;
use vkdvr::scene::Scene;
use vkdvr::study::method::{accumulator_name, geometry_name, k_label, order_name};
use vkdvr::vk::{ContextOptions, GpuContext, TransferMode, Validation};

#[derive(Parser)]
#[command(name = "vkdvr", version, about = "Vulkan direct volume renderer: ray casting and slice compositing")]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
    #[command(flatten)]
    global: GlobalArgs,
}

#[derive(clap::Args, Clone)]
struct GlobalArgs {
    /// Print a machine-readable JSON summary instead of text.
    #[arg(long, global = true)]
    json: bool,
    /// Device index or name substring (also VKDVR_DEVICE).
    #[arg(long, global = true)]
    device: Option<String>,
    /// Load the Khronos validation layer (also VKDVR_VALIDATION=1).
    #[arg(long, global = true)]
    validation: bool,
    /// Upload/readback path (also VKDVR_TRANSFER).
    #[arg(long, global = true, value_enum)]
    transfer: Option<TransferArg>,
    /// Load compiled pipelines from FILE (when it was saved by this device and driver) and save
    /// them there on exit, so the next run skips the shader compilation (also
    /// VKDVR_PIPELINE_CACHE).
    #[arg(long, global = true, value_name = "FILE")]
    pipeline_cache: Option<PathBuf>,
    /// Bytes the volume's device images may take, like [render] memory_budget (suffixes K, M,
    /// G: powers of 1024); a volume beyond it is bricked. Default: 3/4 of the largest
    /// device-local heap.
    #[arg(long, global = true, value_name = "BYTES", value_parser = parse_bytes)]
    memory_budget: Option<u64>,
    /// Brick the volume with bricks of N voxels per side, like [render] brick_size.
    #[arg(long, global = true, value_name = "N")]
    brick_size: Option<u32>,
    /// Leave the voxels of raw and raw-encoded NRRD files in the file and read them brick by
    /// brick (auto: when they would take more than half the available host memory), like
    /// [volume] out_of_core.
    #[arg(long, global = true, value_name = "WHEN", value_parser = parse_out_of_core)]
    out_of_core: Option<vkdvr::scene::loaders::OutOfCore>,
    /// Render at the coarsest multiple of the scene's step whose estimated RGB RMSE is within E,
    /// like [render] step_error (render, demo, bench, compare, view): chosen on the ray caster
    /// for the scene's camera and size (the viewer: its opening view), from frames at a ladder
    /// of steps and three bisections between the step kept and the next, and printed.
    #[arg(long, global = true, value_name = "E")]
    step_error: Option<f64>,
    /// With a step error budget: `fastest` lets the rule also change the volume's filter at the
    /// step it chooses, to the fastest (timed on this machine) whose estimated error is within
    /// the budget, like [render] step_filter; `scene` keeps the scene's filter.
    #[arg(long, global = true, value_name = "CHOICE", value_parser = parse_step_filter)]
    step_filter: Option<vkdvr::render::FilterChoice>,
}

fn parse_step_filter(text: &str) -> std::result::Result<vkdvr::render::FilterChoice, String> {
    text.parse()
}

fn parse_out_of_core(text: &str) -> std::result::Result<vkdvr::scene::loaders::OutOfCore, String> {
    text.parse()
}

/// `--memory-budget`: bytes, with an optional K, M or G (powers of 1024; `KiB` etc. too).
fn parse_bytes(text: &str) -> std::result::Result<u64, String> {
    let t = text.trim();
    let digits = t.find(|c: char| !(c.is_ascii_digit() || c == '.')).unwrap_or(t.len());
    let (number, unit) = t.split_at(digits);
    let scale: u64 = match unit.trim().to_ascii_lowercase().as_str() {
        "" | "b" => 1,
        "k" | "kib" | "kb" => 1 << 10,
        "m" | "mib" | "mb" => 1 << 20,
        "g" | "gib" | "gb" => 1 << 30,
        other => return Err(format!("unknown unit `{other}` (use K, M or G)")),
    };
    let value: f64 = number.parse().map_err(|_| format!("`{text}` is not a number of bytes"))?;
    let bytes = value * scale as f64;
    if !bytes.is_finite() || bytes < 1.0 || bytes > u64::MAX as f64 {
        return Err(format!("`{text}`: a budget is at least 1 byte"));
    }
    Ok(bytes as u64)
}

/// The scene's volume and transfer function on the device, stored as the scene and the
/// command line (--memory-budget, --brick-size) ask.
fn scene_resources(global: &GlobalArgs, ctx: &Arc<GpuContext>, scene: &Scene) -> Result<SceneResources> {
    let mut storage = scene.settings.storage();
    storage.memory_budget = global.memory_budget.or(storage.memory_budget);
    storage.brick_size = global.brick_size.or(storage.brick_size);
    if let Some(b) = storage.brick_size {
        let min = vkdvr::render::bricks::MIN_BRICK_SIZE;
        anyhow::ensure!(b >= min, "--brick-size {b}: at least {min} voxels per side");
    }
    Ok(SceneResources::with_storage(
        ctx,
        &scene.volume,
        &scene.transfer_function,
        scene.settings.lut_resolution,
        &storage,
    )?)
}

#[derive(Clone, Copy, ValueEnum)]
enum TransferArg {
    Auto,
    Staged,
    Direct,
}

#[derive(Subcommand)]
enum Command {
    /// Render a scene file to PNG (8-bit) or EXR (linear float RGBA).
    Render {
        /// The scene (TOML), or a volume file (NRRD, MetaImage, NIfTI, .vti, raw with its
        /// .toml-less options) or DICOM folder, rendered with --preset or --tf and a camera that
        /// frames the volume.
        scene: PathBuf,
        #[command(flatten)]
        volume: VolumeSceneArgs,
        /// Output image (.png or .exr).
        #[arg(short, long, default_value = "out.png")]
        output: PathBuf,
        /// Override the scene's image width.
        #[arg(long)]
        width: Option<u32>,
        /// Override the scene's image height.
        #[arg(long)]
        height: Option<u32>,
        /// Print the render plan (features on and off, pipeline, resources and their bytes; for
        /// slices the slab plan).
        #[arg(long)]
        explain: bool,
        /// Rendering path: ray casting, slice compositing (the scene's [slice] section), or
        /// both (OUT gets `-raycast` and `-slice` before its extension).
        #[arg(long, value_enum, default_value_t = PathArg::Raycast)]
        path: PathArg,
        #[command(flatten)]
        trace: TraceArgs,
    },
    /// Render the built-in demo scene (what `vkdvr` with no command does).
    Demo {
        /// Output image (.png or .exr).
        #[arg(short, long, default_value = "vkdvr-demo.png")]
        output: PathBuf,
    },
    /// List Vulkan devices and why each is or is not usable.
    Devices,
    /// Open a window on a scene: orbit (left drag), zoom (wheel), pan (right or middle drag);
    /// keys in the README. With --frames: render N frames, save the last, exit.
    View {
        /// The scene (TOML).
        scene: PathBuf,
        /// Window width (default: the scene's image width).
        #[arg(long)]
        width: Option<u32>,
        /// Window height (default: the scene's image height).
        #[arg(long)]
        height: Option<u32>,
        /// Render this many frames, then exit (scripted; non-zero exit on any validation
        /// message when validation is on).
        #[arg(long)]
        frames: Option<u32>,
        /// Save the last presented frame of a --frames run here (PNG); also where `s` saves
        /// its first screenshot.
        #[arg(long)]
        screenshot: Option<PathBuf>,
        /// Turn the camera by this many degrees of azimuth per frame (with --frames).
        #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
        orbit: f64,
        /// Before frame FRAME, resize the window to WxH and wait for it (with --frames).
        #[arg(long, num_args = 2, value_names = ["FRAME", "WxH"])]
        resize_at: Vec<String>,
        /// Render every frame at 1/N of the window size per side, stretched (the interactive
        /// resolution, for timing it).
        #[arg(long)]
        scale: Option<u32>,
    },
    /// Print what a volume file holds: format, dims, type, spacing, value range, bytes.
    Info {
        /// NRRD (.nrrd/.nhdr), MetaImage (.mha/.mhd), NIfTI-1 (.nii/.nii.gz), VTK image data
        /// (.vti), or a folder of DICOM slices.
        file: PathBuf,
    },
    /// Time scenes rendered with their plan against the same scenes with every feature
    /// compiled in but unused, and write the savings as Markdown.
    PlanBench {
        /// Scene files.
        scenes: Vec<PathBuf>,
        /// Timed runs of each pipeline (interleaved).
        #[arg(long, default_value_t = 10)]
        runs: usize,
        /// Markdown report to write.
        #[arg(short, long, default_value = "docs/plan-benchmark.md")]
        output: PathBuf,
        /// Override every scene's image size (square).
        #[arg(long)]
        size: Option<u32>,
    },
    /// Time a scene: median GPU time of repeated warm renders (timestamps).
    Bench {
        /// The scene (TOML).
        scene: PathBuf,
        /// Timed runs.
        #[arg(long, default_value_t = 10)]
        runs: usize,
        /// Untimed warm-up runs (the first dispatch includes lavapipe's shader JIT).
        #[arg(long, default_value_t = 2)]
        warmup: usize,
        /// Instead: time the scene in one image against bricks of each of these sizes (comma
        /// separated), both paths, interleaved in one process, and print a Markdown table of
        /// the per-pair ratios.
        #[arg(long, value_delimiter = ',', value_name = "N,N,...")]
        bricks: Vec<u32>,
    },
    /// Run the numerical-stability matrix (stiff and extreme cases, every path) and write
    /// DIR/stability.md, DIR/stability.csv and DIR/stability.json.
    Stress {
        /// Output directory.
        #[arg(short, long, default_value = "docs")]
        output: PathBuf,
        /// The reduced matrix of the tests instead of the full one.
        #[arg(long)]
        reduced: bool,
    },
    /// Error against run time: sweep both paths (ray caster: step, filtering, table size, early
    /// termination, pre-integration; slices: slices per voxel, view-aligned spacing, K,
    /// accumulator) against the f64 reference; writes CSV, JSON, a Markdown summary and two plots.
    Study(study_cli::StudyArgs),
    /// Render a scene by ray casting and by slice compositing (its [slice] section) and print
    /// each path's GPU time, wall time and samples, and the difference between the two images.
    Compare {
        /// The scene (TOML).
        scene: PathBuf,
        /// Override the scene's image width.
        #[arg(long)]
        width: Option<u32>,
        /// Override the scene's image height.
        #[arg(long)]
        height: Option<u32>,
        /// Timed runs per path (interleaved; medians are printed).
        #[arg(long, default_value_t = 5)]
        runs: usize,
        /// Untimed warm-up runs per path before them.
        #[arg(long, default_value_t = 1)]
        warmup: usize,
        /// Also write both images: OUT with `-raycast` and `-slice` before its extension.
        #[arg(short, long)]
        output: Option<PathBuf>,
        /// Trace one more frame of each path after the timed runs.
        #[command(flatten)]
        trace: TraceArgs,
    },
}

/// `vkdvr info --json`: what the volume file holds, as the text report says it.
#[derive(Serialize)]
struct InfoSummary {
    path: PathBuf,
    format: String,
    encoding: String,
    data_files: Vec<PathBuf>,
    original_type: String,
    stored_type: &'static str,
    endian: Option<String>,
    dims: [u32; 3],
    spacing: [f64; 3],
    placement: PlacementSummary,
    value_range: [f64; 2],
    data_bytes: u64,
    file_bytes: u64,
    memory_bytes: u64,
    lossy: bool,
    notes: Vec<String>,
}

/// Where the grid lies in the file's world, for `vkdvr info --json`.
#[derive(Serialize)]
struct PlacementSummary {
    /// False when the file gives none (the box centred on the origin, index axes along x, y, z).
    from_file: bool,
    space: vkdvr::scene::Space,
    /// Centre of voxel (0, 0, 0) in the world.
    origin: [f64; 3],
    /// Unit direction of index axes i, j, k in the world.
    axes: [[f64; 3]; 3],
    /// The anatomical direction each index axis points to (e.g. "LPS"); null in an unnamed space.
    orientation: Option<String>,
    /// The cells' box (its bounds when oblique), world coordinates.
    world_box: [[f64; 3]; 2],
    axis_aligned: bool,
    oblique_degrees: f64,
    right_handed: bool,
}

impl InfoSummary {
    fn new(i: &vkdvr::scene::loaders::VolumeInfo) -> Self {
        Self {
            path: i.path.clone(),
            format: i.format.to_string(),
            encoding: i.encoding.to_string(),
            data_files: i.data_files.clone(),
            original_type: i.original_type.to_string(),
            stored_type: i.stored_type.name(),
            endian: i.endian.map(|e| e.to_string()),
            dims: i.dims,
            spacing: i.spacing,
            placement: {
                let p = &i.placement;
                let (lo, hi) = p.world_box(i.dims, i.spacing);
                PlacementSummary {
                    from_file: !p.is_identity(),
                    space: p.space,
                    origin: p.first_voxel(i.dims, i.spacing).to_array(),
                    axes: [p.axes.col(0).to_array(), p.axes.col(1).to_array(), p.axes.col(2).to_array()],
                    orientation: p.orientation_code(),
                    world_box: [lo.to_array(), hi.to_array()],
                    axis_aligned: p.is_axis_aligned(),
                    oblique_degrees: p.obliquity_degrees(),
                    right_handed: p.is_right_handed(),
                }
            },
            value_range: [i.value_range.0, i.value_range.1],
            data_bytes: i.data_bytes,
            file_bytes: i.file_bytes,
            memory_bytes: i.memory_bytes,
            lossy: i.lossy(),
            notes: i.notes.clone(),
        }
    }
}

/// How `vkdvr render VOLUME_FILE` builds its scene (ignored for scene files, which say it all).
#[derive(clap::Args, Clone, Default)]
struct VolumeSceneArgs {
    /// Transfer-function preset for a volume file (ct-bone, ct-soft-tissue, mri-head,
    /// grayscale, viridis).
    #[arg(long)]
    preset: Option<String>,
    /// Transfer-function file for a volume file (vkdvr JSON or a ParaView colour-map preset).
    #[arg(long, value_name = "FILE")]
    tf: Option<PathBuf>,
    /// Camera azimuth in degrees, about the up axis (volume files; default 30).
    #[arg(long, allow_hyphen_values = true)]
    azimuth: Option<f64>,
    /// Camera elevation in degrees (volume files; default 20).
    #[arg(long, allow_hyphen_values = true)]
    elevation: Option<f64>,
    /// Square image size for a volume file (default 512; --width/--height override).
    #[arg(long)]
    size: Option<u32>,
}

impl VolumeSceneArgs {
    fn any(&self) -> bool {
        self.preset.is_some()
            || self.tf.is_some()
            || self.azimuth.is_some()
            || self.elevation.is_some()
            || self.size.is_some()
    }
}

/// True for a scene file (`.toml`); anything else is a volume file or a DICOM folder.
fn is_scene_file(path: &Path) -> bool {
    path.extension().is_some_and(|e| e.eq_ignore_ascii_case("toml"))
}

/// The scene of `vkdvr render VOLUME_FILE`: the volume, the transfer function asked for, an
/// orbit camera whose distance fits the volume's bounding sphere in the field of view.
fn volume_scene(path: &Path, args: &VolumeSceneArgs, out_of_core: Option<OutOfCore>) -> Result<Scene> {
    let mut volume = toml::Table::new();
    volume.insert("file".into(), path.to_string_lossy().into_owned().into());
    if let Some(o) = out_of_core {
        let name = match o {
            OutOfCore::Auto => "auto",
            OutOfCore::Always => "always",
            OutOfCore::Never => "never",
        };
        volume.insert("out_of_core".into(), name.into());
    }
    let mut tf = toml::Table::new();
    match (&args.preset, &args.tf) {
        (Some(_), Some(_)) => anyhow::bail!("give either --preset or --tf, not both"),
        (Some(p), None) => {
            tf.insert("preset".into(), p.clone().into());
        }
        (None, Some(f)) => {
            tf.insert("file".into(), f.to_string_lossy().into_owned().into());
        }
        (None, None) => anyhow::bail!(
            "a volume file needs a transfer function: --preset NAME ({}) or --tf FILE",
            vkdvr::scene::presets::preset_names().join(", ")
        ),
    }
    let mut orbit = toml::Table::new();
    orbit.insert("azimuth".into(), args.azimuth.unwrap_or(30.0).into());
    orbit.insert("elevation".into(), args.elevation.unwrap_or(20.0).into());
    let mut camera = toml::Table::new();
    camera.insert("orbit".into(), orbit.into());
    let size = args.size.unwrap_or(512) as i64;
    let mut image = toml::Table::new();
    image.insert("width".into(), size.into());
    image.insert("height".into(), size.into());
    let mut scene = toml::Table::new();
    scene.insert("volume".into(), volume.into());
    scene.insert("transfer_function".into(), tf.into());
    scene.insert("camera".into(), camera.into());
    scene.insert("image".into(), image.into());
    let text = toml::to_string(&scene)?;
    let name = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "volume".into());
    let cwd = std::env::current_dir()?;
    let scene = Scene::parse(&text, &name, &cwd, path)?;
    // A preset in Hounsfield units on 8-bit data (or the like) leaves everything transparent:
    // say so rather than write a background-only image without a word.
    let (lo, hi) = scene.volume.value_range();
    let visible = (0..=256).any(|i| scene.transfer_function.extinction_at(lo + (hi - lo) * i as f64 / 256.0) > 0.0);
    if !visible {
        let (tlo, thi) = scene.transfer_function.domain();
        eprintln!(
            "warning: the transfer function is transparent over the whole data range [{lo}, {hi}] (its points span \
             [{tlo}, {thi}]): the image will be the background only"
        );
    }
    Ok(scene)
}

/// `--trace` and `--trace-json` of `render` and `compare`.
#[derive(clap::Args, Clone, Default)]
struct TraceArgs {
    /// Print every command the frame recorded (barriers with their stage and access masks and
    /// layouts, pipelines with their specialization, descriptor sets, dispatches, copies,
    /// timestamps) and the GPU time of each pass.
    #[arg(long)]
    trace: bool,
    /// Write the same trace as JSON (an array, one frame per path).
    #[arg(long, value_name = "FILE")]
    trace_json: Option<PathBuf>,
}

impl TraceArgs {
    fn wanted(&self) -> bool {
        self.trace || self.trace_json.is_some()
    }

    /// Prints the traces (to stderr under `--json`) and writes the JSON file.
    fn emit(&self, global: &GlobalArgs, traces: &[FrameTrace]) -> Result<()> {
        if self.trace {
            for t in traces {
                if global.json {
                    eprint!("{t}");
                } else {
                    print!("{t}");
                }
            }
        }
        if let Some(path) = &self.trace_json {
            std::fs::write(path, serde_json::to_string_pretty(traces)? + "\n")
                .with_context(|| format!("writing {}", path.display()))?;
        }
        Ok(())
    }
}

/// `--path` of `vkdvr render`.
#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
enum PathArg {
    /// Image-order ray casting.
    Raycast,
    /// Object-order slice compositing with the scene's [slice] settings.
    Slice,
    /// Both, one image each.
    Both,
}

#[derive(Serialize)]
struct BenchSummary {
    scene: String,
    device: String,
    path: &'static str,
    width: u32,
    height: u32,
    runs: usize,
    gpu_ms_median: Option<f64>,
    gpu_ms_min: Option<f64>,
    gpu_ms_max: Option<f64>,
    wall_ms_median: f64,
    samples: u64,
    samples_per_second_median: Option<f64>,
    /// The frame's passes (clear, dispatches, output) in the order recorded, each with the median
    /// of its GPU times over the timed runs; empty without timestamps. The frame's GPU time is
    /// its rendering passes': the output (and a streamed frame's waits) are outside it.
    passes: Vec<PassSummary>,
    /// The step chosen from `--step-error` or `[render] step_error`; absent without one.
    #[serde(skip_serializing_if = "Option::is_none")]
    step_choice: Option<StepChoiceSummary>,
}

/// One pass of the benched frame: its name (the trace's) and the median of its GPU times.
#[derive(Serialize)]
struct PassSummary {
    name: String,
    gpu_ms_median: f64,
}

/// The median GPU time of each pass over `frames`' pass timings, in the order the passes were
/// first recorded; a pass that recurs in a frame (a streamed frame's waits) counts once a frame,
/// with its times summed.
fn pass_medians(frames: &[Vec<vkdvr::render::PassTiming>]) -> Vec<PassSummary> {
    let mut names: Vec<&str> = Vec::new();
    for pass in frames.iter().flatten() {
        if !names.contains(&pass.name.as_str()) {
            names.push(&pass.name);
        }
    }
    names
        .into_iter()
        .map(|name| {
            let times: Vec<f64> = frames
                .iter()
                .filter(|passes| passes.iter().any(|p| p.name == name))
                .map(|passes| passes.iter().filter(|p| p.name == name).map(|p| p.gpu_ns as f64 * 1e-6).sum())
                .collect();
            PassSummary { name: name.to_string(), gpu_ms_median: median(&times) }
        })
        .collect()
}

/// What the step rule measured and chose (`vkdvr::render::StepChoice`), for the JSON summaries.
#[derive(Serialize)]
struct StepChoiceSummary {
    budget: f64,
    /// The scene's step, world units.
    base_step: f64,
    /// The chosen multiple of it, and the step.
    multiple: f64,
    step: f64,
    /// The chosen step's estimated RGB RMSE.
    estimate: f64,
    /// Frames rendered to choose, and their GPU time together.
    frames: usize,
    gpu_ms: Option<f64>,
    /// Every multiple measured: multiple, estimate, pilot multiple, GPU ms, samples.
    rungs: Vec<StepRungSummary>,
    /// The filter rendered with: the scene's, or the one `--step-filter fastest` chose.
    filtering: &'static str,
    /// What `--step-filter fastest` measured at the chosen step, the scene's filter first.
    filter_trials: Vec<FilterTrialSummary>,
}

#[derive(Serialize)]
struct FilterTrialSummary {
    filtering: &'static str,
    estimate: f64,
    /// The fastest of its timed frames; null where the filters were not timed.
    gpu_ms: Option<f64>,
}

#[derive(Serialize)]
struct StepRungSummary {
    multiple: f64,
    estimate: f64,
    pilot_multiple: f64,
    gpu_ms: Option<f64>,
    samples: u64,
}

impl StepChoiceSummary {
    fn new(c: &StepChoice) -> Self {
        Self {
            budget: c.budget,
            base_step: c.base_step,
            multiple: c.multiple,
            step: c.step,
            estimate: c.estimate,
            frames: c.frames,
            gpu_ms: c.gpu_ns.map(|ns| ns as f64 * 1e-6),
            rungs: c
                .rungs
                .iter()
                .map(|r| StepRungSummary {
                    multiple: r.multiple,
                    estimate: r.estimate,
                    pilot_multiple: r.pilot_multiple,
                    gpu_ms: r.gpu_ns.map(|ns| ns as f64 * 1e-6),
                    samples: r.samples,
                })
                .collect(),
            filtering: c.filtering.name(),
            filter_trials: c
                .filter_trials
                .iter()
                .map(|t| FilterTrialSummary {
                    filtering: t.filtering.name(),
                    estimate: t.estimate,
                    gpu_ms: t.gpu_ns.map(|ns| ns as f64 * 1e-6),
                })
                .collect(),
        }
    }
}

/// Applies the scene's step budget (`--step-error` or `[render] step_error`): chooses the step
/// on the ray caster for the scene's camera and size and puts it in the scene's settings; prints
/// what it measured (to stderr under --json, whose stdout is the summary). `slices`: the slice
/// path renders too, so its slabs must follow the step.
fn apply_step_error(
    global: &GlobalArgs,
    renderer: &mut Renderer,
    resources: &SceneResources,
    scene: &mut Scene,
    slices: bool,
) -> Result<Option<StepChoice>> {
    let Some(rule) = scene.step_rule() else { return Ok(None) };
    anyhow::ensure!(
        !(slices && matches!(scene.slice.geometry, SliceGeometry::ObjectAligned { .. })),
        "a step error budget sets the step, and slices of [slice] geometry = \"object\" are spaced by slices per \
         voxel, not by the step: use geometry = \"object-step\" or \"view\", or the ray caster"
    );
    let frame = scene.frame(&RenderPath::RayCast);
    let choice = choose_step(renderer, resources, &frame, &rule)?;
    if global.json {
        eprint!("{}", choice.describe());
    } else {
        print!("{}", choice.describe());
    }
    scene.settings = choice.apply(&scene.settings);
    Ok(Some(choice))
}

/// The median of a non-empty slice (sorted copy; mean of the middle two for even lengths).
fn median(values: &[f64]) -> f64 {
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// `vkdvr bench --bricks`: the scene in one image against bricks of each size, both paths,
/// runs interleaved (one of each configuration per round), as Markdown rows: GPU and wall
/// medians, the per-round ratio bricked / one image (median, min–max), and what the bricks hold.
fn brick_bench(global: &GlobalArgs, scene: &Scene, runs: usize, warmup: usize, sizes: &[u32]) -> Result<()> {
    anyhow::ensure!(runs > 0, "--runs must be at least 1");
    let ctx = context(global)?;
    // The bricked configurations get --memory-budget (a small one streams them); the single
    // image keeps the default budget.
    let storage = |brick_size: Option<u32>| vkdvr::render::bricks::VolumeStorage {
        brick_size,
        memory_budget: if brick_size.is_some() { global.memory_budget } else { None },
    };
    let mut configs = Vec::new();
    for brick in std::iter::once(None).chain(sizes.iter().map(|&b| Some(b))) {
        let start = Instant::now();
        let r = SceneResources::with_storage(
            &ctx,
            &scene.volume,
            &scene.transfer_function,
            scene.settings.lut_resolution,
            &storage(brick),
        )?;
        configs.push((r, start.elapsed().as_secs_f64() * 1e3));
    }
    let mut renderer = Renderer::new(&ctx)?;
    println!(
        "| scene | path | bricks | slots (constant bricks) | resident MiB | setup ms | GPU ms median | wall ms median | bricked / one image, GPU (median, min-max) |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    for path in [scene_path(scene, false), scene_path(scene, true)] {
        for _ in 0..warmup {
            for (r, _) in &configs {
                render_path(&mut renderer, &path, r, scene)?;
            }
        }
        let mut gpu: Vec<Vec<f64>> = vec![Vec::new(); configs.len()];
        let mut wall: Vec<Vec<f64>> = vec![Vec::new(); configs.len()];
        let mut images = vec![Vec::new(); configs.len()];
        for round in 0..runs {
            for (i, (r, _)) in configs.iter().enumerate() {
                let (out, _) = render_path(&mut renderer, &path, r, scene)?;
                gpu[i].push(out.gpu_ns.context("bench --bricks needs GPU timestamps")? as f64 * 1e-6);
                wall[i].push(out.wall.as_secs_f64() * 1e3);
                if round == 0 {
                    images[i] = out.pixels;
                }
            }
        }
        let name = if matches!(path, RenderPath::RayCast) { "ray casting" } else { "slices" };
        for (i, (r, setup_ms)) in configs.iter().enumerate() {
            let (bricks, slots) = match r.bricks() {
                None => ("one image".to_string(), "-".to_string()),
                Some(b) => (
                    format!("{} of {}^3{}", b.bricks(), b.brick_size, if b.streamed { ", streamed" } else { "" }),
                    format!("{} ({})", b.slots, b.constant_bricks),
                ),
            };
            let ratio = if i == 0 {
                "-".to_string()
            } else {
                let p = PairRatio::new(&gpu[i], &gpu[0]).context("timings")?;
                let same = images[i] == images[0];
                format!("{:.3} ({:.3}-{:.3}){}", p.median, p.min, p.max, if same { "" } else { "; image differs" })
            };
            println!(
                "| {} | {name} | {bricks} | {slots} | {:.1} | {setup_ms:.0} | {:.1} | {:.1} | {ratio} |",
                scene.name,
                r.resident_volume_bytes() as f64 / (1 << 20) as f64,
                median(&gpu[i]),
                median(&wall[i]),
            );
        }
    }
    report_validation(&ctx);
    Ok(())
}

fn bench(global: &GlobalArgs, scene: &mut Scene, runs: usize, warmup: usize) -> Result<()> {
    anyhow::ensure!(runs > 0, "--runs must be at least 1");
    let ctx = context(global)?;
    let resources = scene_resources(global, &ctx, scene)?;
    let mut renderer = Renderer::new(&ctx)?;
    let step_choice = apply_step_error(global, &mut renderer, &resources, scene, false)?;
    let scene = &*scene;
    for _ in 0..warmup {
        render_path(&mut renderer, &RenderPath::RayCast, &resources, scene)?;
    }
    let mut gpu = Vec::new();
    let mut wall = Vec::new();
    let mut samples = 0;
    let mut passes = Vec::new();
    for _ in 0..runs {
        let (out, _) = render_path(&mut renderer, &RenderPath::RayCast, &resources, scene)?;
        if let Some(ns) = out.gpu_ns {
            gpu.push(ns as f64 * 1e-6);
        }
        wall.push(out.wall.as_secs_f64() * 1e3);
        samples = out.samples;
        passes.push(out.passes);
    }
    let gpu_median = (!gpu.is_empty()).then(|| median(&gpu));
    let summary = BenchSummary {
        scene: scene.name.clone(),
        device: ctx.device_info().name.clone(),
        path: "raycast",
        width: scene.width,
        height: scene.height,
        runs,
        gpu_ms_median: gpu_median,
        gpu_ms_min: gpu.iter().copied().reduce(f64::min),
        gpu_ms_max: gpu.iter().copied().reduce(f64::max),
        wall_ms_median: median(&wall),
        samples,
        samples_per_second_median: gpu_median.map(|ms| samples as f64 / (ms * 1e-3)),
        passes: pass_medians(&passes),
        step_choice: step_choice.as_ref().map(StepChoiceSummary::new),
    };
    if global.json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
        println!("bench `{}` on {}: {} runs after {warmup} warm-up", summary.scene, summary.device, runs);
        if let (Some(med), Some(lo), Some(hi)) = (summary.gpu_ms_median, summary.gpu_ms_min, summary.gpu_ms_max) {
            println!("  GPU time  median {med:.2} ms (min {lo:.2}, max {hi:.2})");
        }
        println!("  wall time median {:.2} ms", summary.wall_ms_median);
        match summary.samples_per_second_median {
            Some(sps) => println!("  samples   {} per frame, {:.1} M samples/s", samples, sps * 1e-6),
            None => println!("  samples   {samples} per frame"),
        }
        for pass in &summary.passes {
            println!("  pass      {:.3} ms median  {}", pass.gpu_ms_median, pass.name);
        }
    }
    report_validation(&ctx);
    Ok(())
}

#[derive(Serialize)]
struct RenderSummary {
    scene: String,
    device: String,
    device_type: String,
    driver: String,
    path: &'static str,
    width: u32,
    height: u32,
    voxels: [u32; 3],
    voxel_type: &'static str,
    gpu_ns: Option<u64>,
    gpu_ms: Option<f64>,
    wall_ms: f64,
    upload_ms: f64,
    samples: u64,
    samples_per_second: Option<f64>,
    readback: vkdvr::vk::transfer::TransferPath,
    /// The box the volume fills: "cells" or "voxel-centres".
    box_convention: vkdvr::scene::BoxConvention,
    /// The frame of the scene's coordinates: "world" (the file's placement) or "index".
    frame: vkdvr::scene::SceneFrame,
    /// The world's axes: "lps", "ras" or "unnamed".
    space: vkdvr::scene::Space,
    /// The anatomical directions the index axes of the grid as rendered point to (e.g. "LPS"; a
    /// left-handed file's grid is rendered with one axis reversed), where the world has them.
    orientation: Option<String>,
    output: PathBuf,
    /// The slice path's settings and slab plan (slice renders only).
    #[serde(skip_serializing_if = "Option::is_none")]
    slice: Option<SliceSummary>,
    /// Bytes of the volume's device images (image or brick atlas, page table, packed copy).
    volume_bytes_resident: u64,
    /// The memory budget they were fitted to.
    memory_budget: u64,
    /// How the volume is bricked; null for one image.
    bricks: Option<BricksSummary>,
    /// True when the voxels stay in their file and are read brick by brick (out of core).
    out_of_core: bool,
    /// The process's peak resident host memory so far (`VmHWM`), where the system says.
    host_peak_bytes: Option<u64>,
    /// The step chosen from `--step-error` or `[render] step_error`; absent without one.
    #[serde(skip_serializing_if = "Option::is_none")]
    step_choice: Option<StepChoiceSummary>,
}

/// The peak resident memory of this process (`VmHWM` of `/proc/self/status`).
fn host_peak_bytes() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    line.split_whitespace().nth(1)?.parse::<u64>().ok()?.checked_mul(1024)
}

/// A bricked volume in the JSON summary.
#[derive(Serialize, Clone)]
struct BricksSummary {
    /// Bricks in the grid, and the grid.
    count: u64,
    grid: [u32; 3],
    /// Voxels per brick side (slots have one more: the apron).
    brick_size: u32,
    /// Bricks holding one value, sharing a slot per value.
    constant: u64,
    /// Atlas slots in use and the atlas's texels per axis.
    slots: u32,
    atlas: [u32; 3],
    /// Why the volume is bricked.
    reason: String,
    /// True when not every brick fits the budget: the atlas is refilled by each frame.
    streamed: bool,
}

impl BricksSummary {
    fn new(b: &vkdvr::render::bricks::BrickLayout) -> Self {
        Self {
            count: b.bricks(),
            grid: b.grid,
            brick_size: b.brick_size,
            constant: b.constant_bricks,
            slots: b.slots,
            atlas: b.atlas_dims(),
            reason: b.reason.to_string(),
            streamed: b.streamed,
        }
    }
}

/// The slice settings of a render and what its plan made of them.
#[derive(Serialize, Clone)]
struct SliceSummary {
    geometry: &'static str,
    slices_per_voxel: Option<u32>,
    order: &'static str,
    /// K, or "all".
    slices_per_dispatch: serde_json::Value,
    accumulator: &'static str,
    /// Slicing axis ("x", "y", "z") of object-aligned slabs.
    axis: Option<&'static str>,
    /// Slabs traversed and dispatches recorded.
    slices: u32,
    dispatches: u32,
    /// Slab thickness along the normal, world units.
    slab_thickness: f64,
    #[serde(skip)]
    k: u32,
}

impl SliceSummary {
    fn new(settings: &SliceSettings, plan: &SlicePlan) -> Self {
        let k = settings.slices_per_dispatch;
        Self {
            geometry: geometry_name(settings.geometry),
            slices_per_voxel: match settings.geometry {
                SliceGeometry::ObjectAligned { slices_per_voxel } => Some(slices_per_voxel),
                SliceGeometry::ObjectAlignedAtStep | SliceGeometry::ViewAligned => None,
            },
            order: order_name(settings.order),
            slices_per_dispatch: if k == SliceSettings::WHOLE_VOLUME { "all".into() } else { k.into() },
            accumulator: accumulator_name(settings.accumulator),
            axis: plan.axis.and_then(|a| ["x", "y", "z"].get(a).copied()),
            slices: plan.slices,
            dispatches: plan.dispatches,
            slab_thickness: plan.thickness,
            k,
        }
    }

    /// One line for the text summaries.
    fn describe(&self) -> String {
        let r = self.slices_per_voxel.map_or(String::new(), |r| format!(", {r} per voxel"));
        let axis = self.axis.map_or(String::new(), |a| format!(" along {a}"));
        format!(
            "{}{axis}{r}, {} slabs of {:.4} world units, K = {} ({} dispatches), {}, {}",
            self.geometry,
            self.slices,
            self.slab_thickness,
            k_label(self.k),
            self.dispatches,
            self.accumulator.to_uppercase(),
            self.order
        )
    }
}

/// `out.png` → `out-raycast.png` (the suffix before the extension).
fn with_suffix(path: &Path, suffix: &str) -> PathBuf {
    let stem = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    let name = match path.extension() {
        Some(ext) => format!("{stem}-{suffix}.{}", ext.to_string_lossy()),
        None => format!("{stem}-{suffix}"),
    };
    path.with_file_name(name)
}

/// The scene's frame on `path`: for slices, the scene's [slice] settings.
fn scene_path(scene: &Scene, slice: bool) -> RenderPath {
    if slice {
        RenderPath::Slices(scene.slice)
    } else {
        RenderPath::RayCast
    }
}

/// Renders `scene` on `path`; for slices also returns the settings and the slab plan.
fn render_path(
    renderer: &mut Renderer,
    path: &RenderPath,
    resources: &SceneResources,
    scene: &Scene,
) -> Result<(RenderOutput, Option<SliceSummary>)> {
    let out = renderer.render(path, resources, &scene.camera, &scene.settings, scene.width, scene.height)?;
    // The settings as asked (K = "all" stays "all"; the plan says how many dispatches it made).
    let slice = match (&out.plan, path) {
        (FramePlan::Slices { slabs, .. }, RenderPath::Slices(asked)) => Some(SliceSummary::new(asked, slabs)),
        _ => None,
    };
    Ok((out, slice))
}

fn context(global: &GlobalArgs) -> Result<Arc<GpuContext>> {
    Ok(GpuContext::new(&context_options(global)?)?)
}

/// The context options of the environment and the global flags.
fn context_options(global: &GlobalArgs) -> Result<ContextOptions> {
    let mut options = ContextOptions::from_env()?;
    if global.validation {
        options.validation = Validation::IfAvailable;
    }
    if let Some(d) = &global.device {
        options.device_selector = Some(d.clone());
    }
    if let Some(t) = global.transfer {
        options.transfer = match t {
            TransferArg::Auto => TransferMode::Auto,
            TransferArg::Staged => TransferMode::Staged,
            TransferArg::Direct => TransferMode::Direct,
        };
    }
    if let Some(path) = &global.pipeline_cache {
        options.pipeline_cache = Some(path.clone());
    }
    Ok(options)
}

/// The paths `--path` asks for.
fn paths_of(path: PathArg, scene: &Scene) -> Vec<RenderPath> {
    match path {
        PathArg::Raycast => vec![scene_path(scene, false)],
        PathArg::Slice => vec![scene_path(scene, true)],
        PathArg::Both => vec![scene_path(scene, false), scene_path(scene, true)],
    }
}

fn render_scene(
    global: &GlobalArgs,
    scene: &mut Scene,
    output: &Path,
    explain: bool,
    path: PathArg,
    trace: &TraceArgs,
) -> Result<()> {
    let ctx = context(global)?;
    let upload_start = Instant::now();
    let resources = scene_resources(global, &ctx, scene)?;
    let upload_ms = upload_start.elapsed().as_secs_f64() * 1e3;
    let mut renderer = Renderer::new(&ctx)?;
    let step_choice = apply_step_error(global, &mut renderer, &resources, scene, path != PathArg::Raycast)?;
    let scene = &*scene;
    let paths = paths_of(path, scene);
    renderer.set_tracing(trace.wanted());
    let info = ctx.device_info();
    let mut summaries = Vec::new();
    let mut traces = Vec::new();
    for p in &paths {
        if explain {
            let frame = scene.frame(p);
            let plan = renderer.plan(&resources, &frame)?;
            let mut text = plan.explain(&resources, scene.width, scene.height);
            if let (FramePlan::Slices { slabs, .. }, RenderPath::Slices(asked)) = (&plan, p) {
                text.push_str(&format!("slice plan: {}\n", SliceSummary::new(asked, slabs).describe()));
            }
            // Both paths dispatch only the pixels that can see the volume (the rest get a
            // missing ray's result); the ray caster all of them where that is most of the image.
            let r = renderer.dispatched_pixels(&resources, &frame)?;
            text.push_str(&format!(
                "  pixels dispatched: [{}, {}) x [{}, {}) ({} of {})\n",
                r.x0,
                r.x1,
                r.y0,
                r.y1,
                r.pixel_count(),
                scene.width as u64 * scene.height as u64
            ));
            if global.json {
                eprint!("{text}");
            } else {
                print!("{text}");
            }
        }
        let (mut out, slice) = render_path(&mut renderer, p, &resources, scene)?;
        traces.extend(out.trace.take());
        let out_path = if paths.len() > 1 { with_suffix(output, p.name()) } else { output.to_path_buf() };
        out.save(&out_path)?;
        summaries.push(RenderSummary {
            scene: scene.name.clone(),
            device: info.name.clone(),
            device_type: info.type_name().into(),
            driver: info.driver.clone(),
            path: p.name(),
            width: out.width,
            height: out.height,
            voxels: scene.volume.dims(),
            voxel_type: scene.volume.voxel_type().name(),
            gpu_ns: out.gpu_ns,
            gpu_ms: out.gpu_ns.map(|ns| ns as f64 * 1e-6),
            wall_ms: out.wall.as_secs_f64() * 1e3,
            upload_ms,
            samples: out.samples,
            samples_per_second: out.samples_per_second(),
            readback: out.readback,
            box_convention: scene.settings.box_convention,
            frame: scene.frame,
            space: scene.volume.placement().space,
            orientation: scene.volume.placement().orientation_code(),
            output: out_path,
            slice,
            volume_bytes_resident: resources.resident_volume_bytes(),
            memory_budget: resources.memory_budget(),
            bricks: resources.bricks().map(BricksSummary::new),
            out_of_core: scene.volume.is_out_of_core(),
            host_peak_bytes: host_peak_bytes(),
            step_choice: step_choice.as_ref().map(StepChoiceSummary::new),
        });
    }
    if global.json {
        match summaries.as_slice() {
            [one] => println!("{}", serde_json::to_string_pretty(one)?),
            many => println!("{}", serde_json::to_string_pretty(many)?),
        }
    } else {
        for summary in &summaries {
            let d = summary.voxels;
            let how = match summary.path {
                "slice" => "slice compositing",
                _ => "ray casting",
            };
            println!(
                "rendered `{}` ({}x{}x{} {}) by {how} on {} ({})",
                summary.scene, d[0], d[1], d[2], summary.voxel_type, summary.device, summary.device_type
            );
            println!("  image     {}x{} -> {}", summary.width, summary.height, summary.output.display());
            if let Some(slice) = &summary.slice {
                println!("  slices    {}", slice.describe());
            }
            match summary.gpu_ms {
                Some(ms) => println!("  GPU time  {ms:.2} ms (timestamps)"),
                None => println!("  GPU time  unavailable (no timestamps on this queue)"),
            }
            println!("  wall time {:.2} ms render, {:.2} ms upload", summary.wall_ms, summary.upload_ms);
            match summary.samples_per_second {
                Some(sps) => println!("  samples   {} ({:.1} M samples/s)", summary.samples, sps * 1e-6),
                None => println!("  samples   {}", summary.samples),
            }
            let storage = match &summary.bricks {
                None => "one image".to_string(),
                Some(b) => format!(
                    "{} bricks of {}^3 in {} atlas slots{} ({})",
                    b.count,
                    b.brick_size,
                    b.slots,
                    if b.streamed { ", streamed each frame" } else { "" },
                    b.reason
                ),
            };
            println!(
                "  volume    {storage}, {} bytes resident of a {}-byte budget",
                summary.volume_bytes_resident, summary.memory_budget
            );
            if summary.out_of_core {
                let peak = summary
                    .host_peak_bytes
                    .map_or("unknown".into(), |b| format!("{:.1} MiB", b as f64 / (1 << 20) as f64));
                println!("  host      voxels read from the file brick by brick (out of core), peak resident {peak}");
            }
        }
    }
    trace.emit(global, &traces)?;
    report_validation(&ctx);
    Ok(())
}

/// One path's measurements in `vkdvr compare`.
#[derive(Serialize)]
struct PathTiming {
    path: &'static str,
    gpu_ms_median: Option<f64>,
    gpu_ms_min: Option<f64>,
    gpu_ms_max: Option<f64>,
    wall_ms_median: f64,
    samples: u64,
    #[serde(skip_serializing_if = "Option::is_none")]
    output: Option<PathBuf>,
    #[serde(skip_serializing_if = "Option::is_none")]
    slice: Option<SliceSummary>,
}

/// The difference between the two images of `vkdvr compare`, over all pixel-channels.
#[derive(Serialize)]
struct ImageDifference {
    /// RMSE over the RGB channels.
    rmse: f64,
    /// Largest absolute RGB difference.
    max_abs: f64,
    /// Largest absolute difference in alpha (1 − T).
    alpha_max_abs: f64,
    /// Fraction of RGB pixel-channels differing by more than half an 8-bit level.
    frac_over_half_level: f64,
}

/// The slice path's GPU time over the ray caster's, per interleaved pair of runs: one pair is
/// two renders back to back, so load that drifts on a shared machine affects both alike.
#[derive(Serialize)]
struct PairRatio {
    /// Median over the pairs.
    median: f64,
    /// Smallest and largest ratio of a pair.
    min: f64,
    max: f64,
    /// False when the min–max interval contains 1: which path is faster is not resolved.
    resolved: bool,
}

impl PairRatio {
    /// `None` without GPU times.
    fn new(numerator: &[f64], denominator: &[f64]) -> Option<Self> {
        let ratios: Vec<f64> = numerator.iter().zip(denominator).map(|(a, b)| a / b).collect();
        if ratios.is_empty() || numerator.len() != denominator.len() {
            return None;
        }
        let min = ratios.iter().copied().fold(f64::INFINITY, f64::min);
        let max = ratios.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        Some(Self { median: median(&ratios), min, max, resolved: min > 1.0 || max < 1.0 })
    }

    fn describe(&self) -> String {
        let verdict = if !self.resolved {
            "not resolved: the interval contains 1"
        } else if self.max < 1.0 {
            "slices faster"
        } else {
            "ray casting faster"
        };
        format!("{:.3} (min {:.3}, max {:.3} over the pairs; {verdict})", self.median, self.min, self.max)
    }
}

#[derive(Serialize)]
struct CompareSummary {
    scene: String,
    device: String,
    width: u32,
    height: u32,
    runs: usize,
    warmup: usize,
    raycast: PathTiming,
    slice: PathTiming,
    /// Slice GPU time / ray-casting GPU time, per interleaved pair.
    slice_over_raycast: Option<PairRatio>,
    difference: ImageDifference,
    /// The step chosen from `--step-error` or `[render] step_error` (both paths render at it);
    /// absent without one.
    #[serde(skip_serializing_if = "Option::is_none")]
    step_choice: Option<StepChoiceSummary>,
}

/// `vkdvr compare`: both paths on one scene, warm-up then interleaved timed runs.
fn compare(
    global: &GlobalArgs,
    scene: &mut Scene,
    runs: usize,
    warmup: usize,
    output: Option<&Path>,
    trace: &TraceArgs,
) -> Result<()> {
    anyhow::ensure!(runs > 0, "--runs must be at least 1");
    let ctx = context(global)?;
    let resources = scene_resources(global, &ctx, scene)?;
    let mut renderer = Renderer::new(&ctx)?;
    let step_choice = apply_step_error(global, &mut renderer, &resources, scene, true)?;
    let scene = &*scene;
    let paths = [scene_path(scene, false), scene_path(scene, true)];
    for _ in 0..warmup {
        for p in &paths {
            render_path(&mut renderer, p, &resources, scene)?;
        }
    }
    let mut gpu: [Vec<f64>; 2] = [Vec::new(), Vec::new()];
    let mut wall: [Vec<f64>; 2] = [Vec::new(), Vec::new()];
    let mut last: [Option<(RenderOutput, Option<SliceSummary>)>; 2] = [None, None];
    for _ in 0..runs {
        for (i, p) in paths.iter().enumerate() {
            let (out, slice) = render_path(&mut renderer, p, &resources, scene)?;
            if let Some(ns) = out.gpu_ns {
                gpu[i].push(ns as f64 * 1e-6);
            }
            wall[i].push(out.wall.as_secs_f64() * 1e3);
            last[i] = Some((out, slice));
        }
    }
    let [Some((ray_out, _)), Some((slice_out, slice))] = last else {
        anyhow::bail!("no timed run");
    };
    if trace.wanted() {
        // One more frame per path, traced, so describing commands costs the timed runs nothing.
        renderer.set_tracing(true);
        let mut traces = Vec::new();
        for p in &paths {
            let (mut out, _) = render_path(&mut renderer, p, &resources, scene)?;
            traces.extend(out.trace.take());
        }
        trace.emit(global, &traces)?;
    }
    let mut outputs = [None, None];
    if let Some(o) = output {
        for (i, (p, out)) in paths.iter().zip([&ray_out, &slice_out]).enumerate() {
            let path = with_suffix(o, p.name());
            out.save(&path)?;
            outputs[i] = Some(path);
        }
    }
    let [ray_path, slice_path] = outputs;
    let timing = |i: usize, out: &RenderOutput, output: Option<PathBuf>, slice: Option<SliceSummary>| PathTiming {
        path: paths[i].name(),
        gpu_ms_median: (gpu[i].len() == runs).then(|| median(&gpu[i])),
        gpu_ms_min: gpu[i].iter().copied().reduce(f64::min),
        gpu_ms_max: gpu[i].iter().copied().reduce(f64::max),
        wall_ms_median: median(&wall[i]),
        samples: out.samples,
        output,
        slice,
    };
    let (rmse, max_abs) = image_difference(&ray_out.pixels, &slice_out.pixels);
    let alpha_max_abs = ray_out
        .pixels
        .iter()
        .zip(&slice_out.pixels)
        .map(|(a, b)| (a[3] as f64 - b[3] as f64).abs())
        .fold(0.0, f64::max);
    let channels = ray_out.pixels.len().max(1) * 3;
    let over = ray_out
        .pixels
        .iter()
        .zip(&slice_out.pixels)
        .flat_map(|(a, b)| (0..3).map(move |c| (a[c] as f64 - b[c] as f64).abs()))
        .filter(|&d| d > 1.0 / 510.0)
        .count();
    let summary = CompareSummary {
        scene: scene.name.clone(),
        device: ctx.device_info().name.clone(),
        width: scene.width,
        height: scene.height,
        runs,
        warmup,
        raycast: timing(0, &ray_out, ray_path, None),
        slice: timing(1, &slice_out, slice_path, slice),
        slice_over_raycast: PairRatio::new(&gpu[1], &gpu[0]),
        step_choice: step_choice.as_ref().map(StepChoiceSummary::new),
        difference: ImageDifference {
            rmse,
            max_abs,
            alpha_max_abs,
            frac_over_half_level: over as f64 / channels as f64,
        },
    };
    if global.json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
        println!(
            "compare `{}` at {}x{} on {}: {runs} interleaved timed runs per path after {warmup} warm-up",
            summary.scene, summary.width, summary.height, summary.device
        );
        for t in [&summary.raycast, &summary.slice] {
            let gpu = match (t.gpu_ms_median, t.gpu_ms_min, t.gpu_ms_max) {
                (Some(m), Some(lo), Some(hi)) => format!("GPU {m:.2} ms (min {lo:.2}, max {hi:.2})"),
                _ => "GPU time unavailable".into(),
            };
            println!("  {:<8} {gpu}, wall {:.2} ms, {} samples", t.path, t.wall_ms_median, t.samples);
            if let Some(s) = &t.slice {
                println!("           {}", s.describe());
            }
            if let Some(o) = &t.output {
                println!("           -> {}", o.display());
            }
        }
        if let Some(r) = &summary.slice_over_raycast {
            println!("  slice / raycast GPU time per pair: {}", r.describe());
        }
        let d = &summary.difference;
        println!(
            "  difference (slice − raycast, linear RGB): RMSE {:.3e}, max abs {:.3e}, alpha max abs {:.3e}, {:.2} % of \
             channels off by more than 1/510",
            d.rmse,
            d.max_abs,
            d.alpha_max_abs,
            100.0 * d.frac_over_half_level
        );
    }
    report_validation(&ctx);
    Ok(())
}

fn plan_bench(global: &GlobalArgs, scenes: &[PathBuf], runs: usize, output: &Path, size: Option<u32>) -> Result<()> {
    anyhow::ensure!(runs > 0 && !scenes.is_empty(), "give at least one scene and one run");
    let ctx = context(global)?;
    let mut table = String::from(
        "| scene | features on | specialized GPU ms (median) | unspecialized GPU ms (median) | saving |\n|---|---|---|---|---|\n",
    );
    for path in scenes {
        let mut scene = Scene::load(path).with_context(|| format!("loading {}", path.display()))?;
        anyhow::ensure!(
            scene.step_error.is_none() && scene.step_filter == vkdvr::render::FilterChoice::Scene,
            "{}: plan-bench times each scene at its own step and filter; it does not take [render] step_error or \
             step_filter",
            path.display()
        );
        if let Some(s) = size {
            scene.width = s;
            scene.height = s;
        }
        let resources = scene_resources(global, &ctx, &scene)?;
        let mut renderer = Renderer::new(&ctx)?;
        let frame = scene.frame(&RenderPath::RayCast);
        let features = renderer.plan(&resources, &frame)?.features_on().join(", ");
        let mut times = [Vec::new(), Vec::new()];
        // Warm both pipelines, then interleave so load changes hit both alike.
        for round in 0..=runs {
            for (k, unspecialized) in [false, true].into_iter().enumerate() {
                renderer.set_unspecialized(unspecialized);
                let (out, _) = render_path(&mut renderer, &RenderPath::RayCast, &resources, &scene)?;
                if round > 0 {
                    times[k].push(out.gpu_ns.map_or(out.wall.as_secs_f64() * 1e3, |ns| ns as f64 * 1e-6));
                }
            }
        }
        let (spec, generic) = (median(&times[0]), median(&times[1]));
        let line = format!(
            "| {} | {} | {spec:.2} | {generic:.2} | {:+.1} % |\n",
            scene.name,
            features,
            100.0 * (generic - spec) / generic
        );
        if !global.json {
            print!("{line}");
        }
        table.push_str(&line);
    }
    let info = ctx.device_info();
    let report = format!(
        "# What specialization saves\n\nGenerated by `vkdvr plan-bench` on {} ({}), {runs} interleaved timed runs per \
         pipeline after one warm-up, median GPU time from timestamps. \"Unspecialized\" is the same scene rendered by a \
         pipeline with every feature compiled in and switched at run time from a uniform (`UBER`); \"specialized\" \
         compiles in only the scene's plan. Lavapipe timings vary by 10-25 % between runs on a shared machine: compare \
         within a row.\n\n{table}",
        info.name,
        info.type_name()
    );
    if let Some(dir) = output.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)?;
    }
    std::fs::write(output, report).with_context(|| format!("writing {}", output.display()))?;
    if !global.json {
        println!("wrote {}", output.display());
    }
    report_validation(&ctx);
    Ok(())
}

fn report_validation(ctx: &GpuContext) {
    if ctx.validation_enabled() {
        let r = ctx.validation_report();
        eprintln!("validation: {} error(s), {} warning(s)", r.errors(), r.warnings());
    }
}

fn devices(global: &GlobalArgs) -> Result<()> {
    let mut options = ContextOptions::from_env()?;
    if let Some(d) = &global.device {
        options.device_selector = Some(d.clone());
    }
    let list = vkdvr::vk::list_devices(&options)?;
    if global.json {
        println!("{}", serde_json::to_string_pretty(&list)?);
        return Ok(());
    }
    if list.is_empty() {
        println!("no Vulkan devices (install a driver, e.g. `apt-get install mesa-vulkan-drivers`)");
    }
    for d in &list {
        let status = if d.chosen {
            "usable, chosen".to_string()
        } else if d.problems.is_empty() {
            "usable".to_string()
        } else {
            format!("not usable: {}", d.problems.join("; "))
        };
        println!("[{}] {} ({}, Vulkan {}, {}): {status}", d.index, d.name, d.device_type, d.api_version, d.driver);
    }
    Ok(())
}

/// `vkdvr stress`: runs [`vkdvr::stress::run_matrix`] and writes its report.
fn stress(global: &GlobalArgs, output: &Path, reduced: bool) -> Result<()> {
    let ctx = context(global)?;
    let limits = &ctx.device_info().limits;
    let (dim3d, bits) = (limits.max_image_dimension3_d, limits.sub_texel_precision_bits);
    let options = if reduced {
        vkdvr::stress::MatrixOptions::reduced(dim3d, bits)
    } else {
        vkdvr::stress::MatrixOptions::full(dim3d, bits)
    };
    let quiet = global.json;
    let report = vkdvr::stress::run_matrix(&ctx, &options, |i, n, name| {
        if !quiet {
            eprintln!("[{:>3}/{n}] {name}", i + 1);
        }
    })?;
    std::fs::create_dir_all(output).with_context(|| format!("creating {}", output.display()))?;
    let write = |name: &str, text: String| -> Result<()> {
        let path = output.join(name);
        std::fs::write(&path, text).with_context(|| format!("writing {}", path.display()))
    };
    write("stability.md", report.to_markdown())?;
    write("stability.csv", report.to_csv())?;
    write("stability.json", report.to_json()?)?;
    let failures = report.failures();
    if global.json {
        println!(
            "{}",
            serde_json::json!({ "cases": report.cases.len(), "failures": failures, "seconds": report.seconds })
        );
    } else {
        println!(
            "{} cases in {:.1} s; {} counted failure(s); wrote {}/stability.{{md,csv,json}}",
            report.cases.len(),
            report.seconds,
            failures.len(),
            output.display()
        );
        for f in &failures {
            println!("  FAIL {f}");
        }
    }
    report_validation(&ctx);
    Ok(())
}

fn run(cli: Cli) -> Result<()> {
    let step_error_applies = matches!(
        cli.command,
        None | Some(
            Command::Demo { .. }
                | Command::Render { .. }
                | Command::Bench { .. }
                | Command::Compare { .. }
                | Command::View { .. }
        )
    );
    anyhow::ensure!(
        cli.global.step_error.is_none() || step_error_applies,
        "--step-error is for render, demo, bench, compare and view"
    );
    anyhow::ensure!(
        cli.global.step_filter.is_none() || step_error_applies,
        "--step-filter is for render, demo, bench, compare and view"
    );
    // The flags override the scene's [render] step_error and step_filter.
    let with_budget = |mut scene: Scene| -> Result<Scene> {
        if let Some(budget) = cli.global.step_error {
            StepRule::new(budget).validate().context("--step-error")?;
        }
        scene.override_step_rule(cli.global.step_error, cli.global.step_filter).map_err(anyhow::Error::msg)?;
        Ok(scene)
    };
    match cli.command {
        None => render_scene(
            &cli.global,
            &mut with_budget(Scene::demo()?)?,
            Path::new("vkdvr-demo.png"),
            false,
            PathArg::Raycast,
            &TraceArgs::default(),
        ),
        Some(Command::Demo { output }) => render_scene(
            &cli.global,
            &mut with_budget(Scene::demo()?)?,
            &output,
            false,
            PathArg::Raycast,
            &TraceArgs::default(),
        ),
        Some(Command::PlanBench { scenes, runs, output, size }) => {
            plan_bench(&cli.global, &scenes, runs, &output, size)
        }
        Some(Command::Render { scene, volume, output, width, height, explain, path, trace }) => {
            let scene = if is_scene_file(&scene) {
                anyhow::ensure!(
                    !volume.any(),
                    "--preset, --tf, --azimuth, --elevation and --size are for volume files; {} is a scene \
                     file, which names its own transfer function, camera and size",
                    scene.display()
                );
                load_sized(&cli.global, &scene, width, height)?
            } else {
                let mut s = volume_scene(&scene, &volume, cli.global.out_of_core)
                    .with_context(|| format!("rendering {}", scene.display()))?;
                s.width = width.unwrap_or(s.width);
                s.height = height.unwrap_or(s.height);
                s
            };
            render_scene(&cli.global, &mut with_budget(scene)?, &output, explain, path, &trace)
        }
        Some(Command::Devices) => devices(&cli.global),
        Some(Command::View { scene, width, height, frames, screenshot, orbit, resize_at, scale }) => {
            let resize_at = match resize_at.as_slice() {
                [] => None,
                [frame, size] => Some((
                    frame.parse().with_context(|| format!("--resize-at frame `{frame}`"))?,
                    parse_size(size).with_context(|| format!("--resize-at size `{size}`"))?,
                )),
                _ => anyhow::bail!("--resize-at takes FRAME WxH"),
            };
            let g = &cli.global;
            let storage = (g.out_of_core, g.memory_budget, g.brick_size);
            if let Some(budget) = g.step_error {
                StepRule::new(budget).validate().context("--step-error")?;
            }
            let step_error = g.step_error;
            let step_filter = g.step_filter;
            let args = viewer::ViewArgs {
                scene,
                width,
                height,
                frames,
                screenshot,
                orbit,
                resize_at,
                scale,
                storage,
                step_error,
                step_filter,
            };
            viewer::run(args, context_options(&cli.global)?)
        }
        Some(Command::Info { file }) => {
            let out_of_core = cli.global.out_of_core.unwrap_or_default();
            let (_, info) = vkdvr::scene::loaders::load_with_options(&file, out_of_core)?;
            if cli.global.json {
                println!("{}", serde_json::to_string_pretty(&InfoSummary::new(&info))?);
            } else {
                print!("{info}");
            }
            Ok(())
        }
        Some(Command::Bench { scene, runs, warmup, bricks }) => {
            let scene = Scene::load_with(&scene, cli.global.out_of_core)
                .with_context(|| format!("loading {}", scene.display()))?;
            if bricks.is_empty() {
                bench(&cli.global, &mut with_budget(scene)?, runs, warmup)
            } else {
                anyhow::ensure!(
                    scene.step_error.is_none() && cli.global.step_error.is_none(),
                    "--bricks times the scene's own step; it does not take a step error budget"
                );
                anyhow::ensure!(
                    scene.step_filter == vkdvr::render::FilterChoice::Scene && cli.global.step_filter.is_none(),
                    "--bricks times the scene's own step and filter; it does not take a step filter"
                );
                brick_bench(&cli.global, &scene, runs, warmup, &bricks)
            }
        }
        Some(Command::Stress { output, reduced }) => stress(&cli.global, &output, reduced),
        Some(Command::Study(args)) => {
            let ctx = context(&cli.global)?;
            study_cli::run(&ctx, &args, cli.global.json)
                .with_context(|| format!("study of {}", args.scene.display()))?;
            report_validation(&ctx);
            Ok(())
        }
        Some(Command::Compare { scene, width, height, runs, warmup, output, trace }) => {
            let scene = load_sized(&cli.global, &scene, width, height)?;
            compare(&cli.global, &mut with_budget(scene)?, runs, warmup, output.as_deref(), &trace)
        }
    }
}

/// `WxH`, both at least 1.
fn parse_size(text: &str) -> Result<(u32, u32)> {
    let (w, h) = text.split_once(['x', 'X']).context("expected WxH")?;
    let (w, h): (u32, u32) = (w.trim().parse()?, h.trim().parse()?);
    anyhow::ensure!(w > 0 && h > 0, "both sides must be at least 1");
    Ok((w, h))
}

/// Loads a scene file and applies `--width` / `--height`.
fn load_sized(global: &GlobalArgs, path: &Path, width: Option<u32>, height: Option<u32>) -> Result<Scene> {
    let mut scene =
        Scene::load_with(path, global.out_of_core).with_context(|| format!("loading {}", path.display()))?;
    if let Some(w) = width {
        scene.width = w;
    }
    if let Some(h) = height {
        scene.height = h;
    }
    Ok(scene)
}

fn main() -> ExitCode {
    env_logger::Builder::from_env(env_logger::Env::default().default_filter_or("warn")).init();
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
