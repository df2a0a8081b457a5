//! Tooling around the inference core: everything that is not needed to turn one frame into
//! poses. Built only with the `tools` feature (the `cli` feature turns it on), so an embedded
//! build compiles the core alone (`docs/ARCHITECTURE.md`).
//!
//! - [`dataset`] — reading BOP and NOCS dataset layouts and detection files;
//! - [`batch`] — resumable, sharded inference over a whole dataset;
//! - [`eval`] — benchmark scoring (NOCS, PACE, Omni6D, cross-domain, accuracy);
//! - [`synth`] — synthetic RGB-D scenes with exact 9D ground truth;
//! - [`conformance`] — golden cases recorded from the PyTorch reference;
//! - [`overlay`] — labelled, anti-aliased box overlays drawn onto the RGB image;
//! - [`font`] — the embedded font of the plots and overlays;
//! - `viz` — rerun recordings (the `viz` feature).
//!
//! The core never imports this module; tooling imports the core.

pub mod batch;
pub mod conformance;
pub mod dataset;
pub mod eval;
pub mod font;
pub mod overlay;
pub mod synth;
#[cfg(feature = "viz")]
pub mod viz;
