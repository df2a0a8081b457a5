//! `unipose9d info`: version, build features (embedded weights, viz), the CPU features the
//! numeric kernels can use, and what each precision runs on here (`docs/CLI.md`).

use unipose9d::model::{KernelConfig, Kernels, Precision};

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
        println!(
            "avx512-bf16: {}",
            unipose9d::model::kernels::select::avx512_bf16_supported()
        );
        println!(
            "amx-bf16 (usable): {}",
            unipose9d::model::kernels::select::amx_supported()
        );
    }
    for (p, cfg, label) in [
        (Precision::F32, KernelConfig::default(), ""),
        (Precision::Bf16, KernelConfig::default(), ""),
        (
            Precision::Bf16,
            KernelConfig::bf16_emulated(),
            " --bf16 emulated",
        ),
    ] {
        let k = Kernels::new(&cfg, p).report();
        println!(
            "precision {p}{label}: matrix products on {}, f32 kernels on {}",
            k.matmul.name(),
            k.isa
        );
    }
    Ok(())
}
