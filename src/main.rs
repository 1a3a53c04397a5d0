//! The `vkdvr` command line.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;
use std::time::Instant;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand, ValueEnum};
use serde::Serialize;

use vkdvr::render::{RayCaster, RenderOutput, SceneResources};
use vkdvr::scene::Scene;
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
        /// The scene (TOML).
        scene: PathBuf,
        /// Output image (.png or .exr).
        #[arg(short, long, default_value = "out.png")]
        output: PathBuf,
        /// Override the scene's image width.
        #[arg(long)]
        width: Option<u32>,
        /// Override the scene's image height.
        #[arg(long)]
        height: Option<u32>,
        /// Print the render plan (features on and off, pipeline, resources and their bytes).
        #[arg(long)]
        explain: bool,
    },
    /// Render the built-in demo scene (what `vkdvr` with no command does).
    Demo {
        /// Output image (.png or .exr).
        #[arg(short, long, default_value = "vkdvr-demo.png")]
        output: PathBuf,
    },
    /// List Vulkan devices and why each is or is not usable.
    Devices,
    /// Print what a volume file holds: format, dims, type, spacing, value range, bytes.
    Info {
        /// NRRD (.nrrd/.nhdr), MetaImage (.mha/.mhd) or NIfTI-1 (.nii/.nii.gz).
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
    },
    /// Error against run time: sweep step, filtering, table size and early termination
    /// against the f64 reference; writes CSV, JSON, a Markdown summary and two plots.
    Study(vkdvr::study::StudyArgs),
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

fn bench(global: &GlobalArgs, scene: &Scene, runs: usize, warmup: usize) -> Result<()> {
    anyhow::ensure!(runs > 0, "--runs must be at least 1");
    let ctx = context(global)?;
    let resources = SceneResources::new(&ctx, &scene.volume, &scene.transfer_function, scene.settings.lut_resolution)?;
    let mut caster = RayCaster::new(&ctx)?;
    for _ in 0..warmup {
        caster.render(&resources, &scene.camera, &scene.settings, scene.width, scene.height)?;
    }
    let mut gpu = Vec::new();
    let mut wall = Vec::new();
    let mut samples = 0;
    for _ in 0..runs {
        let out = caster.render(&resources, &scene.camera, &scene.settings, scene.width, scene.height)?;
        if let Some(ns) = out.gpu_ns {
            gpu.push(ns as f64 * 1e-6);
        }
        wall.push(out.wall.as_secs_f64() * 1e3);
        samples = out.samples;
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
    output: PathBuf,
}

fn context(global: &GlobalArgs) -> Result<Arc<GpuContext>> {
    let mut options = ContextOptions::from_env();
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
    Ok(GpuContext::new(&options)?)
}

fn render_scene(global: &GlobalArgs, scene: &Scene, output: &Path, explain: bool) -> Result<()> {
    let ctx = context(global)?;
    let upload_start = Instant::now();
    let resources = SceneResources::new(&ctx, &scene.volume, &scene.transfer_function, scene.settings.lut_resolution)?;
    let upload_ms = upload_start.elapsed().as_secs_f64() * 1e3;
    let mut caster = RayCaster::new(&ctx)?;
    if explain {
        let plan = caster.plan(&resources, &scene.camera, &scene.settings);
        let text = plan.explain(&scene.volume, scene.settings.lut_resolution, scene.width, scene.height);
        if global.json {
            eprint!("{text}");
        } else {
            print!("{text}");
        }
    }
    let out: RenderOutput = caster.render(&resources, &scene.camera, &scene.settings, scene.width, scene.height)?;
    out.save(output)?;
    let info = ctx.device_info();
    let summary = RenderSummary {
        scene: scene.name.clone(),
        device: info.name.clone(),
        device_type: info.type_name().into(),
        driver: info.driver.clone(),
        path: "raycast",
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
        output: output.to_path_buf(),
    };
    if global.json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
        let d = scene.volume.dims();
        println!(
            "rendered `{}` ({}x{}x{} {}) by ray casting on {} ({})",
            summary.scene, d[0], d[1], d[2], summary.voxel_type, summary.device, summary.device_type
        );
        println!("  image     {}x{} -> {}", out.width, out.height, output.display());
        match summary.gpu_ms {
            Some(ms) => println!("  GPU time  {ms:.2} ms (timestamps)"),
            None => println!("  GPU time  unavailable (no timestamps on this queue)"),
        }
        println!("  wall time {:.2} ms render, {:.2} ms upload", summary.wall_ms, upload_ms);
        match summary.samples_per_second {
            Some(sps) => println!("  samples   {} ({:.1} M samples/s)", out.samples, sps * 1e-6),
            None => println!("  samples   {}", out.samples),
        }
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
        if let Some(s) = size {
            scene.width = s;
            scene.height = s;
        }
        let resources =
            SceneResources::new(&ctx, &scene.volume, &scene.transfer_function, scene.settings.lut_resolution)?;
        let mut caster = RayCaster::new(&ctx)?;
        let features = caster.plan(&resources, &scene.camera, &scene.settings).features_on().join(", ");
        let mut times = [Vec::new(), Vec::new()];
        // Warm both pipelines, then interleave so load changes hit both alike.
        for round in 0..=runs {
            for (k, unspecialized) in [false, true].into_iter().enumerate() {
                caster.set_unspecialized(unspecialized);
                let out = caster.render(&resources, &scene.camera, &scene.settings, scene.width, scene.height)?;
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
    let mut options = ContextOptions::from_env();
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

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        None => render_scene(&cli.global, &Scene::demo()?, Path::new("vkdvr-demo.png"), false),
        Some(Command::Demo { output }) => render_scene(&cli.global, &Scene::demo()?, &output, false),
        Some(Command::PlanBench { scenes, runs, output, size }) => {
            plan_bench(&cli.global, &scenes, runs, &output, size)
        }
        Some(Command::Render { scene, output, width, height, explain }) => {
            let mut scene = Scene::load(&scene).with_context(|| format!("loading {}", scene.display()))?;
            if let Some(w) = width {
                scene.width = w;
            }
            if let Some(h) = height {
                scene.height = h;
            }
            render_scene(&cli.global, &scene, &output, explain)
        }
        Some(Command::Devices) => devices(&cli.global),
        Some(Command::Info { file }) => {
            let info = vkdvr::scene::loaders::describe(&file)?;
            print!("{info}");
            Ok(())
        }
        Some(Command::Bench { scene, runs, warmup }) => {
            let scene = Scene::load(&scene).with_context(|| format!("loading {}", scene.display()))?;
            bench(&cli.global, &scene, runs, warmup)
        }
        Some(Command::Study(args)) => {
            let ctx = context(&cli.global)?;
            vkdvr::study::cli::run(&ctx, &args).with_context(|| format!("study of {}", args.scene.display()))?;
            report_validation(&ctx);
            Ok(())
        }
    }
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
