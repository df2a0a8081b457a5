//! The network as candle modules (paper §3.2–3.3; CONVENTIONS §3–§6). Weight names: `docs/WEIGHTS.md`.

pub mod config;
#[cfg(feature = "embedded-weights")]
pub mod embedded;
pub mod precision;
// The network itself is crate-private without the `tools` feature (`crate::internal_mod`).
internal_mod!(
    checkpoint,
    dinov2,
    golden_init,
    heads,
    interpolate,
    kernels,
    loader,
    network,
    ops,
    pointnet,
    reslayer,
    visual,
);

pub use config::{ModelConfig, PointNetConfig, VitConfig};
pub use kernels::select::{
    IsaCap, KernelConfig, KernelReport, Kernels, LinearChoice, MatmulPath, OpsChoice,
};
#[cfg(feature = "tools")]
pub use network::{NetworkInputs, NetworkStages, UniPose9DNet};
#[cfg(not(feature = "tools"))]
#[allow(unused_imports)]
pub(crate) use network::{NetworkInputs, NetworkStages, UniPose9DNet};
pub use precision::Precision;
