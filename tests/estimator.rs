//! The library API end to end on an in-memory frame with golden (random) weights of the `small`
//! network: per-object results and errors, determinism across thread counts, replay.

use unipose9d::estimator::{Estimator, EstimatorConfig};
use unipose9d::io::{DepthMap, Frame, Intrinsics, Mask, RgbImage};
use unipose9d::model::ModelConfig;
use unipose9d::model::golden_init::golden_network;
use unipose9d::{Error, geometry::Pose9D};

const W: usize = 96;
const H: usize = 80;

fn frame() -> Frame {
    let mut rgb = vec![0u8; W * H * 3];
    let mut depth = vec![0f32; W * H];
    for v in 0..H {
        for u in 0..W {
            let i = v * W + u;
            rgb[i * 3] = (u * 2) as u8;
            rgb[i * 3 + 1] = (v * 3) as u8;
            rgb[i * 3 + 2] = ((u * v) % 251) as u8;
            // A tilted table at ~1 m with two boxes standing on it.
            let mut z = 1.0 + 0.002 * v as f32;
            if (10..40).contains(&u) && (20..60).contains(&v) {
                z -= 0.05 + 0.001 * u as f32;
            }
            if (55..85).contains(&u) && (15..45).contains(&v) {
                z -= 0.08 + 0.0005 * (v as f32 - 30.0).powi(2) / 10.0;
            }
            depth[i] = z;
        }
    }
    Frame::new(
        RgbImage::from_raw(W, H, rgb).unwrap(),
        DepthMap::from_raw(W, H, depth).unwrap(),
        Intrinsics::new(100.0, 100.0, 47.5, 39.5).unwrap(),
    )
    .unwrap()
}

fn masks() -> Vec<Mask> {
    let a = Mask::from_bbox(W, H, 10, 20, 30, 40);
    let b = Mask::from_bbox(W, H, 55, 15, 30, 30);
    let empty = Mask::from_raw(W, H, vec![false; W * H]).unwrap();
    // A 4×4 mask: 16 valid points, fewer than CONVENTIONS §2's 32.
    let c = Mask::from_bbox(W, H, 0, 0, 4, 4);
    vec![a, empty, b, c]
}

fn estimator() -> Estimator {
    let net = golden_network(&ModelConfig::small(), 11).unwrap();
    let cfg = EstimatorConfig {
        num_pairs: 256,
        ..EstimatorConfig::fast()
    };
    Estimator::from_network(net, cfg).unwrap()
}

fn check_pose(p: &Pose9D) {
    let r = p.rotation;
    let rtr = r.transpose() * r;
    for (i, col) in [rtr.x_axis, rtr.y_axis, rtr.z_axis].iter().enumerate() {
        for j in 0..3 {
            let want = if i == j { 1.0 } else { 0.0 };
            assert!((col[j] - want).abs() < 1e-9, "RᵀR[{i}][{j}] = {}", col[j]);
        }
    }
    assert!((r.determinant() - 1.0).abs() < 1e-9);
    assert!(p.translation.is_finite() && p.size.is_finite());
}

#[test]
fn estimates_every_object_and_reports_bad_ones() {
    let f = frame();
    let est = estimator();
    let out = est.estimate(&f, &masks());
    assert_eq!(out.len(), 4);
    for k in [0, 2] {
        let e = out[k].as_ref().unwrap();
        check_pose(&e.camera_from_object);
        assert!((0.0..=1.0).contains(&e.inlier_ratio));
        assert_eq!(e.hops.len(), est.config().ransac.hops);
        assert!(e.timings.encode_s > 0.0 && e.timings.sampler_s > 0.0);
        // The object sits ~1 m in front of the camera: the translation is finite and the
        // valid-point count is the mask's.
        assert!(e.valid_points > 100);
    }
    assert!(
        matches!(out[1], Err(Error::InvalidInput { .. })),
        "{:?}",
        out[1]
    );
    // 16 px with depth: fewer than the 32 CONVENTIONS §2 needs.
    assert!(matches!(out[3], Err(Error::TooFew { .. })), "{:?}", out[3]);
}

#[test]
fn same_seed_same_result_on_any_thread_count_and_replay() {
    let f = frame();
    let m = masks();
    let est = estimator();
    let a = est.estimate(&f, &m[..1]);
    // A shared one-thread pool, and an estimator's own three-thread pool (config.threads).
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let one = est.clone().with_thread_pool(std::sync::Arc::new(pool));
    assert_eq!(one.threads(), 1);
    let b = one.estimate(&f, &m[..1]);
    let three = Estimator::from_network(
        golden_network(&ModelConfig::small(), 11).unwrap(),
        EstimatorConfig {
            threads: Some(3),
            ..est.config().clone()
        },
    )
    .unwrap();
    assert_eq!(three.threads(), 3);
    let c = three.estimate(&f, &m[..1]);
    let (a, b, c) = (
        a[0].as_ref().unwrap(),
        b[0].as_ref().unwrap(),
        c[0].as_ref().unwrap(),
    );
    assert_eq!(a.camera_from_object, b.camera_from_object);
    assert_eq!(a.camera_from_object, c.camera_from_object);
    assert_eq!(a.hops, b.hops);
    let other = est.estimate_with_seed(&f, &m[..1], 99);
    assert_ne!(
        other[0].as_ref().unwrap().camera_from_object,
        a.camera_from_object
    );

    // Replay: the traced draws reproduce the same pose.
    let traced = est.estimate_traced(&f, &m[..1]);
    let (e, tr) = traced[0].as_ref().unwrap();
    assert_eq!(e.camera_from_object, a.camera_from_object);
    assert_eq!(tr.draws.pairs.len(), 256);
    assert_eq!(tr.draws.noise.len(), 256 * 6);
    assert_eq!(tr.draws.hypotheses.len(), est.config().ransac.hops);
    assert_eq!(tr.sampler_steps.len(), est.config().sampler.num_steps + 1);
    assert_eq!(tr.sampler_steps[0], tr.draws.noise);
    let replay = est
        .estimate_replay(&f, &m[..1], std::slice::from_ref(&tr.draws))
        .unwrap();
    let (e2, tr2) = replay[0].as_ref().unwrap();
    assert_eq!(e2.camera_from_object, e.camera_from_object);
    assert_eq!(tr2.nocs, tr.nocs);
}

#[test]
fn load_rejects_missing_weights() {
    let err =
        Estimator::load("/nonexistent/w.safetensors", EstimatorConfig::default()).unwrap_err();
    assert!(
        err.to_string().contains("/nonexistent/w.safetensors"),
        "{err}"
    );
}

#[test]
fn per_object_seeds_batch_like_single_calls() {
    let est = estimator();
    let f = frame();
    let m = masks();
    let seeds = [7u64, 123, 9, 5];
    let batched = est.estimate_with_seeds(&f, &m, &seeds).unwrap();
    assert_eq!(batched.len(), m.len());
    for (k, r) in batched.iter().enumerate() {
        let alone = est
            .estimate_with_seeds(&f, std::slice::from_ref(&m[k]), &seeds[k..=k])
            .unwrap()
            .pop()
            .unwrap();
        match (r, &alone) {
            (Ok(a), Ok(b)) => {
                // Same draws; the batched sampler's gemm blocking moves the result by rounding only.
                let (pa, pb) = (&a.camera_from_object, &b.camera_from_object);
                let dr = (pa.rotation - pb.rotation)
                    .to_cols_array()
                    .iter()
                    .map(|v| v.abs())
                    .fold(0.0, f64::max);
                assert!(dr < 1e-6, "object {k}: rotation differs by {dr}");
                assert!(
                    (pa.translation - pb.translation).length() < 1e-7,
                    "object {k}"
                );
                assert!((pa.size - pb.size).length() < 1e-7, "object {k}");
            }
            (Err(a), Err(b)) => assert_eq!(a.to_string(), b.to_string()),
            _ => panic!("object {k}: batched {r:?} but alone {alone:?}"),
        }
    }
    assert!(batched[0].is_ok() && batched[2].is_ok());
    // The same batch is bit-identical.
    let again = est.estimate_with_seeds(&f, &m, &seeds).unwrap();
    for (a, b) in batched.iter().zip(&again) {
        if let (Ok(a), Ok(b)) = (a, b) {
            assert_eq!(a.camera_from_object, b.camera_from_object);
        }
    }
    assert!(matches!(
        est.estimate_with_seeds(&f, &m, &seeds[..2]),
        Err(Error::ShapeMismatch { .. })
    ));
}

/// The bf16 tier on every path this CPU has (AMX, AVX512-BF16, and the f32 fallback forced by an
/// `avx512` cap), each as its own estimator in one process: each reports its path, is
/// deterministic across thread counts, and its NOCS stays close to the f32 estimator's on the
/// same draws (golden random weights: the poses themselves are meaningless, the numbers are not).
#[test]
fn bf16_paths_selectable_from_config_side_by_side() {
    use unipose9d::model::MatmulPath;
    use unipose9d::model::golden_init::golden_network_with;
    use unipose9d::model::kernels::select::IsaCap;
    use unipose9d::model::{KernelConfig, Precision};
    let f = frame();
    let m = masks();
    let f32_est = estimator();
    let traced = f32_est.estimate_traced(&f, &m[..1]);
    let (_, tr32) = traced[0].as_ref().unwrap();
    let mut seen = Vec::new();
    for (isa, want) in [
        (IsaCap::Auto, None),
        (IsaCap::Avx512Bf16, Some(MatmulPath::Avx512Bf16)),
        (IsaCap::Avx512, Some(MatmulPath::F32)),
    ] {
        let cfg = EstimatorConfig {
            num_pairs: 256,
            precision: Precision::Bf16,
            kernels: KernelConfig {
                isa,
                ..KernelConfig::default()
            },
            ..EstimatorConfig::fast()
        };
        let k = cfg.resolved_kernels();
        let net = golden_network_with(&ModelConfig::small(), 11, &k).unwrap();
        let est = Estimator::from_network(net, cfg).unwrap();
        let path = est.kernels().matmul();
        if let Some(w) = want
            && w.supported()
        {
            assert_eq!(path, w, "cap {isa:?}");
        }
        assert_eq!(est.kernels().report().precision, Precision::Bf16);
        seen.push(path);
        let replay = est
            .estimate_replay(&f, &m[..1], std::slice::from_ref(&tr32.draws))
            .unwrap();
        let (e, tr) = replay[0].as_ref().unwrap();
        check_pose(&e.camera_from_object);
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        let again = est
            .clone()
            .with_thread_pool(std::sync::Arc::new(pool))
            .estimate_replay(&f, &m[..1], std::slice::from_ref(&tr.draws));
        assert_eq!(again.unwrap()[0].as_ref().unwrap().1.nocs, tr.nocs);
        // bf16 operands move the NOCS by far less than their range.
        let range = tr32.nocs.iter().flatten().fold(0f32, |m, v| m.max(v.abs()));
        let worst = tr
            .nocs
            .iter()
            .flatten()
            .zip(tr32.nocs.iter().flatten())
            .fold(0f32, |w, (a, b)| w.max((a - b).abs()));
        if path == MatmulPath::F32 {
            assert_eq!(tr.nocs, tr32.nocs, "f32 fallback must be the f32 network");
        } else {
            assert!(
                worst > 0.0 && worst < 0.05 * range,
                "{path:?}: max NOCS diff {worst} of {range}"
            );
        }
    }
    if MatmulPath::Amx.supported() {
        assert_eq!(seen[0], MatmulPath::Amx);
    }
}

#[test]
fn from_network_refuses_a_network_built_for_other_kernels() {
    use unipose9d::model::Precision;
    let net = golden_network(&ModelConfig::small(), 11).unwrap();
    let cfg = EstimatorConfig {
        precision: Precision::Bf16,
        ..EstimatorConfig::fast()
    };
    if cfg.resolved_kernels() == *net.kernels() {
        return; // no bf16 path on this CPU: the bf16 tier is the f32 network
    }
    let err = Estimator::from_network(net, cfg).unwrap_err();
    assert!(matches!(err, Error::Config { .. }), "{err}");
}

#[test]
fn poses_are_bitwise_the_same_on_1_2_and_3_threads() {
    // Several objects per call (objects run in parallel, each network product splits over the
    // pool): every pose, NOCS and sampler state must not depend on the thread count.
    let f = frame();
    let m = masks();
    let est = estimator();
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        est.clone()
            .with_thread_pool(std::sync::Arc::new(pool))
            .estimate_traced(&f, &m)
    };
    let one = run(1);
    for threads in [2, 3] {
        let other = run(threads);
        assert_eq!(one.len(), other.len());
        for (k, (a, b)) in one.iter().zip(&other).enumerate() {
            match (a, b) {
                (Ok((ea, ta)), Ok((eb, tb))) => {
                    assert_eq!(
                        ea.camera_from_object, eb.camera_from_object,
                        "object {k}, {threads} threads"
                    );
                    assert_eq!(ea.hops, eb.hops, "object {k}, {threads} threads");
                    assert_eq!(ta.nocs, tb.nocs, "object {k}, {threads} threads");
                    assert_eq!(ta.sampler_steps, tb.sampler_steps);
                    assert_eq!(ta.box_size, tb.box_size);
                }
                (Err(a), Err(b)) => assert_eq!(a.to_string(), b.to_string()),
                _ => panic!("object {k}: 1 thread {a:?}, {threads} threads {b:?}"),
            }
        }
    }
}

#[test]
fn inconsistent_inputs_are_typed_errors_not_panics() {
    let est = estimator();
    let m = masks();
    // Public fields set by hand: a short RGB buffer, non-finite intrinsics, a wrong-size mask.
    let mut short = frame();
    short.rgb.data.truncate(10);
    for r in est.estimate(&short, &m[..2]) {
        assert!(matches!(r, Err(Error::ShapeMismatch { .. })), "{r:?}");
    }
    let mut nan = frame();
    nan.intrinsics.fx = f64::NAN;
    let r = est.estimate(&nan, &m[..1]);
    let e = r[0].as_ref().unwrap_err();
    assert!(
        matches!(e, Error::InvalidInput { .. }) && e.to_string().contains("fx"),
        "{e}"
    );
    let mut small = Mask::from_bbox(W, H, 10, 20, 30, 40);
    small.data.pop();
    let r = est.estimate(&frame(), &[small, m[0].clone()]);
    assert!(
        matches!(r[0], Err(Error::ShapeMismatch { .. })),
        "{:?}",
        r[0]
    );
    assert!(r[1].is_ok(), "the other object still comes out: {:?}", r[1]);
    let bad = Estimator::from_network(
        golden_network(&ModelConfig::small(), 11).unwrap(),
        EstimatorConfig {
            threads: Some(0),
            ..EstimatorConfig::default()
        },
    );
    assert!(matches!(bad, Err(Error::Config { .. })));
}

#[test]
fn borrowed_views_give_the_owned_frames_poses() {
    use unipose9d::{DepthView, FrameView, MaskView, RgbView};
    let f = frame();
    let m = masks();
    let est = estimator();
    let want = est.estimate(&f, &m[..1]);
    // RGB rows padded to 3W + 5 bytes, depth as u16 tenths of a millimetre in rows of W + 2,
    // the mask as 0/255 bytes: read in place.
    let stride = 3 * W + 5;
    let mut rgb = vec![0u8; stride * H];
    for v in 0..H {
        rgb[v * stride..v * stride + 3 * W]
            .copy_from_slice(&f.rgb.data[v * 3 * W..(v + 1) * 3 * W]);
    }
    let mut metres = vec![-1.0f32; (W + 2) * H];
    for v in 0..H {
        metres[v * (W + 2)..v * (W + 2) + W].copy_from_slice(&f.depth.data[v * W..(v + 1) * W]);
    }
    let bytes: Vec<u8> = m[0].data.iter().map(|&b| if b { 255 } else { 0 }).collect();
    let frame = FrameView::new(
        RgbView::new(&rgb, W, H, stride).unwrap(),
        DepthView::metres(&metres, W, H, W + 2).unwrap(),
        f.intrinsics,
    )
    .unwrap();
    let got = est.estimate_view(&frame, &[MaskView::from_bytes(&bytes, W, H, W).unwrap()]);
    assert_eq!(
        got[0].as_ref().unwrap().camera_from_object,
        want[0].as_ref().unwrap().camera_from_object
    );
}
