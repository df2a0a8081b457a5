//! The shipped default model compiled into the library (`weights/unipose9d.safetensors`, 4 MB;
//! model card `weights/README.md`), behind the default-on cargo feature `embedded-weights`, so
//! the `unipose9d` binary runs from any folder without `--weights`.
//!
//! The bytes live in the binary's read-only data; [`load`] reads the tensors straight out of them
//! ([`super::loader::load_network_from_static`]), so the process holds the compiled-in file and the
//! network's own copy, nothing more.

use std::path::Path;

use super::{Kernels, ModelConfig, UniPose9DNet};
use crate::Result;

/// The safetensors bytes of `weights/unipose9d.safetensors`.
pub static DEFAULT_WEIGHTS: &[u8] = include_bytes!("../../weights/unipose9d.safetensors");

/// How the compiled-in weights are named in outputs and errors.
pub const NAME: &str = "<embedded weights/unipose9d.safetensors>";

/// Loads the network from the compiled-in weights (config from their metadata), every layer on
/// `kernels`.
pub fn load(kernels: &Kernels) -> Result<(UniPose9DNet, ModelConfig)> {
    super::loader::load_network_from_static(DEFAULT_WEIGHTS, Path::new(NAME), None, kernels)
}
