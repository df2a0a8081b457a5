//! # unipose9d
//!
//! Category-agnostic 9D object pose (rotation, translation, metric box size) from one RGB-D frame
//! (or RGB plus predicted metric depth), camera intrinsics and an instance mask, as described in the
//! UniPose9D paper. No category label, CAD model, mean shape or reference view is needed.
//!
//! Stages (see `docs/ARCHITECTURE.md`):
//! 1. [`preprocess`] — valid points, point sampling, ROI crop (paper §3.2, CONVENTIONS §2);
//! 2. [`model`] — DINOv2 visual branch, multi-radius PointNet, pair encoder, GM NOCS head and box head
//!    (paper §3.2–3.3, supplement "Network Implementation Details");
//! 3. [`sampler`] — the GM-ODE flow-matching sampler that turns the NOCS head into per-pair NOCS
//!    (paper §3.3, CONVENTIONS §7);
//! 4. [`geometry`] — pairwise scale calibration and N-hop RANSAC Kabsch–Umeyama (paper §3.4,
//!    Algorithm 1, CONVENTIONS §8);
//! 5. [`estimator`] — the orchestration of the four stages over every mask of a frame.
//!
//! Tooling (datasets, batch inference, benchmark scoring, synthetic data, golden cases,
//! overlays) lives in `tools`, behind the `tools` feature.
//!
//! Conventions: OpenCV camera frame, metres, radians; poses map object to camera and are named
//! `camera_from_object`.

/// Declares modules that are crate-private in the library built with default features and
/// public with the `tools` feature, where the conformance tooling, the golden tests, the benches
/// and the CLI reach the internals (kernels, preprocessing steps, sampler, generators).
macro_rules! internal_mod {
    ($($(#[$attr:meta])* $name:ident),* $(,)?) => {$(
        #[cfg(feature = "tools")]
        $(#[$attr])*
        pub mod $name;
        #[cfg(not(feature = "tools"))]
        #[allow(dead_code, unused_imports)]
        $(#[$attr])*
        pub(crate) mod $name;
    )*};
}

// The inference core, in the order a frame flows through it.
pub mod error;
pub mod estimator;
pub mod geometry;
pub mod io;
pub mod model;
internal_mod!(preprocess);
internal_mod!(rng);
internal_mod!(sampler);

// Tooling: datasets, batch, eval, synthetic data, conformance, overlays (`tools` feature).
#[cfg(feature = "tools")]
pub mod tools;

pub use error::{Error, Result, TensorError};
pub use estimator::{Estimate, Estimator, EstimatorConfig, ObjectRecord, StageTimings};
pub use geometry::{Pose9D, RansacConfig};
pub use io::{
    DepthMap, DepthView, Frame, FrameView, Intrinsics, Mask, MaskView, RgbImage, RgbView,
};
pub use model::{ModelConfig, Precision};
pub use preprocess::PreprocessConfig;
pub use rng::object_seed;
pub use sampler::SamplerConfig;

/// What a caller needs in one import: `use unipose9d::prelude::*;` (`docs/EMBEDDING.md`).
pub mod prelude {
    pub use crate::{
        DepthView, Error, Estimate, Estimator, EstimatorConfig, Frame, FrameView, Intrinsics, Mask,
        MaskView, Pose9D, Result, RgbView,
    };
}
