//! Batch throughput against the estimator alone (issue 6 "Must show"), same run, same objects:
//! a synthetic BOP dataset (`unipose9d synth` small preset, 4 scenes × 2 views, seed 77, written
//! to a temporary folder) estimated with the shipped default weights
//! (`weights/unipose9d.safetensors`), 2 threads (`RAYON_NUM_THREADS=2`).
//!
//! - `estimator_alone`: per frame, load the frame and its masks and call
//!   `Estimator::estimate_with_seeds` (what the batch runner calls), frames one after another;
//! - `batch_run`: `batch::run` over the same plan into a fresh results file — frames in parallel,
//!   every record serialised, flushed and fsynced.
//!
//! Run: `RAYON_NUM_THREADS=2 cargo bench --bench batch`.

use std::path::Path;

use criterion::{Criterion, criterion_group, criterion_main};
use unipose9d::estimator::{Estimator, EstimatorConfig};
use unipose9d::tools::batch::{self, BatchOptions, ResultsFile, Shard};
use unipose9d::tools::dataset::{Dataset, DatasetOptions, Format};
use unipose9d::tools::synth::{SynthConfig, generate};

fn bench(c: &mut Criterion) {
    let dir = tempfile::tempdir().expect("temp dir"); // ok: bench setup
    let data = dir.path().join("data");
    let mut cfg = SynthConfig::preset("small").expect("preset"); // ok: bench setup
    cfg.views_per_scene = 2;
    generate(&data, 4, 77, &cfg).expect("synthetic data"); // ok: bench setup
    let weights = Path::new(env!("CARGO_MANIFEST_DIR")).join("weights/unipose9d.safetensors");
    let est = Estimator::load(&weights, EstimatorConfig::paper()).expect("weights"); // ok: bench setup
    let ds = Dataset::open(&data, Format::Bop, &DatasetOptions::default()).expect("dataset"); // ok: bench setup
    let opts = BatchOptions {
        dataset_name: "bench".into(),
        seed: 0,
        shard: Shard::default(),
        detections: None,
        ..BatchOptions::default()
    };
    let plan = batch::plan(&ds, &opts).expect("plan"); // ok: bench setup
    let objects = plan.num_objects();
    eprintln!("{} frames, {objects} objects", plan.jobs.len());

    let mut g = c.benchmark_group("batch_vs_estimator");
    g.sample_size(10);
    g.throughput(criterion::Throughput::Elements(objects as u64));
    g.bench_function("estimator_alone", |b| {
        b.iter(|| {
            let mut n = 0;
            for job in &plan.jobs {
                let frame = job.frame.load().expect("frame"); // ok: bench
                let masks: Vec<_> = (0..job.objects.len())
                    .map(|i| job.frame.load_mask(i, frame.width(), frame.height()))
                    .collect::<Result<_, _>>()
                    .expect("masks"); // ok: bench
                let seeds: Vec<u64> = job
                    .objects
                    .iter()
                    .map(|o| batch::object_seed(0, &job.key(o)))
                    .collect();
                n += est
                    .estimate_with_seeds(&frame, &masks, &seeds)
                    .expect("estimate") // ok: bench
                    .len();
            }
            n
        })
    });
    let mut k = 0usize;
    g.bench_function("batch_run", |b| {
        b.iter(|| {
            k += 1;
            let out = ResultsFile::open(dir.path().join(format!("r{k}.jsonl"))).expect("results"); // ok: bench
            batch::run(&est, &plan, &out, &|_| {}).expect("batch") // ok: bench
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
