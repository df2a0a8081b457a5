//! Per-object differences between two results files of the same dataset (`batch` outputs, e.g.
//! the f32 and the bf16 tier, or two seeds): for every object estimated in both (matched by
//! scene, image and instance), the angle between the two rotations (plain, not
//! symmetry-aware: it measures how far the estimates moved, not their error), the distance
//! between the translations and between the sizes; printed as median, 90th percentile and
//! maximum. Used for the bf16 accuracy comparison in `docs/ARCHITECTURE.md` ("Precision tiers").
//!
//! ```sh
//! cargo run --release --features tools --example compare_results -- A.jsonl B.jsonl
//! ```

use std::collections::BTreeMap;

use unipose9d::geometry::mat3_from_rows;
use unipose9d::geometry::symmetry::rotation_error_deg;
use unipose9d::tools::eval::PredictionRecord;

type Key = (String, u64, Option<u64>);
/// An estimated object's rotation (rows), translation and size.
type Estimated = ([[f64; 3]; 3], [f64; 3], [f64; 3]);

/// The objects of a results file that have a pose and a size, by (scene, image, instance).
fn load(path: &str) -> Result<BTreeMap<Key, Estimated>, Box<dyn std::error::Error>> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{path}: {e}"))?;
    let mut out = BTreeMap::new();
    for (i, line) in text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
    {
        let r: PredictionRecord =
            serde_json::from_str(line).map_err(|e| format!("{path} line {}: {e}", i + 1))?;
        if let (Some(q), Some(t), Some(sz)) = (r.rotation, r.translation, r.size) {
            out.insert((r.scene_id, r.im_id, r.inst_id), (q, t, sz));
        }
    }
    Ok(out)
}

fn dist_mm(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    1e3 * (0..3).map(|i| (a[i] - b[i]).powi(2)).sum::<f64>().sqrt()
}

/// Median, 90th percentile (nearest rank) and maximum.
fn summary(mut v: Vec<f64>) -> String {
    v.sort_by(f64::total_cmp);
    let at = |q: f64| v[((q * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1];
    let median = if v.len() % 2 == 1 {
        v[v.len() / 2]
    } else {
        (v[v.len() / 2 - 1] + v[v.len() / 2]) / 2.0
    };
    format!("median {median:.3}, p90 {:.3}, max {:.3}", at(0.9), at(1.0))
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [a, b] = args.as_slice() else {
        return Err("usage: compare_results A.jsonl B.jsonl".into());
    };
    let (a, b) = (load(a)?, load(b)?);
    let mut rot = Vec::new();
    let mut tr = Vec::new();
    let mut size = Vec::new();
    for (k, (qa, ta, sa)) in &a {
        let Some((qb, tb, sb)) = b.get(k) else {
            continue;
        };
        rot.push(rotation_error_deg(
            &mat3_from_rows(*qa),
            &mat3_from_rows(*qb),
        ));
        tr.push(dist_mm(ta, tb));
        size.push(dist_mm(sa, sb));
    }
    if rot.is_empty() {
        return Err("no object is estimated in both files".into());
    }
    println!(
        "objects estimated in both: {} (of {} and {})",
        rot.len(),
        a.len(),
        b.len()
    );
    println!("rotation difference (deg): {}", summary(rot));
    println!("translation difference (mm): {}", summary(tr));
    println!("size difference (mm): {}", summary(size));
    Ok(())
}
