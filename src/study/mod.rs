//! Error against run time: sweeps of the rendering paths' parameters, measured against the f64
//! ground truth, written as tables, fronts and plots. No raw Vulkan here: the study speaks to
//! the render API ([`crate::render`]) and the reference ([`crate::reference`]).
//!
//! A study point is a method (the rendering path, [`Method`]: the ray caster or the slice
//! compositor) with its settings (step in voxels, lookup-table resolution, hardware or manual
//! trilinear, early-termination threshold, pre-integration; for slices, geometry, slices per
//! voxel, slices per dispatch K, accumulator format, order) and its measurements:
//!
//! - time: median, min and max GPU time (timestamps) over `runs` warm runs after `warmup`
//!   untimed ones, and the median wall time;
//! - error of the GPU image against [`crate::reference::render_image`] (computed once per scene
//!   and cached by a hash of the scene, [`ground_truth()`]): RMSE, max, p99, PSNR, fraction of
//!   pixel-channels off by more than 1/510, relative error in transmittance ([`ErrorMetrics`]),
//!   and the observed order `p = log2(e(Δ)/e(Δ/2))` along each step polyline;
//! - the split of that error by the f64 replay of the same discrete scheme
//!   ([`crate::reference::replay_raycast`]): replay against reference is the discretization
//!   error (step and table), GPU against replay what f32 and the sampler add ([`ReplaySplit`]);
//!   only for the ray caster without pre-integration (the other schemes have no replay yet).
//!
//! [`plan()`] lists the points, [`run_study`] measures them, [`write_report`] writes
//! `results.csv`, `results.json`, `summary.md`, `error_vs_time.png` and `error_vs_step.png`.
//! Points are grouped into polylines by `method: setting`; both paths share the step axis (for
//! slices, the slab thickness in voxels), so error against GPU time shows them side by side.

pub mod ground_truth;
pub mod method;
pub mod metrics;
pub mod plan;
#[cfg(feature = "plots")]
pub mod plot;
pub mod report;
pub mod runner;
pub mod transform;

pub use ground_truth::{ground_truth, GroundTruth};
pub use method::{replay, Method, MethodParameters, PathParameters};
pub use metrics::{non_dominated, observed_order, ErrorMetrics, Metric, Spread, HALF_LEVEL};
pub use plan::{plan, PlannedPoint, PreintegrationSweep, StudyOptions, SweepOptions};
pub use report::{write_report, REPORT_FILES};
pub use runner::{run_study, ReplaySplit, StudyPoint, StudyProgress, StudyReport, Timing};
