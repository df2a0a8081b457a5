//! # unipose9d
//!
//! Category-agnostic 9D object pose (rotation, translation, metric box size) from one RGB-D frame
//! (or RGB plus predicted metric depth), camera intrinsics and an instance mask, as described in the
//! UniPose9D paper. No category label, CAD model, mean shape or reference view is needed.
//!
//! Stages (see `docs/ARCHITECTURE.md`):
//! 1. [`preprocess`] — valid points, point sampling, ROI crop (paper §3.2, SPEC §2);
//! 2. [`model`] — DINOv2 visual branch, multi-radius PointNet, pair encoder, GM NOCS head and box head
//!    (paper §3.2–3.3, supplement "Network Implementation Details");
//! 3. [`sampler`] — the GM-ODE flow-matching sampler that turns the NOCS head into per-pair NOCS
//!    (paper §3.3, SPEC §7);
//! 4. [`geometry`] — pairwise scale calibration and N-hop RANSAC Kabsch–Umeyama (paper §3.4,
//!    Algorithm 1, SPEC §8).
//!
//! Conventions: OpenCV camera frame, metres, radians; poses map object to camera and are named
//! `camera_from_object`.

pub mod batch;
pub mod conformance;
pub mod dataset;
pub mod error;
pub mod estimator;
pub mod eval;
pub mod geometry;
pub mod io;
pub mod model;
pub mod overlay;
pub mod preprocess;
pub mod rng;
pub mod sampler;
pub mod synth;
#[cfg(feature = "viz")]
pub mod viz;

pub use error::{Error, Result};
