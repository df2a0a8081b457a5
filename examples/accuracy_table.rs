//! Prints the geometry accuracy table: per outlier setting (0/30/60/80% outlier pairs, 2% point
//! noise, T pairs, paper RANSAC config), median and p99 rotation / translation errors and the
//! failure count (rotation ≥ 2° or translation ≥ 2% of the size) over seeded trials.
//! The same trials (seeds `1_000_000·setting + i`) are asserted in `tests/geometry_props.rs`.
//!
//! ```sh
//! cargo run --release --example accuracy_table -- [trials=1000] [pairs=2048] [min_aspect=0.2]
//! ```

use unipose9d::geometry::RansacConfig;
use unipose9d::geometry::synthetic::{SyntheticSpec, accuracy_summary};

fn main() {
    let mut args = std::env::args().skip(1);
    let trials: usize = args.next().and_then(|a| a.parse().ok()).unwrap_or(1000);
    let pairs: usize = args.next().and_then(|a| a.parse().ok()).unwrap_or(2048);
    let min_aspect: f64 = args.next().and_then(|a| a.parse().ok()).unwrap_or(0.2);
    println!(
        "trials {trials}, pairs {pairs}, noise 2% of the longest side, min aspect {min_aspect}, paper config"
    );
    println!(
        "| outliers | rot median (°) | rot p99 (°) | trans median (% size) | trans p99 (% size) | failures | weak |"
    );
    println!("| --- | --- | --- | --- | --- | --- | --- |");
    for (k, ratio) in [0.0, 0.3, 0.6, 0.8].into_iter().enumerate() {
        let spec = SyntheticSpec {
            pairs,
            outlier_ratio: ratio,
            min_aspect,
            ..SyntheticSpec::default()
        };
        let s = accuracy_summary(
            1_000_000 * k as u64,
            trials,
            &spec,
            &RansacConfig::default(),
        );
        println!(
            "| {:.0}% | {:.3} | {:.3} | {:.3} | {:.3} | {}/{} | {} |",
            ratio * 100.0,
            s.rot_median_deg,
            s.rot_p99_deg,
            s.trans_median_frac * 100.0,
            s.trans_p99_frac * 100.0,
            s.failures,
            s.trials,
            s.weak
        );
    }
}
