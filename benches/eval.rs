//! Cost of the evaluator's inner loops: one exact oriented-box IoU, the official NOCS IoU, and the
//! 20-rotation symmetric IoU of the NOCS protocol.
//!
//! ```text
//! cargo bench --bench eval
//! ```

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use glam::{DMat3, DVec3, EulerRot};
use unipose9d::geometry::Pose9D;
use unipose9d::tools::eval::iou::{IouMode, iou, iou_max_over_y_rotations};

fn boxes() -> (Pose9D, Pose9D) {
    (
        Pose9D::new(
            DMat3::from_euler(EulerRot::ZYX, 0.4, 0.2, -0.3),
            DVec3::new(0.0, 0.0, 1.0),
            DVec3::new(0.10, 0.06, 0.08),
        ),
        Pose9D::new(
            DMat3::from_euler(EulerRot::ZYX, -0.5, 0.7, 0.1),
            DVec3::new(0.02, -0.01, 1.015),
            DVec3::new(0.09, 0.09, 0.05),
        ),
    )
}

fn bench(c: &mut Criterion) {
    let (a, b) = boxes();
    let mut g = c.benchmark_group("iou");
    g.bench_function("exact", |bn| {
        bn.iter(|| iou(black_box(&a), black_box(&b), IouMode::Exact))
    });
    g.bench_function("nocs_official", |bn| {
        bn.iter(|| iou(black_box(&a), black_box(&b), IouMode::NocsOfficial))
    });
    g.bench_function("exact_y_symmetric_20", |bn| {
        bn.iter(|| iou_max_over_y_rotations(black_box(&a), black_box(&b), IouMode::Exact, 20))
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
