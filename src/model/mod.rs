//! The network as candle modules (paper §3.2–3.3; SPEC §3–§6). Weight names: `docs/WEIGHTS.md`.

pub mod config;

pub use config::{ModelConfig, PointNetConfig, VitConfig};
