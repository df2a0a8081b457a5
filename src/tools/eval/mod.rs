//! Benchmark scoring (paper §4 "Metrics and baselines", supplement "Dataset Details").
//!
//! - [`iou`]: exact oriented-box IoU and the official NOCS variant;
//! - [`rotation`]: rotation/translation errors with symmetries (NOCS y axis, BOP discrete and
//!   continuous symmetries, Omni6DPose tags);
//! - [`ap`]: NOCS-style AP, threshold sweeps, Omni6DPose AUC/VUS, cross-domain statistics.
//!
//! Conventions (CONVENTIONS §1): boxes are `camera_from_object` rotation, centre (m) and full extents (m)
//! of the object's tight box. `docs/EVAL.md` documents every protocol.

pub mod ap;
pub mod iou;
pub mod rotation;

pub use crate::geometry::Symmetry;
pub use iou::IouMode;
pub mod dataset_gt;
pub mod record;

pub use record::{GtRecord, PredictionRecord};
pub mod plot;
pub mod protocols;
pub mod truth;
