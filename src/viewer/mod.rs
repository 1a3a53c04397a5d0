//! `vkdvr view`: a window with a swapchain, frames recorded by the renderer into the swapchain
//! image (blitted, stretched from a reduced resolution while the mouse drags), presented.
//!
//! The viewer is an embedder like any host: it makes its own instance and device with the
//! surface and swapchain extensions ([`PresentDevice`]), hands them to [`GpuContext::adopt`],
//! and records each frame with [`Renderer::record`] into its own command buffer. One frame is
//! in flight, as the renderer's frames are single-buffered.

pub mod controls;

use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{anyhow, bail, Context, Result};
use raw_window_handle::{HasDisplayHandle, HasWindowHandle};
use winit::application::ApplicationHandler;
use winit::dpi::{PhysicalPosition, PhysicalSize};
use winit::event::{ElementState, MouseButton, MouseScrollDelta, WindowEvent};
use winit::event_loop::{ActiveEventLoop, ControlFlow, EventLoop};
use winit::keyboard::{Key, NamedKey};
use winit::window::{Window, WindowId};

use vkdvr::render::{choose_step, Frame, RenderPath, Renderer, SceneResources, SliceGeometry};
use vkdvr::scene::Scene;
use vkdvr::vk::context::ValidationReport;
use vkdvr::vk::surface::PresentDevice;
use vkdvr::vk::swapchain::{screenshot_buffer, Acquired, FrameSync, PixelLayout, Swapchain, READY_TO_PRESENT};
use vkdvr::vk::{Buffer, ContextOptions, GpuContext, ImageFit, ImageState, Validation};

use controls::{adapt_divisor, interactive_divisor, reduced, windowed, OrbitCamera, ViewSettings, REFINE_AFTER};

/// What `vkdvr view` was asked.
#[derive(Debug, Clone)]
pub struct ViewArgs {
    /// The scene file.
    pub scene: PathBuf,
    /// Window size (the scene's image size when not given).
    pub width: Option<u32>,
    /// Window height.
    pub height: Option<u32>,
    /// Render this many frames, then exit (scripted).
    pub frames: Option<u32>,
    /// Where the last presented frame is saved (scripted), or where `s` saves.
    pub screenshot: Option<PathBuf>,
    /// Degrees of azimuth the camera turns per frame (scripted).
    pub orbit: f64,
    /// Before frame `.0`, resize the window to `.1` and wait for it (scripted).
    pub resize_at: Option<(u32, (u32, u32))>,
    /// Render every frame at 1/N of the window's size per side, stretched (to measure the
    /// interactive resolution).
    pub scale: Option<u32>,
    /// The command line's `--out-of-core`, `--memory-budget` and `--brick-size`, over the
    /// scene's.
    pub storage: (Option<vkdvr::scene::loaders::OutOfCore>, Option<u64>, Option<u32>),
    /// The command line's `--step-error`, over the scene's `[render] step_error` (validated).
    pub step_error: Option<f64>,
    /// The command line's `--step-filter`, over the scene's `[render] step_filter`.
    pub step_filter: Option<vkdvr::render::FilterChoice>,
}

/// Opens the window and runs until it is closed, or until the scripted frames are done.
pub fn run(args: ViewArgs, options: ContextOptions) -> Result<()> {
    let has_x = std::env::var_os("DISPLAY").is_some_and(|d| !d.is_empty());
    if !has_x {
        let wayland = std::env::var_os("WAYLAND_DISPLAY").is_some_and(|d| !d.is_empty());
        if wayland {
            bail!("no X display: DISPLAY is not set (this build's viewer talks to X11 only; run it under XWayland or `xvfb-run`)");
        }
        bail!("no display: neither DISPLAY nor WAYLAND_DISPLAY is set; the viewer needs a window (run it under `xvfb-run` for a virtual X server)");
    }
    let (out_of_core, memory_budget, brick_size) = args.storage;
    let mut scene =
        Scene::load_with(&args.scene, out_of_core).with_context(|| format!("loading {}", args.scene.display()))?;
    scene.settings.memory_budget = memory_budget.or(scene.settings.memory_budget);
    scene.settings.brick_size = brick_size.or(scene.settings.brick_size);
    scene.override_step_rule(args.step_error, args.step_filter).map_err(anyhow::Error::msg)?;
    if let Some(w) = args.width {
        scene.width = w;
    }
    if let Some(h) = args.height {
        scene.height = h;
    }
    if args.scale == Some(0) {
        bail!("--scale must be at least 1");
    }
    let display = std::env::var_os("DISPLAY").unwrap_or_default().to_string_lossy().into_owned();
    let event_loop = EventLoop::new().map_err(|e| anyhow!("cannot open the display `{display}`: {e}"))?;
    let mut app = App { args, options, scene: Some(scene), viewer: None, report: None, error: None, frames_done: 0 };
    event_loop.run_app(&mut app).map_err(|e| anyhow!("window event loop: {e}"))?;
    app.viewer = None;
    if let Some(e) = app.error.take() {
        return Err(e);
    }
    app.check_validation()
}

/// The event loop's state: the viewer once the window exists.
struct App {
    args: ViewArgs,
    options: ContextOptions,
    scene: Option<Scene>,
    viewer: Option<Viewer>,
    /// The validation report of the viewer's instance, kept past its destruction.
    report: Option<(bool, Arc<ValidationReport>)>,
    /// The error that ended the loop.
    error: Option<anyhow::Error>,
    frames_done: u32,
}

impl App {
    /// Ends the loop, tearing the GPU state down while the window still exists.
    fn exit(&mut self, event_loop: &ActiveEventLoop, error: Option<anyhow::Error>) {
        if self.error.is_none() {
            self.error = error;
        }
        self.viewer = None;
        event_loop.exit();
    }

    /// With validation requested: the messages the layer sent; a scripted run fails on any.
    fn check_validation(&self) -> Result<()> {
        let Some((enabled, report)) = &self.report else { return Ok(()) };
        if !*enabled {
            return Ok(());
        }
        let (errors, warnings) = (report.errors(), report.warnings());
        eprintln!("validation: {errors} error(s), {warnings} warning(s)");
        if errors + warnings > 0 && self.args.frames.is_some() {
            for m in report.messages() {
                eprintln!("  {m}");
            }
            bail!("{} validation message(s) with validation on", errors + warnings);
        }
        Ok(())
    }
}

impl ApplicationHandler for App {
    fn resumed(&mut self, event_loop: &ActiveEventLoop) {
        if self.viewer.is_some() {
            return;
        }
        let Some(scene) = self.scene.take() else { return };
        match Viewer::new(event_loop, &self.args, &self.options, scene) {
            Ok(viewer) => {
                self.report = Some((viewer.gpu.present.validation_enabled(), viewer.gpu.present.validation_report()));
                viewer.window.request_redraw();
                self.viewer = Some(viewer);
            }
            Err(e) => self.exit(event_loop, Some(e)),
        }
    }

    fn window_event(&mut self, event_loop: &ActiveEventLoop, _id: WindowId, event: WindowEvent) {
        let Some(viewer) = self.viewer.as_mut() else { return };
        let scripted = self.args.frames;
        match event {
            WindowEvent::CloseRequested | WindowEvent::Destroyed => self.exit(event_loop, None),
            WindowEvent::Resized(_) => {
                viewer.swapchain_stale = true;
                viewer.window.request_redraw();
            }
            WindowEvent::RedrawRequested => {
                if let Some(n) = scripted {
                    if self.frames_done >= n || viewer.waiting_for_resize() {
                        return;
                    }
                }
                match viewer.draw(scripted.is_some_and(|n| self.frames_done + 1 == n)) {
                    Ok(true) => {
                        self.frames_done += 1;
                        if let Some(n) = scripted {
                            let outcome = viewer.after_scripted_frame(&self.args, self.frames_done, n);
                            match outcome {
                                Ok(true) => self.exit(event_loop, None),
                                Ok(false) => {}
                                Err(e) => self.exit(event_loop, Some(e)),
                            }
                        }
                    }
                    Ok(false) => {}
                    Err(e) => self.exit(event_loop, Some(e)),
                }
            }
            WindowEvent::MouseInput { state, button, .. } => {
                let pressed = state == ElementState::Pressed;
                match button {
                    MouseButton::Left => viewer.input.orbiting = pressed,
                    MouseButton::Right | MouseButton::Middle => viewer.input.panning = pressed,
                    _ => {}
                }
                // Releasing refines to full resolution.
                viewer.window.request_redraw();
            }
            WindowEvent::CursorMoved { position, .. } => viewer.cursor_moved(position),
            WindowEvent::MouseWheel { delta, .. } => {
                let lines = match delta {
                    MouseScrollDelta::LineDelta(_, y) => y as f64,
                    MouseScrollDelta::PixelDelta(p) => p.y / 40.0,
                };
                viewer.orbit.zoom_lines(lines);
                viewer.input.refine_at = Some(Instant::now() + REFINE_AFTER);
                viewer.window.request_redraw();
            }
            WindowEvent::KeyboardInput { event, .. }
                if event.state == ElementState::Pressed && viewer.key(&event.logical_key) =>
            {
                self.exit(event_loop, None)
            }
            _ => {}
        }
    }

    fn about_to_wait(&mut self, event_loop: &ActiveEventLoop) {
        let Some(viewer) = self.viewer.as_mut() else { return };
        if self.args.frames.is_some() {
            // Scripted: one frame after another; a pending resize waits for the window.
            if let Err(e) = viewer.check_resize_deadline() {
                self.exit(event_loop, Some(e));
                return;
            }
            event_loop.set_control_flow(ControlFlow::Poll);
            viewer.window.request_redraw();
            return;
        }
        // The last frame's time goes into the title as soon as it is done, not when the next
        // frame starts (an idle viewer draws no next frame).
        if viewer.pending.is_some() {
            match viewer.gpu.sync.is_complete() {
                Ok(true) => {
                    if let Err(e) = viewer.finish_pending() {
                        self.exit(event_loop, Some(e));
                        return;
                    }
                }
                Ok(false) => {
                    event_loop.set_control_flow(ControlFlow::WaitUntil(Instant::now() + Duration::from_millis(4)));
                    return;
                }
                Err(e) => {
                    self.exit(event_loop, Some(e.into()));
                    return;
                }
            }
        }
        match viewer.input.refine_at {
            Some(at) if Instant::now() >= at => {
                viewer.input.refine_at = None;
                viewer.window.request_redraw();
                event_loop.set_control_flow(ControlFlow::Wait);
            }
            Some(at) => event_loop.set_control_flow(ControlFlow::WaitUntil(at)),
            None => event_loop.set_control_flow(ControlFlow::Wait),
        }
    }

    fn exiting(&mut self, _event_loop: &ActiveEventLoop) {
        self.viewer = None;
    }
}

/// Mouse state.
#[derive(Debug, Default)]
struct Input {
    orbiting: bool,
    panning: bool,
    cursor: Option<PhysicalPosition<f64>>,
    /// When the view refines to full resolution after a wheel zoom.
    refine_at: Option<Instant>,
}

impl Input {
    fn dragging(&self) -> bool {
        self.orbiting || self.panning
    }
}

/// The Vulkan side. Dropped before the window (the surface must not outlive it); fields drop
/// in order after `Drop` idles the device: the renderer's objects, the viewer's, the context,
/// then the device, surface and instance.
struct Gpu {
    renderer: Renderer,
    resources: SceneResources,
    screenshot: Option<Buffer>,
    swapchain: Option<Swapchain>,
    sync: FrameSync,
    ctx: Arc<GpuContext>,
    present: PresentDevice,
}

impl Drop for Gpu {
    fn drop(&mut self) {
        if let Err(e) = self.present.wait_idle() {
            log::warn!("{e}");
        }
    }
}

/// A frame submitted and not yet waited for.
struct Pending {
    size: (u32, u32),
    divisor: u32,
    /// Where its screenshot goes, with the image's byte layout.
    screenshot: Option<(PathBuf, (u32, u32), PixelLayout)>,
}

/// The window and what is shown in it.
struct Viewer {
    gpu: Gpu,
    window: Arc<Window>,
    scene: Scene,
    label: String,
    orbit: OrbitCamera,
    view: ViewSettings,
    /// The last settings a frame was planned with, to return to when a key asks for something
    /// the path refuses.
    last_good: ViewSettings,
    /// The transfer-function window (shift, width) uploaded.
    applied_window: (f64, f64),
    input: Input,
    swapchain_stale: bool,
    /// The window size the swapchain was made for: a new size makes a new swapchain even if
    /// no Resized event came (or the surface reported another extent).
    swapchain_for: Option<(u32, u32)>,
    pending: Option<Pending>,
    /// GPU time of the last full-resolution frame: sets the interactive resolution.
    last_full_gpu: Option<Duration>,
    /// The divisor of the current interaction, adapted frame by frame; `None` between
    /// interactions (the next starts from the full frame's time).
    divisor: Option<u32>,
    /// When each scripted frame was presented, for the wall time per frame.
    presented_at: Vec<Instant>,
    /// A screenshot was asked for (`s`, or the last scripted frame).
    screenshot_asked: bool,
    screenshots_saved: u32,
    /// A scripted resize: the size asked for and when to give up.
    resize: Option<((u32, u32), Instant)>,
    /// Per-frame GPU milliseconds of a scripted run.
    gpu_ms: Vec<f64>,
    /// `--frames` was given: errors end the run instead of being shown.
    scripted: bool,
    /// `--scale`.
    scale_override: Option<u32>,
    /// `--screenshot`.
    screenshot_path: Option<PathBuf>,
}

impl Viewer {
    fn new(event_loop: &ActiveEventLoop, args: &ViewArgs, options: &ContextOptions, scene: Scene) -> Result<Self> {
        let label = args.scene.display().to_string();
        let attributes = Window::default_attributes()
            .with_title(format!("vkdvr view — {label}"))
            .with_inner_size(PhysicalSize::new(scene.width, scene.height));
        let window = Arc::new(event_loop.create_window(attributes).context("creating the window")?);
        let display = window.display_handle().map_err(|e| anyhow!("the window's display handle: {e}"))?.as_raw();
        let handle = window.window_handle().map_err(|e| anyhow!("the window's handle: {e}"))?.as_raw();
        // SAFETY: the handles are the window's, and `Viewer` drops `gpu` (and with it the
        // surface) before `window`.
        let present = unsafe { PresentDevice::new(options, display, handle) }?;
        if options.validation == Validation::Required && !present.validation_enabled() {
            bail!("validation was required but the layer is not loaded");
        }
        let ctx = GpuContext::adopt(present.handover(), options)?;
        let resources = SceneResources::for_scene(&ctx, &scene)?;
        let mut renderer = Renderer::new(&ctx)?;
        let mut scene = scene;
        if let Some(rule) = scene.step_rule() {
            // Chosen once, for the opening view at the scene's size; the step keys scale it.
            let frame = scene.frame(&RenderPath::RayCast);
            let choice = choose_step(&mut renderer, &resources, &frame, &rule)?;
            eprint!("{}", choice.describe());
            scene.settings = choice.apply(&scene.settings);
        }
        let sync = FrameSync::new(&ctx)?;
        let info = present.device_info();
        eprintln!("vkdvr view: {} on {} ({})", label, info.name, info.driver);
        let gpu = Gpu { renderer, resources, screenshot: None, swapchain: None, sync, ctx, present };
        let view = ViewSettings::new(&scene);
        Ok(Self {
            gpu,
            window,
            orbit: OrbitCamera::new(scene.camera),
            last_good: view.clone(),
            view,
            scene,
            label,
            applied_window: (0.0, 1.0),
            input: Input::default(),
            swapchain_stale: true,
            swapchain_for: None,
            pending: None,
            last_full_gpu: None,
            divisor: None,
            presented_at: Vec::new(),
            screenshot_asked: false,
            screenshots_saved: 0,
            resize: None,
            gpu_ms: Vec::new(),
            scripted: args.frames.is_some(),
            scale_override: args.scale,
            screenshot_path: args.screenshot.clone(),
        })
    }

    fn waiting_for_resize(&self) -> bool {
        self.resize.is_some_and(|(size, _)| {
            let now = self.window.inner_size();
            (now.width, now.height) != size
        })
    }

    fn check_resize_deadline(&mut self) -> Result<()> {
        if let Some((size, deadline)) = self.resize {
            if !self.waiting_for_resize() {
                self.resize = None;
            } else if Instant::now() > deadline {
                let now = self.window.inner_size();
                bail!(
                    "the window was not resized to {}x{} within 10 s (it is {}x{})",
                    size.0,
                    size.1,
                    now.width,
                    now.height
                );
            }
        }
        Ok(())
    }

    fn cursor_moved(&mut self, position: PhysicalPosition<f64>) {
        if let Some(last) = self.input.cursor {
            let (dx, dy) = (position.x - last.x, position.y - last.y);
            if self.input.orbiting {
                self.orbit.orbit(dx, dy);
                self.window.request_redraw();
            } else if self.input.panning {
                self.orbit.pan_pixels(dx, dy, self.window.inner_size().height);
                self.window.request_redraw();
            }
        }
        self.input.cursor = Some(position);
    }

    /// A key press; true to quit.
    fn key(&mut self, key: &Key) -> bool {
        let tf = &self.scene.transfer_function;
        match key {
            Key::Named(NamedKey::Escape) => return true,
            Key::Named(NamedKey::ArrowLeft) => self.view.shift_window(tf, -0.02),
            Key::Named(NamedKey::ArrowRight) => self.view.shift_window(tf, 0.02),
            Key::Named(NamedKey::ArrowUp) => self.view.widen_window(1.1),
            Key::Named(NamedKey::ArrowDown) => self.view.widen_window(1.0 / 1.1),
            Key::Character(c) => match c.as_str() {
                "q" | "Q" => return true,
                "p" => {
                    self.view.slices = !self.view.slices;
                    let per_voxel = matches!(self.scene.slice.geometry, SliceGeometry::ObjectAligned { .. });
                    if self.view.slices && per_voxel && self.scene.step_error.is_some() {
                        eprintln!(
                            "vkdvr view: slices of [slice] geometry = \"object\" are spaced per voxel: the step chosen \
                             for step_error does not apply to them (geometry = \"object-step\" or \"view\" follow it)"
                        );
                    }
                }
                "+" | "=" => self.view.scale_step(std::f64::consts::FRAC_1_SQRT_2),
                "-" | "_" => self.view.scale_step(std::f64::consts::SQRT_2),
                "e" => self.view.early_termination = !self.view.early_termination,
                "k" => self.view.skipping = !self.view.skipping,
                "r" => self.orbit.reset(),
                "s" => self.screenshot_asked = true,
                _ => return false,
            },
            _ => return false,
        }
        self.window.request_redraw();
        false
    }

    /// Waits for the frame in flight and takes its measurements (and screenshot).
    fn finish_pending(&mut self) -> Result<()> {
        self.gpu.sync.wait()?;
        let Some(pending) = self.pending.take() else { return Ok(()) };
        let stats = self.gpu.renderer.frame_stats()?;
        let gpu = stats.gpu_ns.map(Duration::from_nanos);
        if pending.divisor == 1 {
            self.last_full_gpu = gpu;
        } else if let (Some(g), Some(d)) = (gpu, self.divisor) {
            self.divisor = Some(adapt_divisor(d, g));
        }
        let ms = gpu.map(|g| g.as_secs_f64() * 1e3);
        let rate = gpu.filter(|g| !g.is_zero()).map(|g| stats.samples as f64 / g.as_secs_f64());
        let timing = match (ms, rate) {
            (Some(ms), Some(rate)) => format!("{ms:.1} ms GPU, {:.1} M samples/s", rate * 1e-6),
            _ => "no timestamps".to_string(),
        };
        let resolution = if pending.divisor == 1 {
            format!("{}x{}", pending.size.0, pending.size.1)
        } else {
            format!("{}x{} (1/{} interactive)", pending.size.0, pending.size.1, pending.divisor)
        };
        self.window.set_title(&format!(
            "vkdvr view — {} — {timing} — {resolution} — {}",
            self.label,
            self.view.describe()
        ));
        if let Some(ms) = ms {
            self.gpu_ms.push(ms);
        }
        log::info!("frame {resolution}: {timing}, {} samples", stats.samples);
        if let Some((path, size, layout)) = pending.screenshot {
            let buffer = self.gpu.screenshot.as_ref().ok_or_else(|| anyhow!("screenshot buffer missing"))?;
            let bytes = buffer.read_bytes()?;
            let rgb = layout.to_rgb8(&bytes[..size.0 as usize * size.1 as usize * 4]);
            let image = image::RgbImage::from_raw(size.0, size.1, rgb).ok_or_else(|| anyhow!("screenshot size"))?;
            image.save(&path).with_context(|| format!("writing {}", path.display()))?;
            eprintln!("screenshot {}x{} -> {}", size.0, size.1, path.display());
        }
        Ok(())
    }

    /// Renders and presents one frame; false when nothing was presented (minimised, or the
    /// swapchain had to be recreated first).
    fn draw(&mut self, last_scripted: bool) -> Result<bool> {
        if self.window.is_minimized() == Some(true) {
            return Ok(false);
        }
        self.finish_pending()?;
        let window = self.window.inner_size();
        if window.width == 0 || window.height == 0 {
            return Ok(false);
        }
        let window_size = (window.width, window.height);
        if (self.view.tf_shift, self.view.tf_width) != self.applied_window {
            let tf = windowed(&self.scene.transfer_function, self.view.tf_shift, self.view.tf_width)?;
            // The previous frame was waited for above, as the contract asks.
            self.gpu.resources.set_transfer_function(&self.gpu.ctx, &tf)?;
            self.applied_window = (self.view.tf_shift, self.view.tf_width);
        }
        let gpu = &mut self.gpu;
        if self.swapchain_stale || self.swapchain_for != Some(window_size) {
            // Nothing may use the old swapchain's images or semaphores when it goes.
            gpu.present.wait_idle()?;
            let old = gpu.swapchain.take();
            gpu.swapchain = Swapchain::new(&gpu.present, window_size, old.as_ref())?;
            drop(old);
            self.swapchain_stale = false;
            self.swapchain_for = Some(window_size);
        }
        let Some(swapchain) = gpu.swapchain.as_ref() else { return Ok(false) };
        let full = swapchain.extent();
        let interactive = self.input.dragging() || self.input.refine_at.is_some();
        let divisor = match self.scale_override {
            Some(d) => d,
            None if interactive => *self.divisor.get_or_insert_with(|| interactive_divisor(self.last_full_gpu)),
            None => {
                self.divisor = None;
                1
            }
        };
        let size = reduced(full, divisor);
        let camera = self.orbit.camera();
        let settings = self.view.settings();
        let path = self.view.path();
        let frame = Frame { path: &path, camera: &camera, settings: &settings, width: size.0, height: size.1 };
        // Refusals (a slice path asked for jitter, say) come before anything is acquired.
        if let Err(e) = gpu.renderer.plan(&gpu.resources, &frame) {
            if self.scripted {
                return Err(e.into());
            }
            eprintln!("vkdvr view: {e}; keeping the previous settings");
            self.view = self.last_good.clone();
            self.window.request_redraw();
            return Ok(false);
        }
        self.last_good = self.view.clone();
        let (index, suboptimal) = match swapchain.acquire(&gpu.sync)? {
            Acquired::Image { index, suboptimal } => (index, suboptimal),
            Acquired::OutOfDate => {
                self.swapchain_stale = true;
                self.window.request_redraw();
                return Ok(false);
            }
        };
        let screenshot =
            (self.screenshot_asked || last_scripted && self.screenshot_path.is_some()) && swapchain.can_read_back();
        let mut commands = gpu.sync.begin(&gpu.ctx)?;
        let after = if screenshot { ImageState::TRANSFER_SRC } else { READY_TO_PRESENT };
        let fit = if size == full { ImageFit::Exact } else { ImageFit::Stretch };
        let target = swapchain.target(index, after, fit)?;
        gpu.renderer.record(&mut commands, &gpu.resources, &frame, &target)?;
        let mut shot = None;
        if screenshot {
            if gpu.screenshot.as_ref().is_none_or(|b| b.size() < full.0 as u64 * full.1 as u64 * 4) {
                gpu.screenshot = None;
                gpu.screenshot = Some(screenshot_buffer(&gpu.ctx, full)?);
            }
            let buffer = gpu.screenshot.as_ref().ok_or_else(|| anyhow!("screenshot buffer missing"))?;
            swapchain.record_screenshot(&commands, index, buffer)?;
            let path = match &self.screenshot_path {
                Some(p) if last_scripted || self.screenshots_saved == 0 => p.clone(),
                _ => PathBuf::from(format!("vkdvr-view-{}.png", self.screenshots_saved)),
            };
            self.screenshots_saved += 1;
            self.screenshot_asked = false;
            shot = Some((path, full, swapchain.pixel_layout()));
        } else if self.screenshot_asked && !swapchain.can_read_back() {
            eprintln!("vkdvr view: the surface's images cannot be copied from (no TRANSFER_SRC usage): no screenshot");
            self.screenshot_asked = false;
        }
        commands.end(&gpu.ctx)?;
        swapchain.submit(&gpu.present, &gpu.sync, index)?;
        let current = swapchain.present(&gpu.present, index)?;
        if !current || suboptimal {
            self.swapchain_stale = true;
        }
        self.pending = Some(Pending { size, divisor, screenshot: shot });
        if self.scripted {
            self.presented_at.push(Instant::now());
        }
        Ok(true)
    }

    /// After scripted frame `done` of `total`: the orbit step, the resize, and at the end the
    /// wait for the last frame (its screenshot) and the timing summary. True when finished.
    fn after_scripted_frame(&mut self, args: &ViewArgs, done: u32, total: u32) -> Result<bool> {
        if done == total {
            self.finish_pending()?;
            let median = |v: &[f64]| {
                let mut v = v.to_vec();
                v.sort_by(f64::total_cmp);
                v.get(v.len() / 2).copied()
            };
            let gpu = &self.gpu_ms;
            let intervals: Vec<f64> = self.presented_at.windows(2).map(|w| (w[1] - w[0]).as_secs_f64() * 1e3).collect();
            if let Some(gpu_median) = median(gpu) {
                let size = self.window.inner_size();
                let min = gpu.iter().copied().fold(f64::INFINITY, f64::min);
                let max = gpu.iter().copied().fold(0.0, f64::max);
                let wall =
                    median(&intervals).map_or(String::new(), |w| format!("; {w:.1} ms per frame (wall, median)"));
                println!(
                    "{total} frames at {}x{}{}: GPU ms median {gpu_median:.2}, min {min:.2}, max {max:.2}{wall}",
                    size.width,
                    size.height,
                    self.scale_override.map_or(String::new(), |d| format!(" rendered at 1/{d}")),
                );
            }
            return Ok(true);
        }
        if args.orbit != 0.0 {
            self.orbit.turn_degrees(args.orbit);
        }
        if let Some((at, (w, h))) = args.resize_at {
            if done == at {
                let _ = self.window.request_inner_size(PhysicalSize::new(w, h));
                self.resize = Some(((w, h), Instant::now() + Duration::from_secs(10)));
            }
        }
        Ok(false)
    }
}
