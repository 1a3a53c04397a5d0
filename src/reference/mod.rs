//! The CPU f64 ground truth, and a discrete f64 replay of the GPU scheme. No Vulkan here.
//!
//! # The model
//!
//! Emission–absorption with associated colour (Max, "Optical models for direct volume
//! rendering", IEEE TVCG 1(2), 1995), the model both GPU paths approximate:
//!
//! `I = ∫0^D σ(s(t)) c(s(t)) T(t) dt + T(D) · background`, `T(t) = exp(−∫0^t σ)`,
//!
//! with `s` the volume's trilinear reconstruction ([`crate::scene::Volume::sample`]: texel
//! centres, clamp to edge) or an analytic [`ScalarField`], and `(c, σ)` the transfer function
//! evaluated exactly ([`crate::scene::TransferFunction::evaluate`], piecewise linear, σ possibly
//! `+∞`).
//!
//! # The integrator ([`integrate_ray`])
//!
//! Following the recipe of `NUMERICS.md` (after Novins & Arvo, "Controlled precision volume
//! integration", VolVis 1992, and Weiss & Westermann, "Analytic ray splitting for controlled
//! precision DVR", EuroVis 2021):
//!
//! 1. the ray is walked cell by cell through the trilinear grid (cells between voxel centres and
//!    the clamped half voxels at the faces); inside a cell the scalar is a cubic in t;
//! 2. each cell is split at the extrema of its cubic and at every root of `s(t) = knot`, so on
//!    each piece σ(t) and c(t) are smooth (for analytic fields the crossings are bracketed on a
//!    grid and refined by bisection);
//! 3. each piece is integrated by adaptive Gauss–Kronrod (G7K15) with a formulation that is
//!    exact for constant colour and stable for stiff σ (see `quadrature.rs`), and the pieces are
//!    composed exactly front to back: `C += T·E`, `τ += τ_piece`, `T = exp(−τ)`.
//!
//! There is no early termination; integration stops only when T is exactly 0 in f64 (after an
//! opaque layer, or once τ exceeds ~745), when nothing behind can change the result.
//!
//! # The replay ([`replay_raycast`], [`replay_ray`])
//!
//! The GPU ray caster's discrete scheme (segment midpoints, exponential opacity, jitter, early
//! termination, lookup table or exact TF) in f64, to separate discretization error from f32 and
//! sampler error.

mod erf;
mod field;
mod image;
mod integrate;
mod quadrature;
mod replay;

#[cfg(test)]
mod tests;

pub use erf::{erf, erfc};
pub use field::ScalarField;
pub use image::{render_field, render_image, PROGRESS_BAR_PIXELS};
pub use integrate::{integrate_ray, RayResult, ANALYTIC_BRACKETS, DEFAULT_TOLERANCE};
pub use replay::{replay_field, replay_ray, replay_raycast, ReplayScheme, TfMode, TfSampler};
