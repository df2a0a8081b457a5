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

use unipose9d::tools::eval::PredictionRecord;

type Key = (String, u64, Option<u64>);

fn load(path: &str) -> Result<BTreeMap<Key, PredictionRecord>, Box<dyn std::error::Error>> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{path}: {e}"))?;
    let mut out = BTreeMap::new();
    for (i, line) in text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
    {
        let r: PredictionRecord =
            serde_json::from_str(line).map_err(|e| format!("{path} line {}: {e}", i + 1))?;
        if r.rotation.is_some() && r.translation.is_some() && r.size.is_some() {
            out.insert((r.scene_id.clone(), r.im_id, r.inst_id), r);
        }
    }
    Ok(out)
}

/// Angle (degrees) of `aᵀ b`.
fn angle_deg(a: &[[f64; 3]; 3], b: &[[f64; 3]; 3]) -> f64 {
    let trace: f64 = (0..3)
        .map(|c| (0..3).map(|r| a[r][c] * b[r][c]).sum::<f64>())
        .sum();
    ((trace - 1.0) / 2.0).clamp(-1.0, 1.0).acos().to_degrees()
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
    for (k, ra) in &a {
        let Some(rb) = b.get(k) else { continue };
        let (Some(qa), Some(ta), Some(sa)) = (&ra.rotation, &ra.translation, &ra.size) else {
            continue;
        };
        let (Some(qb), Some(tb), Some(sb)) = (&rb.rotation, &rb.translation, &rb.size) else {
            continue;
        };
        rot.push(angle_deg(qa, qb));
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
