//! The step from an error budget: the coarsest step whose estimated error is within it.
//!
//! A frame's error against the exact integral has a part that shrinks with the step (the
//! discretization: second order on smooth data, `NUMERICS.md`) and parts that do not: early
//! termination's bias, the transfer function's table, the filter's precision. A renderer that
//! samples finer than its user needs spends the difference; one that samples coarser hides the
//! error. This module measures, for one frame (camera, settings, image size), what each step on a
//! ladder of multiples of the scene's step costs in error, without a reference:
//!
//! - a **pilot** frame at a quarter of the finest multiple tried, with early termination off;
//! - for a multiple `m`, the RGB RMSE `d` between its frame and the pilot's, scaled to the error
//!   of the frame at `m` under the assumed order `p`: if `I(h) = I + C hᵖ` (the errors of the two
//!   frames have the same shape), `I(m) − I(pilot) = C mᵖ (1 − (pilot/m)ᵖ)`, so the estimate is
//!   `d / (1 − (pilot/m)ᵖ)`. Where the two errors are uncorrelated instead (sampling noise on
//!   real data: what `bench/peer.py` measured on the shared volumes, where the half-step
//!   difference came out 1.00–1.12× the error rather than ¾ of it), the same estimate is at most
//!   `√(1 + 4⁻²ᵖ) / (1 − 4⁻ᵖ)`, 1.07× the error at `p = 2`. A quarter rather than a half keeps
//!   both cases within 7 % of the truth where a half-step partner would be off by a third in one
//!   of them.
//! - The pilot runs without early termination, so termination's bias, which barely changes with
//!   the step and would cancel between two terminated frames, is in the estimate. The table's
//!   error (a property of [`crate::render::SceneResources`]) and the reconstruction's are in both
//!   frames alike and are not: they are small beside any budget above 10⁻⁴ at the default table
//!   sizes (`docs/study/`), and below them no step helps.
//!
//! The ladder is `1, 1.5, 2, 3, 4, 6, 8, …` times the scene's step (and `0.75, 0.5, …` below):
//! starting at 1, the rule climbs while the estimate stays within the budget and takes the last
//! multiple that did, or descends until one does. It stops at the first multiple above the budget:
//! the estimates rose with the step in every case measured (`docs/performance.md`, "At equal
//! error"), and a frame whose error fell again at a coarser step would be an accident of phase,
//! not a setting to rely on for the next frame.
//!
//! **Between two rungs.** The ladder's rungs are 1.33–1.5× apart, so its choice can sample up to
//! 1.5× as often as the budget needs (at order 2, an error up to 2.25× below it). The rule then
//! bisects the bracket, the chosen rung and the one above it that was over the budget, at their
//! geometric mean ([`StepRule::refinements`] times, [`REFINEMENTS`] by default: one frame each),
//! moving the bracket's lower end up whenever the mean's estimate is within the budget and its
//! upper end down otherwise. Three bisections leave the choice within `1.5^(1/8)`, 5 %, of the
//! bracket's crossing, about the estimate's own accuracy in the step (7 % in error at order 2 is
//! 3.5 % in the step). Every multiple it can choose was measured within the budget, and it never
//! tries one above a multiple measured over it. The bisections' multiples are rounded to three
//! significant digits (`6.93`, not `6.928203…`), so that they read, and key, as the numbers
//! they are.
//!
//! A coarser step trades error for speed: this is a stated setting (`[render] step_error`,
//! `--step-error`), never a default, and [`StepChoice`] reports every multiple it measured.
//!
//! **The filter, where the rule may choose it** ([`FilterChoice::Fastest`], `[render]
//! step_filter = "fastest"`, `--step-filter fastest`). At coarse steps the step's error hides the
//! sampler's 8-bit weights (lung2_ct at 6× its step: RMSE 0.0090 with either filter,
//! `docs/performance.md`), and which filter is faster depends on the device and the volume: on
//! lavapipe the sampler's filter reads a volume a quarter the size of the neighbour-packed copy,
//! and took 0.77–0.93 of its time on one large CT and 0.95–1.21 on seven other volumes; a GPU's
//! texture units filter in hardware. So at the chosen step the rule renders the frame with each
//! other filter that is what it says (not the packed copy where it falls back to manual
//! filtering, nor the sampler's filter where a brick atlas or the format makes it manual; manual
//! filtering is the packed copy's image, slower, and never an alternative) and estimates its
//! error against the same pilot. With the scene's filter exact (packed or manual) another
//! filter's own error is then in its estimate; with the sampler's filter as the scene's, the
//! pilot carries the 8-bit weights' error and the packed copy's estimate is charged with it (and
//! trying the packed copy builds it, 4× the volume's memory, which stays). Where at least two
//! filters are within the budget it times them in interleaved frames ([`FILTER_TIMING_ROUNDS`]
//! more of each, the fastest of each) and keeps the scene's filter unless another is more than
//! [`StepRule::filter_margin`] faster ([`FILTER_MARGIN`], 10 %, by default): a margin beyond the
//! frame-to-frame noise, so that a filter no faster does not flip between runs (one that gains
//! about the margin still can). The image then depends on the machine's speed as well as on the
//! budget (every filter it may take is within it): a measured choice like FFTW's measured
//! plans, reported in [`StepChoice::filter_trials`] and pinned by writing the chosen `filtering`
//! into the scene. Without GPU timestamps the scene's filter is kept. The filter is chosen on
//! the frame's path (the command line: the ray caster) and applies to whatever renders with the
//! settings. The default, [`FilterChoice::Scene`], keeps the scene's filter always.

use crate::error::{Error, Result};
use crate::render::output::{image_difference, RenderOutput};
use crate::render::plan::RenderPlan;
use crate::render::renderer::{Frame, RenderPath, Renderer};
use crate::render::resources::SceneResources;
use crate::render::slice::SliceGeometry;
use crate::scene::{Filtering, RenderSettings, StepSize};

/// The largest multiple of the scene's step a rule may go to, and the inverse of the smallest.
pub const MULTIPLE_LIMIT: f64 = 1024.0;

/// How much faster (fastest frame against fastest frame) another filter must be than the
/// scene's for [`FilterChoice::Fastest`] to take it, the default of [`StepRule::filter_margin`]:
/// 10 %, beyond the few per cent by which interleaved frames of one process differ, so a filter
/// that is no faster does not win by chance.
pub const FILTER_MARGIN: f64 = 0.10;

/// Frames of each candidate filter timed by [`FilterChoice::Fastest`], interleaved, after the
/// one that estimated its error.
pub const FILTER_TIMING_ROUNDS: usize = 3;

/// Bisections of the bracket between the chosen rung and the next one up, the default of
/// [`StepRule::refinements`] (the module's documentation says why three).
pub const REFINEMENTS: u32 = 3;

/// The most bisections a rule may ask for: past six to nine (depending on the bracket) the
/// rounding to three significant digits leaves nothing between the bracket's ends, and the
/// rest stop early.
pub const MAX_REFINEMENTS: u32 = 16;

/// Whether the rule may change the volume's filter at the step it chooses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum FilterChoice {
    /// Keep the scene's filter: the image depends on the budget alone.
    #[default]
    Scene,
    /// Take the fastest filter whose estimated error at the chosen step is within the budget
    /// (the module's documentation says how): timed, so the choice depends on the machine.
    Fastest,
}

impl std::str::FromStr for FilterChoice {
    type Err = String;
    fn from_str(text: &str) -> std::result::Result<Self, String> {
        match text {
            "scene" => Ok(Self::Scene),
            "fastest" => Ok(Self::Fastest),
            other => Err(format!("`{other}`: use \"scene\" or \"fastest\"")),
        }
    }
}

/// How the step is chosen from an error budget.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepRule {
    /// The largest RGB RMSE (linear, premultiplied RGB in [0, 1], as the study measures it) the
    /// chosen step's frame may have. One 8-bit level is 1/255 ≈ 0.0039.
    pub budget: f64,
    /// The order of the discretization error in the step assumed by the estimate: 2 for the
    /// midpoint samples on smooth data (the study measures 2.0 ± 0.25 on a smooth scene); a
    /// transfer function with a jump is first order, where an estimate made at order 2 is 0.8×
    /// the error.
    pub order: f64,
    /// The coarsest multiple of the scene's step the rule may choose.
    pub max_multiple: f64,
    /// The finest multiple it may try before giving up.
    pub min_multiple: f64,
    /// Whether it may change the filter at the chosen step.
    pub filter: FilterChoice,
    /// With [`FilterChoice::Fastest`], how much faster than the scene's another filter's fastest
    /// frame must be for the rule to take it: the fastest of the others is taken where its time
    /// is below the scene's times `1 − filter_margin` (a negative margin prefers the others: a very
    /// negative one takes the fastest other filter within the budget whatever its time). Finite
    /// and below 1; [`FILTER_MARGIN`] by default.
    pub filter_margin: f64,
    /// How many times the bracket between the chosen rung and the next one up is bisected (one
    /// frame each; 0: the ladder's rung), at most [`MAX_REFINEMENTS`]; [`REFINEMENTS`] by
    /// default.
    pub refinements: u32,
}

impl StepRule {
    /// A rule for `budget` with order 2, multiples from 1/8 to 16 of the scene's step, the
    /// scene's filter, [`REFINEMENTS`] bisections between rungs.
    pub fn new(budget: f64) -> Self {
        Self {
            budget,
            order: 2.0,
            max_multiple: 16.0,
            min_multiple: 0.125,
            filter: FilterChoice::Scene,
            filter_margin: FILTER_MARGIN,
            refinements: REFINEMENTS,
        }
    }

    /// Checks the fields.
    pub fn validate(&self) -> Result<()> {
        if !(self.budget.is_finite() && self.budget > 0.0) {
            return Err(Error::InvalidSettings(format!(
                "step error budget {} must be finite and positive",
                self.budget
            )));
        }
        if !(self.filter_margin.is_finite() && self.filter_margin < 1.0) {
            return Err(Error::InvalidSettings(format!(
                "step rule filter margin {} must be finite and below 1",
                self.filter_margin
            )));
        }
        if self.refinements > MAX_REFINEMENTS {
            return Err(Error::InvalidSettings(format!(
                "step rule refinements {} above {MAX_REFINEMENTS}",
                self.refinements
            )));
        }
        if !(self.order.is_finite() && (0.5..=4.0).contains(&self.order)) {
            return Err(Error::InvalidSettings(format!("step rule order {} is not in [0.5, 4]", self.order)));
        }
        // The ladder has two multiples per octave: 2^10 either way is 20 rungs, more than any
        // frame needs (a step beyond the volume's diagonal samples nothing new).
        if !(1.0 / MULTIPLE_LIMIT <= self.min_multiple
            && self.min_multiple <= 1.0
            && 1.0 <= self.max_multiple
            && self.max_multiple <= MULTIPLE_LIMIT)
        {
            return Err(Error::InvalidSettings(format!(
                "step rule multiples [{}, {}] must satisfy 1/{MULTIPLE_LIMIT} <= min <= 1 <= max <= {MULTIPLE_LIMIT}",
                self.min_multiple, self.max_multiple
            )));
        }
        Ok(())
    }
}

/// One multiple the rule measured.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepRung {
    /// Multiple of the scene's step.
    pub multiple: f64,
    /// The step, world units.
    pub step: f64,
    /// Estimated RGB RMSE of the frame at this step.
    pub estimate: f64,
    /// Multiple of the scene's step of the pilot it was estimated against.
    pub pilot_multiple: f64,
    /// GPU time of its frame, where the queue has timestamps.
    pub gpu_ns: Option<u64>,
    /// Samples of its frame.
    pub samples: u64,
}

/// One filter [`FilterChoice::Fastest`] tried at the chosen step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FilterTrial {
    /// The filter.
    pub filtering: Filtering,
    /// Its frame's estimated RGB RMSE at the chosen step (against the scene's filter's pilot).
    pub estimate: f64,
    /// The fastest of its [`FILTER_TIMING_ROUNDS`] + 1 frames at the chosen step, interleaved
    /// with the other filters' within the budget; `None` where it was not timed: its estimate
    /// over the budget, fewer than two filters within it, or no timestamps.
    pub gpu_ns: Option<u64>,
}

/// The step the rule chose, and what it measured to choose it.
#[derive(Debug, Clone, PartialEq)]
pub struct StepChoice {
    /// The budget it was chosen for.
    pub budget: f64,
    /// The scene's step, world units (multiple 1).
    pub base_step: f64,
    /// The chosen multiple of it.
    pub multiple: f64,
    /// The chosen step, world units.
    pub step: f64,
    /// Its estimated error (at most the budget).
    pub estimate: f64,
    /// Every multiple measured, in the order measured (the chosen one among them).
    pub rungs: Vec<StepRung>,
    /// The filter to render with: the scene's, or the one [`FilterChoice::Fastest`] chose.
    pub filtering: Filtering,
    /// What [`FilterChoice::Fastest`] measured at the chosen step, the scene's filter first
    /// (empty with [`FilterChoice::Scene`], or where no other filter would be applied as itself).
    pub filter_trials: Vec<FilterTrial>,
    /// Frames rendered to choose (the rungs, the pilots and the filters' trials).
    pub frames: usize,
    /// Their GPU time together, where the queue has timestamps.
    pub gpu_ns: Option<u64>,
}

impl StepChoice {
    /// `settings` with the chosen step and filter.
    pub fn apply(&self, settings: &RenderSettings) -> RenderSettings {
        RenderSettings { step: StepSize::World(self.step), filtering: self.filtering, ..settings.clone() }
    }

    /// The multiples measured, one line each, for reports.
    pub fn describe(&self) -> String {
        let mut text = format!(
            "step from error budget {:.3e}: {}x the scene's step ({:.4e} world units), estimated RMSE {:.3e}; \
             {} frames{}\n",
            self.budget,
            self.multiple,
            self.step,
            self.estimate,
            self.frames,
            self.gpu_ns.map_or(String::new(), |ns| format!(", {:.1} ms GPU", ns as f64 * 1e-6)),
        );
        let mut rungs = self.rungs.clone();
        rungs.sort_by(|a, b| a.multiple.total_cmp(&b.multiple));
        for r in &rungs {
            let mark = if r.multiple == self.multiple { "  <- chosen" } else { "" };
            text.push_str(&format!(
                "  x{:<6} estimate {:.3e} (pilot x{}){}{mark}\n",
                r.multiple,
                r.estimate,
                r.pilot_multiple,
                r.gpu_ns.map_or(String::new(), |ns| format!(", {:.2} ms", ns as f64 * 1e-6)),
            ));
        }
        for t in &self.filter_trials {
            let mark = if t.filtering == self.filtering { "  <- chosen" } else { "" };
            text.push_str(&format!(
                "  filter {:<8} estimate {:.3e} at x{}{}{mark}\n",
                t.filtering.name(),
                t.estimate,
                self.multiple,
                t.gpu_ns.map_or(", not timed".into(), |ns| format!(
                    ", fastest of {} frames {:.2} ms",
                    FILTER_TIMING_ROUNDS + 1,
                    ns as f64 * 1e-6
                )),
            ));
        }
        text
    }
}

/// The multiple of ladder index `k`: `2^⌊k/2⌋`, times 1.5 for odd `k` (…, 0.5, 0.75, 1, 1.5, 2,
/// 3, …). Index `k − 4` is a quarter of index `k`.
fn ladder(k: i32) -> f64 {
    let octave = 2f64.powi(k.div_euclid(2));
    if k.rem_euclid(2) == 1 {
        1.5 * octave
    } else {
        octave
    }
}

/// Ladder indices `k` from the pilot of `k` to `k`: a quarter.
const PILOT_RUNGS: i32 = 4;

/// The multiple between `low` and `high` a bisection tries: their geometric mean to three
/// significant digits, or `None` where that rounding leaves nothing strictly between them.
fn between(low: f64, high: f64) -> Option<f64> {
    let mean = (low * high).sqrt();
    if !(mean.is_finite() && mean > 0.0) {
        return None;
    }
    let exponent = mean.log10().floor() as i32 - 2;
    // Through the three digits' text, so that the multiple is the f64 nearest to them (the
    // product of the rounded digits and 10^exponent can be its neighbour: 4.8999… for 4.9).
    let digits = (mean / 10f64.powi(exponent)).round();
    let rounded: f64 = format!("{digits}e{exponent}").parse().ok()?;
    (low < rounded && rounded < high).then_some(rounded)
}

/// Chooses the coarsest step of the ladder whose estimated error for `frame` is within
/// `rule.budget`, refined between the chosen rung and the next (the module's documentation says
/// how). The path must sample at the step: the
/// ray caster, or slices with [`SliceGeometry::ObjectAlignedAtStep`] or
/// [`SliceGeometry::ViewAligned`]. Errors: [`Error::InvalidSettings`] for a bad rule or a path
/// whose samples do not follow the step, [`Error::StepErrorNotReached`] when even the finest
/// multiple is above the budget, and whatever rendering a rung returns: the pilot samples four
/// times as finely as the finest rung, so on a driver with a loop budget (lavapipe) a long ray
/// that renders at the scene's step can be refused there ([`Error::TooLarge`], naming the
/// segments).
pub fn choose_step(
    renderer: &mut Renderer,
    resources: &SceneResources,
    frame: &Frame,
    rule: &StepRule,
) -> Result<StepChoice> {
    rule.validate()?;
    if let RenderPath::Slices(s) = frame.path {
        if let SliceGeometry::ObjectAligned { .. } = s.geometry {
            return Err(Error::InvalidSettings(
                "a step from an error budget needs a path whose samples follow the step: slices of geometry \
                 \"object\" are spaced by slices per voxel (use \"object-step\" or \"view\", or the ray caster)"
                    .into(),
            ));
        }
    }
    frame.settings.validate(&resources.volume)?;
    let k_max = (0..).take_while(|&k| ladder(k) <= rule.max_multiple).last().unwrap_or(0);
    let k_min = (0..).map(|k: i32| -k).take_while(|&k| ladder(k) >= rule.min_multiple).last().unwrap_or(0);
    let mut run = Calibration {
        renderer,
        resources,
        frame,
        base_step: frame.settings.world_step(&resources.volume),
        order: rule.order,
        rungs: Vec::new(),
        frames: 0,
        gpu_ns: Some(0),
    };
    let mut pilot = run.pilot(-PILOT_RUNGS)?;
    let first = run.rung(0, &pilot)?;
    let (chosen_k, estimate) = if first <= rule.budget {
        let mut best = (0, first);
        for k in 1..=k_max {
            let e = run.rung(k, &pilot)?;
            if e > rule.budget {
                break;
            }
            best = (k, e);
        }
        best
    } else {
        let mut k = 0;
        let mut last = first;
        loop {
            k -= 1;
            if k < k_min {
                return Err(Error::StepErrorNotReached {
                    budget: rule.budget,
                    finest_multiple: ladder(k + 1),
                    estimate: last,
                });
            }
            // Each finer multiple needs a pilot a quarter of it, so a descent renders two frames
            // per rung (the pilot without early termination).
            if pilot.k > k - PILOT_RUNGS {
                pilot = run.pilot(k - PILOT_RUNGS)?;
            }
            last = run.rung(k, &pilot)?;
            if last <= rule.budget {
                break (k, last);
            }
        }
    };
    // The bracket: the chosen rung and the next one up, measured over the budget wherever the
    // chosen rung is not the coarsest allowed (the climb stopped there, or the descent came from
    // it). Its bisections never try a multiple above one measured over the budget.
    let (mut multiple, mut estimate) = (ladder(chosen_k), estimate);
    if chosen_k < k_max {
        let mut over = ladder(chosen_k + 1);
        debug_assert!(over <= rule.max_multiple, "the bracket's upper rung x{over} was measured");
        for _ in 0..rule.refinements {
            let Some(m) = between(multiple, over) else { break };
            let e = run.rung_at(m, &pilot)?;
            if e <= rule.budget {
                (multiple, estimate) = (m, e);
            } else {
                over = m;
            }
        }
    }
    let (filtering, filter_trials) = match rule.filter {
        FilterChoice::Scene => (frame.settings.filtering, Vec::new()),
        FilterChoice::Fastest => {
            let chosen = run.rungs.iter().rev().find(|r| r.multiple == multiple).and_then(|r| r.gpu_ns);
            run.choose_filter(multiple, (estimate, chosen), rule, &pilot)?
        }
    };
    let estimate = filter_trials.iter().find(|t| t.filtering == filtering).map_or(estimate, |t| t.estimate);
    Ok(StepChoice {
        budget: rule.budget,
        base_step: run.base_step,
        multiple,
        step: run.base_step * multiple,
        estimate,
        rungs: run.rungs,
        filtering,
        filter_trials,
        frames: run.frames,
        gpu_ns: run.gpu_ns,
    })
}

/// The frame a rung is estimated against: ladder index and pixels.
struct Pilot {
    k: i32,
    pixels: Vec<[f32; 4]>,
}

/// The frames of one [`choose_step`], and what they measured.
struct Calibration<'a, 'f> {
    renderer: &'a mut Renderer,
    resources: &'a SceneResources,
    frame: &'a Frame<'f>,
    base_step: f64,
    order: f64,
    rungs: Vec<StepRung>,
    frames: usize,
    gpu_ns: Option<u64>,
}

impl Calibration<'_, '_> {
    /// The frame at `multiple` of the scene's step, early termination as the frame has it or off.
    fn render(&mut self, multiple: f64, terminate: bool) -> Result<RenderOutput> {
        self.render_filtered(multiple, terminate, self.frame.settings.filtering)
    }

    /// [`Self::render`] with `filtering`.
    fn render_filtered(&mut self, multiple: f64, terminate: bool, filtering: Filtering) -> Result<RenderOutput> {
        let frame = self.frame;
        let settings = RenderSettings {
            step: StepSize::World(self.base_step * multiple),
            early_termination: if terminate { frame.settings.early_termination } else { None },
            filtering,
            ..frame.settings.clone()
        };
        let out =
            self.renderer.render(frame.path, self.resources, frame.camera, &settings, frame.width, frame.height)?;
        self.frames += 1;
        self.gpu_ns = self.gpu_ns.zip(out.gpu_ns).map(|(a, b)| a + b);
        Ok(out)
    }

    /// The pilot at ladder index `k`, without early termination (so that its bias, which
    /// changes little with the step, does not cancel from the estimate).
    fn pilot(&mut self, k: i32) -> Result<Pilot> {
        Ok(Pilot { k, pixels: self.render(ladder(k), false)?.pixels })
    }

    /// The estimated error of `out`, a frame at `multiple`, against `pilot`.
    fn estimate(&self, out: &RenderOutput, multiple: f64, pilot: &Pilot) -> f64 {
        let difference = image_difference(&out.pixels, &pilot.pixels).0;
        difference / (1.0 - (ladder(pilot.k) / multiple).powf(self.order))
    }

    /// [`FilterChoice::Fastest`] at `multiple`, whose frame with the scene's filter has
    /// `estimate` and took `gpu_ns`: the filter to render with and the trials (the module's
    /// documentation says how).
    fn choose_filter(
        &mut self,
        multiple: f64,
        (estimate, gpu_ns): (f64, Option<u64>),
        rule: &StepRule,
        pilot: &Pilot,
    ) -> Result<(Filtering, Vec<FilterTrial>)> {
        let scene_filter = self.frame.settings.filtering;
        let applied = |filtering| {
            let settings = RenderSettings { filtering, ..self.frame.settings.clone() };
            RenderPlan::new(self.resources, self.frame.camera, &settings).applied_filtering()
        };
        let scene_applied = applied(scene_filter);
        let mut trials = vec![FilterTrial { filtering: scene_filter, estimate, gpu_ns: None }];
        let mut fastest = vec![gpu_ns];
        // Only a filter that is what it says: manual filtering is the packed copy's image,
        // slower, so it is an alternative to neither.
        for filtering in [Filtering::Packed, Filtering::Hardware] {
            if applied(filtering) != filtering || filtering == scene_applied {
                continue;
            }
            let out = self.render_filtered(multiple, true, filtering)?;
            let estimate = self.estimate(&out, multiple, pilot);
            trials.push(FilterTrial { filtering, estimate, gpu_ns: None });
            fastest.push(out.gpu_ns);
        }
        if trials.len() == 1 {
            return Ok((scene_filter, Vec::new()));
        }
        let within: Vec<usize> = (0..trials.len()).filter(|&i| trials[i].estimate <= rule.budget).collect();
        if within.len() < 2 {
            return Ok((scene_filter, trials));
        }
        // Interleaved, so a slow spell of the machine falls on every candidate alike; the
        // fastest frame of each, the one least disturbed.
        for _ in 0..FILTER_TIMING_ROUNDS {
            for &i in &within {
                let ns = self.render_filtered(multiple, true, trials[i].filtering)?.gpu_ns;
                fastest[i] = fastest[i].zip(ns).map(|(best, ns)| best.min(ns));
            }
        }
        // Without a time for every candidate (no timestamps) nothing is compared.
        if within.iter().any(|&i| fastest[i].is_none()) {
            return Ok((scene_filter, trials));
        }
        for &i in &within {
            trials[i].gpu_ns = fastest[i];
        }
        let scene_ns = trials[0].gpu_ns.map_or(f64::INFINITY, |ns| ns as f64);
        // The fastest of the others, against the scene's filter and the margin (a negative
        // margin prefers the others unless they are slower by more than it allows).
        let best = within
            .iter()
            .filter(|&&i| i > 0)
            .filter_map(|&i| trials[i].gpu_ns.map(|ns| (ns, trials[i].filtering)))
            .min_by_key(|&(ns, _)| ns);
        let filtering = match best {
            Some((ns, filtering)) if (ns as f64) < scene_ns * (1.0 - rule.filter_margin) => filtering,
            _ => scene_filter,
        };
        Ok((filtering, trials))
    }

    /// Renders ladder index `k`, records its rung, returns its estimate.
    fn rung(&mut self, k: i32, pilot: &Pilot) -> Result<f64> {
        self.rung_at(ladder(k), pilot)
    }

    /// Renders `multiple` of the scene's step (a rung or a bisection's), records it, returns its
    /// estimate.
    fn rung_at(&mut self, multiple: f64, pilot: &Pilot) -> Result<f64> {
        let pilot_multiple = ladder(pilot.k);
        let out = self.render(multiple, true)?;
        let estimate = self.estimate(&out, multiple, pilot);
        self.rungs.push(StepRung {
            multiple,
            step: self.base_step * multiple,
            estimate,
            pilot_multiple,
            gpu_ns: out.gpu_ns,
            samples: out.samples,
        });
        Ok(estimate)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_ladder_goes_by_halves_and_quarters() {
        let got: Vec<f64> = (-4..=6).map(ladder).collect();
        assert_eq!(got, [0.25, 0.375, 0.5, 0.75, 1.0, 1.5, 2.0, 3.0, 4.0, 6.0, 8.0]);
        for k in -8..12 {
            assert_eq!(ladder(k - PILOT_RUNGS) * 4.0, ladder(k), "k {k}");
        }
    }

    #[test]
    fn bisections_take_three_digit_geometric_means_strictly_inside() {
        assert_eq!(between(6.0, 8.0), Some(6.93));
        assert_eq!(between(4.0, 6.0), Some(4.9));
        assert_eq!(between(1.0, 1.5), Some(1.22));
        assert_eq!(between(0.5, 0.75), Some(0.612));
        assert_eq!(between(8.0, 12.0), Some(9.8));
        assert_eq!(between(12.0, 16.0), Some(13.9));
        // Nothing strictly between at three digits, nor for brackets that are not multiples.
        assert_eq!(between(6.92, 6.93), None);
        assert_eq!(between(6.93, 6.93), None);
        assert_eq!(between(0.0, 2.0), None);
        assert_eq!(between(f64::NAN, 2.0), None);
        assert_eq!(between(1.0, f64::INFINITY), None);
        // Three bisections, either way, from any bracket of the ladder stay strictly inside it.
        for k in -6..8 {
            for way in 0..8 {
                let (mut low, mut high) = (ladder(k), ladder(k + 1));
                for step in 0..3 {
                    let m = between(low, high).unwrap_or_else(|| panic!("k {k}, bisection {step}"));
                    assert!(low < m && m < high, "k {k}: {low} < {m} < {high}");
                    (low, high) = if way >> step & 1 == 0 { (m, high) } else { (low, m) };
                }
            }
        }
    }

    #[test]
    fn bad_rules_are_refused() {
        for rule in [
            StepRule::new(0.0),
            StepRule::new(-1.0),
            StepRule::new(f64::NAN),
            StepRule::new(f64::INFINITY),
            StepRule { order: 0.0, ..StepRule::new(0.01) },
            StepRule { max_multiple: 0.5, ..StepRule::new(0.01) },
            StepRule { min_multiple: 0.0, ..StepRule::new(0.01) },
            StepRule { min_multiple: 2.0, ..StepRule::new(0.01) },
            StepRule { max_multiple: 1e300, ..StepRule::new(0.01) },
            StepRule { min_multiple: 1e-300, ..StepRule::new(0.01) },
            StepRule { max_multiple: f64::NAN, ..StepRule::new(0.01) },
            StepRule { filter_margin: f64::NAN, ..StepRule::new(0.01) },
            StepRule { filter_margin: 1.0, ..StepRule::new(0.01) },
            StepRule { filter_margin: f64::NEG_INFINITY, ..StepRule::new(0.01) },
            StepRule { refinements: MAX_REFINEMENTS + 1, ..StepRule::new(0.01) },
        ] {
            assert!(matches!(rule.validate(), Err(Error::InvalidSettings(_))), "{rule:?}");
        }
        assert!(StepRule::new(0.01).validate().is_ok());
    }
}
