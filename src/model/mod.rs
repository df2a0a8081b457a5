//! The network as candle modules (paper §3.2–3.3; SPEC §3–§6). Weight names: `docs/WEIGHTS.md`.

pub mod checkpoint;
pub mod config;
pub mod dinov2;
pub mod golden_init;
pub mod heads;
pub mod interpolate;
pub mod kernels;
pub mod loader;
pub mod network;
pub mod ops;
pub mod pointnet;
pub mod precision;
pub mod reslayer;
pub mod visual;

pub use config::{ModelConfig, PointNetConfig, VitConfig};
pub use kernels::select::{KernelConfig, Kernels, MatmulPath};
pub use network::{NetworkInputs, NetworkStages, UniPose9DNet};
pub use precision::Precision;
