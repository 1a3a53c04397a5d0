//! The step from an error budget (`vkdvr::render::choose_step`) against the f64 reference: its
//! estimates track each step's true error, the step it chooses is within the budget, early
//! termination's bias is in the estimate, and what it cannot do is an error.

mod common;

use glam::DVec3;
use vkdvr::reference::render_image;
use vkdvr::render::{
    choose_step, FilterChoice, Frame, RenderPath, Renderer, SceneResources, SliceGeometry, SliceSettings, StepRule,
    FILTER_MARGIN, FILTER_TIMING_ROUNDS, REFINEMENTS,
};
use vkdvr::scene::{builtin, Camera, ControlPoint, Filtering, Projection, RenderSettings, StepSize, TransferFunction};
use vkdvr::study::ErrorMetrics;
use vkdvr::Error;

fn cp(value: f64, color: [f64; 3], extinction: f64) -> ControlPoint {
    ControlPoint { value, color, extinction }
}

/// For every multiple the rule measured: (multiple, estimate, true RMSE against `reference`).
fn rung_errors(
    renderer: &mut Renderer,
    resources: &SceneResources,
    frame: &Frame,
    choice: &vkdvr::render::StepChoice,
    reference: &[[f64; 4]],
) -> Vec<(f64, f64, f64)> {
    choice
        .rungs
        .iter()
        .map(|r| {
            let settings = RenderSettings { step: StepSize::World(r.step), ..frame.settings.clone() };
            let out =
                renderer.render(frame.path, resources, frame.camera, &settings, frame.width, frame.height).unwrap();
            (r.multiple, r.estimate, ErrorMetrics::compare(&out.pixels, reference).rmse)
        })
        .collect()
}

/// The f64 reference of the MRI head (`common::brainsmall`) at `w`×`h` on a black background,
/// with its transfer function.
fn brainsmall_reference(resources: &SceneResources, camera: &Camera, w: u32, h: u32) -> Vec<[f64; 4]> {
    let tf = vkdvr::scene::loaders::load_transfer_function(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../shared/data/tf/brainsmall.json"
    ))
    .unwrap();
    render_image(&resources.volume, &tf, camera, w, h, [0.0; 3], 1e-7).unwrap()
}

/// A smooth scene (a Gaussian blob, σ and colour linear in the value, an exact two-entry table,
/// manual trilinear: the study's order-2 scene): every estimate is within 3–5 % of the true error
/// against the f64 reference. For budgets between the rungs' errors the ladder alone takes the
/// coarsest rung whose true error is within the budget. Its bisections take a step from that
/// rung up to, not including, the next rung, with its estimate within the budget (and its true
/// error within the estimate's accuracy of it), coarser than the rung on at least half of the
/// brackets; their estimates track the true error as the ladder's do.
#[test]
fn estimates_track_the_true_error_on_a_smooth_scene() {
    let ctx = common::context();
    let (volume, tf, resources, camera) = common::smooth_blob(&ctx);
    let (w, h) = (32, 32);
    let settings = RenderSettings {
        step: StepSize::Voxels(0.5),
        early_termination: None,
        filtering: Filtering::Manual,
        lut_resolution: 2,
        background: [0.0; 3],
        ..RenderSettings::default()
    };
    let reference = render_image(&volume, &tf, &camera, w, h, settings.background, 1e-10).unwrap();
    let mut renderer = Renderer::new(&ctx).unwrap();
    let frame = Frame { path: &RenderPath::RayCast, camera: &camera, settings: &settings, width: w, height: h };

    // A budget no rung reaches climbs the whole ladder: every multiple from 1 to 16.
    let all = choose_step(&mut renderer, &resources, &frame, &StepRule::new(1.0)).unwrap();
    let errors = rung_errors(&mut renderer, &resources, &frame, &all, &reference);
    eprintln!("estimates_track_the_true_error_on_a_smooth_scene: (multiple, estimate, true) {errors:?}");
    assert_eq!(all.multiple, 16.0);
    assert_eq!(errors.len(), 9, "{errors:?}");
    for &(m, estimate, truth) in &errors {
        assert!(truth > 1e-5, "x{m}: the error {truth:e} should be well above f32's floor");
        let ratio = estimate / truth;
        assert!((0.97..=1.05).contains(&ratio), "x{m}: estimate {estimate:e} against {truth:e} ({ratio:.3})");
    }
    // The errors rise with the step, so a budget between two rungs' errors picks the lower one.
    for pair in errors.windows(2) {
        assert!(pair[1].2 > pair[0].2 * 1.3, "errors should rise with the step: {errors:?}");
    }
    let mut moved = 0;
    for i in 0..errors.len() - 1 {
        let budget = (errors[i].1 * errors[i + 1].1).sqrt();
        let ladder = StepRule { refinements: 0, ..StepRule::new(budget) };
        let choice = choose_step(&mut renderer, &resources, &frame, &ladder).unwrap();
        assert_eq!(choice.multiple, errors[i].0, "budget {budget:e}: {}", choice.describe());
        assert!(errors[i].2 <= budget, "budget {budget:e}: the chosen step's error is {:e}", errors[i].2);
        assert!((choice.step - choice.base_step * choice.multiple).abs() < 1e-12);
        let applied = choice.apply(&settings);
        assert_eq!(applied.step, StepSize::World(choice.step));
        assert_eq!(applied.early_termination, settings.early_termination);

        let refined = choose_step(&mut renderer, &resources, &frame, &StepRule::new(budget)).unwrap();
        let text = refined.describe();
        let (low, high) = (errors[i].0, errors[i + 1].0);
        assert!(low <= refined.multiple && refined.multiple < high, "budget {budget:e}: {text}");
        assert_eq!(refined.rungs.len(), choice.rungs.len() + REFINEMENTS as usize, "{text}");
        assert!(refined.estimate <= budget, "{text}");
        // The coarsest measured within the budget: every coarser multiple was above it.
        for r in refined.rungs.iter().filter(|r| r.multiple > refined.multiple) {
            assert!(r.estimate > budget, "x{} within the budget above the choice: {text}", r.multiple);
        }
        // The rule bounds the estimate; the truth is within the estimate's accuracy (3 % here,
        // above) of it, so near the budget it may sit that much above.
        for &(m, estimate, truth) in &rung_errors(&mut renderer, &resources, &frame, &refined, &reference) {
            let ratio = estimate / truth;
            assert!((0.97..=1.05).contains(&ratio), "x{m}: estimate {estimate:e} against {truth:e} ({ratio:.3})");
            if m == refined.multiple {
                assert!(truth <= budget / 0.97, "budget {budget:e}: x{m} has error {truth:e}");
            }
        }
        moved += usize::from(refined.multiple > choice.multiple);
    }
    // The error between rungs is not smooth in the step (where the samples fall against the
    // voxels changes with it: ×3.11 errs more than ×3.46 here), so a bisection can stay at the
    // rung; on most brackets it finds a coarser step within the budget (measured: seven of eight,
    // 10–16 % coarser).
    assert!(2 * moved >= errors.len() - 1, "the bisections moved {moved} of {} choices", errors.len() - 1);
    // Below the finest rung's error the rule descends the ladder to a finer step than the scene's.
    let budget = errors[0].1 * 0.5;
    let fine = choose_step(&mut renderer, &resources, &frame, &StepRule::new(budget)).unwrap();
    assert!(fine.multiple < 1.0, "{}", fine.describe());
    let out = renderer.render(&RenderPath::RayCast, &resources, &camera, &fine.apply(&settings), w, h).unwrap();
    let truth = ErrorMetrics::compare(&out.pixels, &reference).rmse;
    assert!(truth <= budget, "x{}: error {truth:e} above the budget {budget:e}", fine.multiple);
    common::assert_no_validation_messages(&ctx);
}

/// Real data at the default settings (early termination on, the packed filter, a 1024-entry
/// table): the MRI head. The estimates are within 10–15 % of the true error (measured: 1.00–1.07)
/// and the chosen step's true error is within the budget (the estimate is above the truth here).
#[test]
fn the_chosen_step_is_within_the_budget_on_real_data() {
    let ctx = common::context();
    let (resources, camera) = common::brainsmall(&ctx);
    let (w, h) = (48, 48);
    let settings = RenderSettings { background: [0.0; 3], ..RenderSettings::default() };
    assert!(settings.early_termination.is_some(), "the default terminates early");
    let reference = brainsmall_reference(&resources, &camera, w, h);
    let mut renderer = Renderer::new(&ctx).unwrap();
    let frame = Frame { path: &RenderPath::RayCast, camera: &camera, settings: &settings, width: w, height: h };
    let all = choose_step(&mut renderer, &resources, &frame, &StepRule::new(1.0)).unwrap();
    let errors = rung_errors(&mut renderer, &resources, &frame, &all, &reference);
    eprintln!("the_chosen_step_is_within_the_budget_on_real_data: (multiple, estimate, true) {errors:?}");
    for &(m, estimate, truth) in &errors {
        let ratio = estimate / truth;
        assert!((0.9..=1.15).contains(&ratio), "x{m}: estimate {estimate:e} against {truth:e} ({ratio:.3})");
    }
    for budget in [2e-3, 5e-3, 1e-2] {
        let ladder = StepRule { refinements: 0, ..StepRule::new(budget) };
        let rung = choose_step(&mut renderer, &resources, &frame, &ladder).unwrap();
        let choice = choose_step(&mut renderer, &resources, &frame, &StepRule::new(budget)).unwrap();
        let text = choice.describe();
        assert!(choice.multiple > 1.0, "budget {budget:e}: {text}");
        // The bisections start from the ladder's choice and stay below the next rung.
        let next = rung.rungs.iter().map(|r| r.multiple).fold(0.0, f64::max);
        assert!(rung.multiple <= choice.multiple && choice.multiple < next, "ladder x{}: {text}", rung.multiple);
        let out = renderer.render(frame.path, &resources, &camera, &rung.apply(&settings), w, h).unwrap();
        let truth = ErrorMetrics::compare(&out.pixels, &reference).rmse;
        assert!(truth <= budget, "budget {budget:e}: x{} has error {truth:e}", rung.multiple);
        // At the bisected step the estimate is at the budget, so the truth is within the
        // estimate's accuracy here (10-15 %, above) of it; the estimates at the bisections'
        // multiples track the truth as the ladder's do.
        for &(m, estimate, truth) in &rung_errors(&mut renderer, &resources, &frame, &choice, &reference) {
            let ratio = estimate / truth;
            assert!((0.9..=1.15).contains(&ratio), "x{m}: estimate {estimate:e} against {truth:e} ({ratio:.3})");
            if m == choice.multiple {
                assert!(truth <= budget / 0.9, "budget {budget:e}: x{m} has error {truth:e}");
            }
        }
    }
    common::assert_no_validation_messages(&ctx);
}

/// [`FilterChoice::Fastest`] on real data (the MRI head, u8, where the sampler's 8-bit weights
/// err and the packed copy does not): it reports each filter it tried at the chosen step with
/// its estimate, times them only where both are within the budget, and the frame of each one
/// within it has a true error within the budget, so whichever the timing picks, the budget
/// holds. Another filter than the scene's is taken only where its fastest frame beat the scene's
/// by the margin (forced both ways by the margin), from either filter as the scene's, and a
/// budget between the two filters' estimates keeps the packed copy whatever the timing.
/// A filter margin that takes the other filter whenever it is within the budget.
const FORCE_OTHER: f64 = -1e9;

#[test]
fn the_filter_choice_keeps_the_budget() {
    let ctx = common::context();
    let (resources, camera) = common::brainsmall(&ctx);
    let (w, h) = (48, 48);
    let packed_settings = RenderSettings { background: [0.0; 3], ..RenderSettings::default() };
    assert_eq!(packed_settings.filtering, Filtering::Packed, "the default filter");
    let hardware_settings = RenderSettings { filtering: Filtering::Hardware, ..packed_settings.clone() };
    let reference = brainsmall_reference(&resources, &camera, w, h);
    let mut renderer = Renderer::new(&ctx).unwrap();
    // One choice: what it reports and renders is within the budget, whichever filter the timing
    // favours. Returns the chosen multiple and the two filters' estimates (the scene's first).
    // The ladder's rungs only (no bisections), so that two budgets can share a step.
    let mut check = |settings: &RenderSettings, budget: f64, margin: f64| {
        let frame = Frame { path: &RenderPath::RayCast, camera: &camera, settings, width: w, height: h };
        let rule =
            StepRule { filter: FilterChoice::Fastest, filter_margin: margin, refinements: 0, ..StepRule::new(budget) };
        let choice = choose_step(&mut renderer, &resources, &frame, &rule).unwrap();
        let text = choice.describe();
        eprintln!("the_filter_choice_keeps_the_budget (margin {margin}): {text}");
        let trials = &choice.filter_trials;
        let other = if settings.filtering == Filtering::Packed { Filtering::Hardware } else { Filtering::Packed };
        let filters: Vec<Filtering> = trials.iter().map(|t| t.filtering).collect();
        assert_eq!(filters, [settings.filtering, other], "the scene's filter first: {text}");
        // Timed (lavapipe has timestamps) exactly where both are within the budget: the pilot,
        // the rungs, the other filter's frame, and 3 more frames of each.
        let both = trials.iter().all(|t| t.estimate <= budget);
        assert!(trials.iter().all(|t| t.gpu_ns.is_some() == both), "{text}");
        let timed = if both { 2 * FILTER_TIMING_ROUNDS } else { 0 };
        assert_eq!(choice.frames, 1 + choice.rungs.len() + 1 + timed, "{text}");
        for t in trials.iter().filter(|t| t.estimate <= budget) {
            let at = RenderSettings { step: StepSize::World(choice.step), filtering: t.filtering, ..settings.clone() };
            let out = renderer.render(&RenderPath::RayCast, &resources, &camera, &at, w, h).unwrap();
            let truth = ErrorMetrics::compare(&out.pixels, &reference).rmse;
            assert!(truth <= budget, "{:?} at x{}: error {truth:e} above {budget:e}", t.filtering, choice.multiple);
        }
        let chosen = trials.iter().find(|t| t.filtering == choice.filtering).unwrap();
        assert!(chosen.estimate <= budget && choice.estimate == chosen.estimate, "{text}");
        if choice.filtering != settings.filtering {
            let (ns, scene_ns) = (chosen.gpu_ns.unwrap() as f64, trials[0].gpu_ns.unwrap() as f64);
            assert!(ns < scene_ns * (1.0 - margin), "{text}");
        }
        // A margin of -10^9 takes the other filter wherever it is within the budget (unless it
        // is a billion times slower); one of 0.99 keeps the scene's unless the other is 100x
        // faster.
        if margin == FORCE_OTHER && trials[1].estimate <= budget {
            assert_eq!(choice.filtering, other, "{text}");
        }
        if trials[1].estimate > budget || margin == 0.99 {
            assert_eq!(choice.filtering, settings.filtering, "{text}");
        }
        let applied = choice.apply(settings);
        assert_eq!((applied.step, applied.filtering), (StepSize::World(choice.step), choice.filtering));
        (choice.multiple, trials[0].estimate, trials[1].estimate)
    };
    let (multiple, packed, hardware) = check(&packed_settings, 2e-3, FILTER_MARGIN);
    check(&packed_settings, 5e-3, FILTER_MARGIN);
    check(&packed_settings, 1e-2, FILTER_MARGIN);
    // Both outcomes, whatever the timing: the other filter taken, and kept out (at a budget
    // both filters are within, so that the first is shown).
    let (_, packed_at, hardware_at) = check(&packed_settings, 1e-2, FORCE_OTHER);
    assert!(packed_at <= 1e-2 && hardware_at <= 1e-2, "both within the budget: {packed_at:e}, {hardware_at:e}");
    check(&packed_settings, 1e-2, 0.99);
    // The sampler's filter as the scene's: the packed copy is the alternative.
    let (_, hardware_at, packed_at) = check(&hardware_settings, 1e-2, FORCE_OTHER);
    assert!(packed_at <= 1e-2 && hardware_at <= 1e-2, "both within the budget: {packed_at:e}, {hardware_at:e}");
    // A budget between the two filters' estimates at the same step: the 8-bit weights exceed it,
    // so the sampler's filter is neither timed nor taken however small the margin.
    assert!(hardware > packed * 1.01, "the 8-bit weights should err on u8 data: {packed:e} against {hardware:e}");
    let (again, _, refused) = check(&packed_settings, 0.5 * (packed + hardware), FORCE_OTHER);
    assert_eq!((again, refused), (multiple, hardware), "the same step");
    // The default rule keeps the scene's filter and tries no other.
    let frame = Frame { path: &RenderPath::RayCast, camera: &camera, settings: &packed_settings, width: w, height: h };
    let choice = choose_step(&mut renderer, &resources, &frame, &StepRule::new(1e-2)).unwrap();
    assert!(choice.filter_trials.is_empty() && choice.filtering == Filtering::Packed, "{}", choice.describe());
    assert_eq!(choice.frames, 1 + choice.rungs.len());
    // With bisections (the default rule's bisections moved this step off the ladder's rung),
    // the filters are tried, and the one taken stays within the budget, at the bisected step.
    let ladder = StepRule { refinements: 0, ..StepRule::new(1e-2) };
    let rung = choose_step(&mut renderer, &resources, &frame, &ladder).unwrap();
    assert!(choice.multiple > rung.multiple, "x{} against the rung x{}", choice.multiple, rung.multiple);
    assert_eq!(choice.rungs.len(), rung.rungs.len() + REFINEMENTS as usize, "{}", choice.describe());
    let rule = StepRule { filter: FilterChoice::Fastest, filter_margin: FORCE_OTHER, ..StepRule::new(1e-2) };
    let bisected = choose_step(&mut renderer, &resources, &frame, &rule).unwrap();
    let text = bisected.describe();
    assert_eq!(bisected.multiple, choice.multiple, "the same frames, the same step: {text}");
    assert_eq!(bisected.filter_trials.len(), 2, "{text}");
    let chosen = bisected.filter_trials.iter().find(|t| t.filtering == bisected.filtering).unwrap();
    assert!(chosen.estimate <= 1e-2, "{text}");
    if bisected.filter_trials[1].estimate <= 1e-2 {
        assert_eq!(bisected.filtering, Filtering::Hardware, "the margin takes the other filter: {text}");
    }
    let out =
        renderer.render(&RenderPath::RayCast, &resources, &camera, &bisected.apply(&packed_settings), w, h).unwrap();
    let truth = ErrorMetrics::compare(&out.pixels, &reference).rmse;
    assert!(truth <= 1e-2 / 0.9, "x{}: error {truth:e}: {text}", bisected.multiple);
    common::assert_no_validation_messages(&ctx);
}

/// A homogeneous slab, where every step is exact and only early termination errs: the pilot
/// renders without termination, so its bias is in the estimate, the rule refuses a budget below
/// it (a finer step does not remove it) and meets one above it.
#[test]
fn early_termination_bias_is_in_the_estimate() {
    let ctx = common::context();
    let volume = builtin::constant([4, 4, 8], [0.25, 0.25, 0.25], 0.5).unwrap();
    let color = [0.9, 0.6, 0.2];
    let sigma = 3.0;
    let tf = TransferFunction::constant(color, sigma).unwrap();
    let resources = SceneResources::new(&ctx, &volume, &tf, 16).unwrap();
    let camera =
        Camera::look_at(DVec3::new(0.0, 0.0, 5.0), DVec3::ZERO, DVec3::Y, Projection::Orthographic { height: 0.7 });
    let threshold = 0.05;
    let background = [0.1, 0.2, 1.0];
    let settings = RenderSettings { early_termination: Some(threshold), background, ..RenderSettings::default() };
    let (w, h) = (8, 8);
    let mut renderer = Renderer::new(&ctx).unwrap();
    let out = renderer.render(&RenderPath::RayCast, &resources, &camera, &settings, w, h).unwrap();
    // The closed form without termination: 2 world units of σ = 3 along z.
    let t = (-sigma * 2.0f64).exp();
    let exact: Vec<[f64; 4]> = (0..w * h)
        .map(|_| [0, 1, 2].map(|c| color[c] * (1.0 - t) + t * background[c]))
        .map(|[r, g, b]| [r, g, b, 1.0 - t])
        .collect();
    let bias = ErrorMetrics::compare(&out.pixels, &exact).rmse;
    assert!(bias > 1e-2, "termination should err here: {bias:e}");
    let frame = Frame { path: &RenderPath::RayCast, camera: &camera, settings: &settings, width: w, height: h };
    match choose_step(&mut renderer, &resources, &frame, &StepRule::new(bias * 0.5)) {
        Err(Error::StepErrorNotReached { budget, finest_multiple, estimate }) => {
            assert_eq!(budget, bias * 0.5);
            assert_eq!(finest_multiple, 0.125);
            assert!(estimate > bias * 0.5, "{estimate:e}");
        }
        other => panic!("a budget below termination's bias {bias:e} was met: {other:?}"),
    }
    let choice = choose_step(&mut renderer, &resources, &frame, &StepRule::new(bias * 1.5)).unwrap();
    let out = renderer.render(&RenderPath::RayCast, &resources, &camera, &choice.apply(&settings), w, h).unwrap();
    let truth = ErrorMetrics::compare(&out.pixels, &exact).rmse;
    assert!(truth <= bias * 1.5, "x{}: error {truth:e}, budget {:e}", choice.multiple, bias * 1.5);
    common::assert_no_validation_messages(&ctx);
}

/// Slices that follow the step take a budget; slices spaced per voxel, and bad rules, are refused
/// with errors that say why.
#[test]
fn paths_that_do_not_follow_the_step_and_bad_budgets_are_refused() {
    let ctx = common::context();
    let volume = builtin::marschner_lobb(16).unwrap();
    let tf = TransferFunction::from_extinction(vec![cp(0.0, [1.0; 3], 0.0), cp(1.0, [1.0, 0.5, 0.2], 6.0)]).unwrap();
    let resources = SceneResources::new(&ctx, &volume, &tf, 64).unwrap();
    let camera = Camera::orbit(DVec3::ZERO, 5.0, 30.0, 20.0, DVec3::Y, Projection::Perspective { fov_y_degrees: 30.0 });
    let settings = RenderSettings::default();
    let mut renderer = Renderer::new(&ctx).unwrap();
    let per_voxel = RenderPath::slices();
    let frame = Frame { path: &per_voxel, camera: &camera, settings: &settings, width: 16, height: 16 };
    let err = choose_step(&mut renderer, &resources, &frame, &StepRule::new(0.01)).unwrap_err().to_string();
    assert!(err.contains("slices of geometry \"object\" are spaced by slices per voxel"), "{err}");
    let at_step =
        RenderPath::Slices(SliceSettings { geometry: SliceGeometry::ObjectAlignedAtStep, ..Default::default() });
    let frame = Frame { path: &at_step, ..frame };
    let ladder = StepRule { refinements: 0, ..StepRule::new(0.01) };
    let choice = choose_step(&mut renderer, &resources, &frame, &ladder).unwrap();
    // The slabs follow the step: their frames' estimates rise with it, and the climb stopped at
    // the first above the budget.
    let estimates: Vec<f64> = choice.rungs.iter().map(|r| r.estimate).collect();
    assert!(estimates.len() >= 2 && estimates.windows(2).all(|e| e[1] > e[0]), "{}", choice.describe());
    assert!(*estimates.last().unwrap() > 0.01, "{}", choice.describe());
    // Bisected: between the ladder's choice and the rung above it, within the budget.
    let refined = choose_step(&mut renderer, &resources, &frame, &StepRule::new(0.01)).unwrap();
    let next = choice.rungs.last().unwrap().multiple;
    assert!(choice.multiple <= refined.multiple && refined.multiple < next, "{}", refined.describe());
    assert!(refined.estimate <= 0.01, "{}", refined.describe());
    for budget in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        let err = choose_step(&mut renderer, &resources, &frame, &StepRule::new(budget)).unwrap_err().to_string();
        assert!(err.contains("must be finite and positive"), "{budget}: {err}");
    }
    common::assert_no_validation_messages(&ctx);
}
