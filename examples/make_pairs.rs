//! Writes the shipped sample `samples/pairs.json` and its ground truth `samples/pairs_truth.json`
//! from a known synthetic pose (`unipose9d::geometry::synthetic`): 512 pairs from 1024 box-surface
//! points, 2% point noise, 30% outlier pairs, seed 7.
//!
//! ```sh
//! cargo run --features tools --example make_pairs -- samples          # the shipped sample
//! cargo run --features tools --example make_pairs -- DIR 2048         # the benchmark's data (benches/ransac.rs)
//! ```

use std::path::PathBuf;

use unipose9d::geometry::synthetic::{SyntheticSpec, generate};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let dir = PathBuf::from(std::env::args().nth(1).unwrap_or_else(|| "samples".into()));
    let pairs: usize = std::env::args()
        .nth(2)
        .and_then(|a| a.parse().ok())
        .unwrap_or(512);
    let seed = 7;
    let spec = SyntheticSpec {
        pairs,
        ..SyntheticSpec::default()
    };
    let mut rng = unipose9d::rng::seeded(seed);
    let s = generate(&mut rng, &spec);
    let comment = format!(
        "synthetic sample from `cargo run --features tools --example make_pairs -- DIR {}` (seed {seed}): {} pairs, \
         {:.0}% outlier pairs, point noise {:.0}% of the longest side; truth in pairs_truth.json",
        spec.pairs,
        spec.pairs,
        spec.outlier_ratio * 100.0,
        spec.noise * 100.0
    );
    let pairs = serde_json::json!({
        "_comment": comment,
        "points_1": s.points_1,
        "points_2": s.points_2,
        "nocs_1": s.nocs_1,
        "nocs_2": s.nocs_2,
        "sizes": s.sizes,
    });
    let truth = serde_json::json!({
        "seed": seed,
        "pairs": spec.pairs,
        "outlier_ratio": spec.outlier_ratio,
        "noise_fraction_of_longest_side": spec.noise,
        "camera_from_object": s.truth,
        "quaternion_wxyz": s.truth.quaternion_wxyz(),
        "outlier_pairs": s.outlier.iter().filter(|o| **o).count(),
    });
    std::fs::create_dir_all(&dir)?;
    std::fs::write(
        dir.join("pairs.json"),
        serde_json::to_string(&pairs)? + "\n",
    )?;
    std::fs::write(
        dir.join("pairs_truth.json"),
        serde_json::to_string_pretty(&truth)? + "\n",
    )?;
    println!("wrote {}/pairs.json and pairs_truth.json", dir.display());
    Ok(())
}
