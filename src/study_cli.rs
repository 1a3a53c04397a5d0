//! The `vkdvr study` subcommand: its arguments, its progress bar, and what it runs (the study
//! itself is the library's [`vkdvr::study`]).

use std::io::IsTerminal;
use std::path::PathBuf;
use std::sync::Arc;

use indicatif::{ProgressBar, ProgressStyle};

use vkdvr::scene::Scene;
use vkdvr::study::plan::{doublings, halvings, plan, PreintegrationSweep, StudyOptions, SweepOptions};
use vkdvr::study::report::write_report;
use vkdvr::study::runner::{run_study, StudyProgress, StudyReport};
use vkdvr::study::transform::quantize_u8;
use vkdvr::vk::GpuContext;
use vkdvr::Result;

/// Arguments of `vkdvr study SCENE.toml -o DIR`.
#[derive(Debug, Clone, clap::Args)]
pub struct StudyArgs {
    /// The scene (TOML): its volume, transfer function, camera and background are used, not
    /// its image size (a study renders 128×128, --quick 24×24, unless --width/--height say).
    pub scene: PathBuf,
    /// Output folder for results.csv, results.json, summary.md and the two plots.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Tiny image (24×24), few points, 3 runs: for tests and smoke checks.
    #[arg(long)]
    pub quick: bool,
    /// No progress bar (it is also hidden when stderr is not a terminal).
    #[arg(long)]
    pub quiet: bool,
    /// Image width.
    #[arg(long)]
    pub width: Option<u32>,
    /// Image height.
    #[arg(long)]
    pub height: Option<u32>,
    /// Timed runs per point (default 10; --quick: 3).
    #[arg(long)]
    pub runs: Option<usize>,
    /// Untimed warm-up runs per point (default 1).
    #[arg(long)]
    pub warmup: Option<usize>,
    /// Finest step of the two main polylines and of the object-step slices, in voxels (default
    /// 1/128 = 0.0078125); no other polyline goes finer, and slices go up to 1/min_step per voxel.
    #[arg(long)]
    pub min_step: Option<f64>,
    /// Coarsest step of the two main polylines and of the object-step slices, in voxels (default 2).
    #[arg(long)]
    pub max_step: Option<f64>,
    /// Relative tolerance of the f64 reference (default 1e-9).
    #[arg(long)]
    pub tolerance: Option<f64>,
    /// Only the main step polylines: hardware and manual trilinear for the ray caster,
    /// object-aligned RGBA32F and object-step for slices (no table, early-termination, pre-integration,
    /// accumulator, view-aligned or K sweeps).
    #[arg(long)]
    pub steps_only: bool,
    /// Which rendering paths to sweep.
    #[arg(long, value_enum, default_value_t = StudyPaths::Both)]
    pub path: StudyPaths,
    /// Largest object-aligned slices per voxel (powers of two from 1; default 1/min_step).
    #[arg(long)]
    pub max_slices_per_voxel: Option<u32>,
    /// Pre-integration table resolutions, comma-separated (default 256; up to 256 at steps
    /// 2 … 1/16, larger tables at 1 and 1/4 only, since a 1024² table takes seconds to build).
    #[arg(long, value_delimiter = ',')]
    pub preintegration: Option<Vec<u32>>,
    /// Skip the f64 replays (no discretization / f32 split).
    #[arg(long)]
    pub no_replay: bool,
    /// Folder caching reference images by a hash of the scene (default: recompute).
    #[arg(long)]
    pub cache: Option<PathBuf>,
    /// Quantize the volume to 8 bits first (value range onto 0..=255, transfer function
    /// mapped alike), so the hardware filter's fixed-point weights show.
    #[arg(long)]
    pub quantize_u8: bool,
}

/// The paths a study sweeps.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum StudyPaths {
    /// The ray caster only.
    Raycast,
    /// The slice compositor only.
    Slice,
    /// Both.
    Both,
}

impl StudyArgs {
    /// The study options these arguments ask for.
    pub fn options(&self) -> StudyOptions {
        let mut o = if self.quick { StudyOptions::quick() } else { StudyOptions::full() };
        o.width = self.width.unwrap_or(o.width);
        o.height = self.height.unwrap_or(o.height);
        o.runs = self.runs.unwrap_or(o.runs);
        o.warmup = self.warmup.unwrap_or(o.warmup);
        o.tolerance = self.tolerance.unwrap_or(o.tolerance);
        o.replay = !self.no_replay;
        o.cache_dir = self.cache.clone();
        if !self.quick && (self.min_step.is_some() || self.max_step.is_some()) {
            let min_step = self.min_step.unwrap_or(1.0 / 128.0);
            o.sweep = SweepOptions::full(min_step);
            o.sweep.steps = halvings(self.max_step.unwrap_or(2.0), min_step);
            o.sweep.object_steps = o.sweep.steps.clone();
        }
        if let Some(r) = self.max_slices_per_voxel {
            o.sweep.slices_per_voxel = doublings(r);
        }
        if let Some(res) = &self.preintegration {
            o.sweep.preintegration = PreintegrationSweep::for_resolutions(res);
        }
        if let (false, Some(min_step)) = (self.quick, self.min_step) {
            o.sweep.limit_to(min_step);
        }
        if self.steps_only {
            o.sweep.main_only();
        }
        match self.path {
            StudyPaths::Raycast => o.sweep.without_slices(),
            StudyPaths::Slice => o.sweep.without_raycast(),
            StudyPaths::Both => {}
        }
        o
    }
}

/// A progress bar on stderr, hidden when `quiet` or when stderr is not a terminal.
pub fn progress_bar(quiet: bool) -> ProgressBar {
    if quiet || !std::io::stderr().is_terminal() {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::new(0);
    let style = ProgressStyle::with_template("[{elapsed_precise}] {wide_bar} {pos}/{len} points  {msg}")
        .unwrap_or_else(|_| ProgressStyle::default_bar());
    bar.set_style(style);
    bar
}

/// Runs `vkdvr study`: loads the scene, measures the plan, writes the report folder, and
/// prints where the files are and the generated observations.
pub fn run(ctx: &Arc<GpuContext>, args: &StudyArgs, json: bool) -> Result<StudyReport> {
    let mut scene = Scene::load(&args.scene)?;
    // The study sweeps its own steps and filters: a budget for the step rule would be ignored.
    if scene.step_error.is_some() || scene.step_filter != vkdvr::render::FilterChoice::Scene {
        return Err(vkdvr::Error::InvalidSettings(format!(
            "{}: the study sweeps its own steps and filters; it does not take [render] step_error or step_filter",
            args.scene.display()
        )));
    }
    if args.quantize_u8 {
        scene = quantize_u8(&scene)?;
    }
    let options = args.options();
    let points = plan(&scene.settings, &options.sweep);
    let bar = progress_bar(args.quiet);
    let report = run_study(ctx, &scene, &points, &options, &mut |p: &StudyProgress| {
        bar.set_length(p.total);
        bar.set_position(p.done);
        bar.set_message(p.stage.to_string());
    })?;
    bar.finish_and_clear();
    let files = write_report(&report, &args.output)?;
    if json {
        let summary = serde_json::json!({
            "scene": report.scene.name,
            "points": report.points.len(),
            "width": options.width,
            "height": options.height,
            "device": report.device.name,
            "seconds": report.seconds,
            "files": files,
            "observations": report.observations,
        });
        println!("{}", serde_json::to_string_pretty(&summary).map_err(|e| vkdvr::Error::Unsupported(e.to_string()))?);
        return Ok(report);
    }
    println!(
        "study `{}`: {} points at {}x{} on {} in {:.0} s",
        report.scene.name,
        report.points.len(),
        options.width,
        options.height,
        report.device.name,
        report.seconds
    );
    for f in &files {
        println!("  wrote {}", f.display());
    }
    for o in &report.observations {
        println!("  - {o}");
    }
    Ok(report)
}
