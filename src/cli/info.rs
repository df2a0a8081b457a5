//! `unipose9d info`: version, build features (embedded weights, viz) and the CPU features the
//! numeric kernels can use.

pub fn run() -> anyhow::Result<()> {
    outln!("unipose9d {}", env!("CARGO_PKG_VERSION"));
    outln!(
        "embedded weights: {}",
        if cfg!(feature = "embedded-weights") {
            "yes (weights/unipose9d.safetensors; --weights or UNIPOSE9D_WEIGHTS override)"
        } else {
            "no (give --weights or UNIPOSE9D_WEIGHTS)"
        }
    );
    outln!("viz: {}", cfg!(feature = "viz"));
    #[cfg(target_arch = "x86_64")]
    {
        outln!("avx2: {}", std::arch::is_x86_feature_detected!("avx2"));
        outln!("fma: {}", std::arch::is_x86_feature_detected!("fma"));
        outln!(
            "avx512f: {}",
            std::arch::is_x86_feature_detected!("avx512f")
        );
    }
    Ok(())
}
