//! Library usage: load a model once, estimate the poses of the masked objects of a frame, from
//! several threads at once.
//!
//! ```text
//! cargo run --release --features tools --example estimate -- [WEIGHTS]
//! ```
//! With no `WEIGHTS`, golden random-init weights of the `small` network are used (the poses are
//! then meaningless, but every stage runs). Input: the committed sample frame `samples/synth/`.

use std::path::Path;

use unipose9d::estimator::{Estimator, EstimatorConfig};
use unipose9d::io::{Frame, load_mask};
use unipose9d::model::ModelConfig;
use unipose9d::model::golden_init::golden_network;

fn main() -> unipose9d::Result<()> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("samples/synth");
    let frame = Frame::load(
        root.join("rgb.png"),
        root.join("depth.png"),
        1.0,
        root.join("intrinsics.json"),
        None,
    )?;
    let masks = vec![
        load_mask(root.join("mask_0.png"))?,
        load_mask(root.join("mask_1.png"))?,
    ];
    let config = EstimatorConfig::default();
    let estimator = match std::env::args().nth(1) {
        Some(w) => Estimator::load(w, config)?,
        None => Estimator::from_network(golden_network(&ModelConfig::small(), 5)?, config)?,
    };

    // One call, all objects batched through the network.
    for (k, r) in estimator.estimate(&frame, &masks).iter().enumerate() {
        match r {
            Ok(e) => {
                let p = &e.camera_from_object;
                println!(
                    "object {k}: t = {:.3?} m, size = {:.3?} m, inlier ratio {:.2}{}, \
                     timings {:?}",
                    p.translation.to_array(),
                    p.size.to_array(),
                    e.inlier_ratio,
                    if e.weak { " (weak)" } else { "" },
                    e.timings
                );
            }
            Err(err) => println!("object {k}: {err}"),
        }
    }

    // The estimator is Send + Sync: share it between threads (different seeds per thread).
    std::thread::scope(|s| {
        for seed in 1..3u64 {
            let (est, frame, masks) = (&estimator, &frame, &masks);
            s.spawn(move || {
                let out = est.estimate_with_seed(frame, &masks[..1], seed);
                if let Some(Ok(e)) = out.first() {
                    println!(
                        "thread seed {seed}: t = {:.3?}",
                        e.camera_from_object.translation
                    );
                }
            });
        }
    });
    Ok(())
}
