//! Batch inference over a dataset (`docs/BATCH.md`).
//!
//! [`plan`] lists the frames and objects of one shard of a [`Dataset`] (masks from the dataset, or
//! from a detections file); [`run`] estimates every object not yet in the results file and appends
//! one [`PredictionRecord`] JSON line per object (`docs/EVAL.md` schema).
//!
//! - **Durability**: each line is written with one `write_all`, flushed and `sync_data`-ed before
//!   the next line, so a crash or `kill -9` loses at most the frames in flight.
//! - **Resume**: [`ResultsFile::open`] reads the existing lines; an unterminated last line (a write
//!   cut short) is truncated away; objects whose [`PredictionRecord::key`] is present are skipped.
//! - **Errors**: a frame that cannot be loaded (broken metadata entry, missing image, …) gives one
//!   failed record per object with the error (which names the file); the other frames go on.
//!   Scenes that could not be read at all are returned in [`Plan::problems`].
//! - **Sharding**: frame `(scene_id, im_id)` belongs to shard `shard_hash(scene_id, im_id) % N`
//!   ([`Shard`]); the split depends on nothing else, so shards never overlap.
//! - **Determinism**: object `(scene, im, inst)` draws from the seed [`object_seed`]`(seed, key)`
//!   (CONVENTIONS §9: stream 0 of that seed), so its result does not depend on the order, the thread
//!   count, the shard or on what was already done. All objects of a frame go through the
//!   estimator in one call ([`Estimator::estimate_with_seeds`]), so the sampler batches their
//!   pairs; a resumed frame is estimated whole again and only its missing objects are written,
//!   so the batch composition — which moves results at the 1e-9 level through the gemm blocking —
//!   is always the same. Frames run in parallel
//!   (rayon); line order in the file is therefore arbitrary — [`merge`] sorts by key.

use std::collections::{BTreeMap, BTreeSet};
use std::fs::{File, OpenOptions};
use std::io::{Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::Instant;

use rayon::prelude::*;

use crate::estimator::{Estimate, Estimator};
use crate::geometry::hypotheses::merge_equivalent;
use crate::geometry::{HypothesisConfig, PoseHypothesis, Symmetry};
use crate::tools::dataset::detections::{self, Detection};
use crate::tools::dataset::{Dataset, FrameRecord, MaskSource};
use crate::tools::eval::record::{HypothesisRecord, PredictionRecord, canonical_scene_id};
use crate::{Error, Result};

/// Key of one object in a results file: (canonical scene id, image id, instance id).
pub type RecordKey = (String, u64, Option<u64>);

use crate::rng::mix;

/// The shard hash of a frame: `mix(mix(scene_id) ^ im_id)` with SplitMix64's finaliser `mix`.
pub fn shard_hash(scene_id: u64, im_id: u64) -> u64 {
    mix(mix(scene_id) ^ im_id)
}

/// The seed of one object ([`crate::rng::object_seed`], the one seed rule) from its key.
pub fn object_seed(seed: u64, key: &RecordKey) -> u64 {
    crate::rng::object_seed(seed, &key.0, key.1, key.2)
}

/// Shard `index` of `count` (0-based).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

impl Default for Shard {
    fn default() -> Self {
        Shard { index: 0, count: 1 }
    }
}

/// Environment variable giving the shard count with `JOB_COMPLETION_INDEX` (Kubernetes).
pub const SHARD_COUNT_ENV: &str = "UNIPOSE9D_SHARD_COUNT";

impl Shard {
    /// A checked shard.
    pub fn new(index: usize, count: usize) -> Result<Self> {
        if count == 0 || index >= count {
            return Err(Error::invalid(
                "shard",
                format!("{index}/{count} (need 0 ≤ K < N)"),
            ));
        }
        Ok(Shard { index, count })
    }

    /// Parses `K/N` (0-based `K`).
    pub fn parse(s: &str) -> Result<Self> {
        let bad = || Error::invalid("shard", format!("{s:?} (expected K/N, e.g. 0/4)"));
        let (k, n) = s.split_once('/').ok_or_else(bad)?;
        let k = k.trim().parse().map_err(|_| bad())?;
        let n = n.trim().parse().map_err(|_| bad())?;
        Shard::new(k, n)
    }

    /// The shard from the environment, looked up through `var`:
    /// 1. `SLURM_ARRAY_TASK_ID` − `SLURM_ARRAY_TASK_MIN` (0 if unset) of `SLURM_ARRAY_TASK_COUNT`;
    /// 2. `JOB_COMPLETION_INDEX` of [`SHARD_COUNT_ENV`] (or of `count` when given);
    /// 3. otherwise `None`.
    pub fn from_env_with(
        var: impl Fn(&str) -> Option<String>,
        count: Option<usize>,
    ) -> Result<Option<Self>> {
        let num = |name: &str| -> Result<Option<usize>> {
            match var(name) {
                None => Ok(None),
                Some(v) if v.trim().is_empty() => Ok(None),
                Some(v) => v.trim().parse().map(Some).map_err(|_| {
                    Error::invalid(format!("environment variable {name}"), format!("{v:?}"))
                }),
            }
        };
        if let Some(id) = num("SLURM_ARRAY_TASK_ID")? {
            let min = num("SLURM_ARRAY_TASK_MIN")?.unwrap_or(0);
            let n = count.or(num("SLURM_ARRAY_TASK_COUNT")?).ok_or_else(|| {
                Error::invalid(
                    "shard",
                    "SLURM_ARRAY_TASK_ID is set but SLURM_ARRAY_TASK_COUNT is not",
                )
            })?;
            let k = id.checked_sub(min).ok_or_else(|| {
                Error::invalid(
                    "shard",
                    format!("SLURM_ARRAY_TASK_ID {id} < SLURM_ARRAY_TASK_MIN {min}"),
                )
            })?;
            return Shard::new(k, n).map(Some);
        }
        if let Some(k) = num("JOB_COMPLETION_INDEX")? {
            let n = count.or(num(SHARD_COUNT_ENV)?).ok_or_else(|| {
                Error::invalid(
                    "shard",
                    format!("JOB_COMPLETION_INDEX is set but {SHARD_COUNT_ENV} is not"),
                )
            })?;
            return Shard::new(k, n).map(Some);
        }
        Ok(None)
    }

    /// [`Shard::from_env_with`] over the process environment.
    pub fn from_env(count: Option<usize>) -> Result<Option<Self>> {
        Self::from_env_with(|k| std::env::var(k).ok(), count)
    }

    /// Whether frame `(scene_id, im_id)` belongs to this shard.
    pub fn contains(&self, scene_id: u64, im_id: u64) -> bool {
        shard_hash(scene_id, im_id) % self.count as u64 == self.index as u64
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

/// One object to estimate.
#[derive(Debug, Clone, PartialEq)]
pub struct ObjectJob {
    /// Instance id (BOP ground-truth index, NOCS instance id, or the detection's position in its
    /// frame).
    pub inst_id: u64,
    pub obj_id: Option<u64>,
    pub class_name: Option<String>,
    /// Detector score, if the mask comes from a detections file.
    pub det_score: Option<f64>,
    pub mask: MaskSource,
    /// The object model's symmetry from the dataset's model info, when it has one: pose
    /// hypotheses equivalent under it are merged ([`crate::geometry::hypotheses::merge_equivalent`]).
    pub symmetry: Option<Symmetry>,
}

/// One frame to process.
#[derive(Debug, Clone)]
pub struct FrameJob {
    pub frame: FrameRecord,
    pub objects: Vec<ObjectJob>,
}

impl FrameJob {
    fn scene_key(&self) -> String {
        canonical_scene_id(&self.frame.scene_id.to_string())
    }
    /// Key of object `o`.
    pub fn key(&self, o: &ObjectJob) -> RecordKey {
        (self.scene_key(), self.frame.im_id, Some(o.inst_id))
    }
    /// Keys of all its objects, in object order.
    pub fn keys(&self) -> Vec<RecordKey> {
        self.objects.iter().map(|o| self.key(o)).collect()
    }
    /// Key of the frame-level record (a frame with a problem and no objects).
    pub fn frame_key(&self) -> RecordKey {
        (self.scene_key(), self.frame.im_id, None)
    }
}

/// What to run.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct BatchOptions {
    /// `dataset` field of the records.
    pub dataset_name: String,
    /// Base seed of [`object_seed`].
    pub seed: u64,
    pub shard: Shard,
    /// Masks from this detections file instead of the dataset's ground truth.
    pub detections: Option<PathBuf>,
    /// Accept implausible intrinsics and object depths ([`crate::io::Frame::check_plausible`],
    /// [`crate::io::Frame::check_depth_plausible`]); without it such objects get error records.
    pub force: bool,
    /// Leave `timings_ms` out of the records, so that two runs write byte-identical lines.
    pub no_timings: bool,
}

/// The frames and objects of one shard.
#[derive(Debug, Clone)]
pub struct Plan {
    pub jobs: Vec<FrameJob>,
    /// Unreadable scenes, broken models info, … (each names the file).
    pub problems: Vec<String>,
    pub dataset_name: String,
    pub seed: u64,
    pub force: bool,
    pub no_timings: bool,
}

impl Plan {
    /// Objects (and frame-level records) in the plan.
    pub fn num_objects(&self) -> usize {
        self.jobs.iter().map(|j| j.objects.len().max(1)).sum()
    }
    /// Objects whose key is not in `done`.
    pub fn num_pending(&self, done: &BTreeSet<RecordKey>) -> usize {
        self.jobs
            .iter()
            .map(|j| pending(j, done).len() + usize::from(frame_pending(j, done)))
            .sum()
    }
}

/// A frame with nothing to estimate but a problem gets one frame-level record.
fn frame_pending(j: &FrameJob, done: &BTreeSet<RecordKey>) -> bool {
    j.objects.is_empty() && !done.contains(&j.frame_key())
}

fn pending<'a>(j: &'a FrameJob, done: &BTreeSet<RecordKey>) -> Vec<&'a ObjectJob> {
    j.objects
        .iter()
        .filter(|o| !done.contains(&j.key(o)))
        .collect()
}

/// The symmetry of model `obj_id` in the dataset's model info, if it has any.
fn model_symmetry(ds: &Dataset, obj_id: u64) -> Option<Symmetry> {
    let sym = &ds.models.get(&obj_id)?.symmetry;
    (!sym.is_none()).then(|| sym.clone())
}

/// Frame `f` of `ds` with its ground-truth objects (masks from the dataset), each with the
/// instance id of its record key ([`crate::tools::eval::dataset_gt::instance_id`]). `estimate
/// --frame` runs the same objects with the same keys (so the same seeds) as a batch run.
pub fn frame_job(ds: &Dataset, f: &FrameRecord) -> FrameJob {
    let objects = f
        .objects
        .iter()
        .map(|o| ObjectJob {
            inst_id: crate::tools::eval::dataset_gt::instance_id(o),
            obj_id: Some(o.obj_id),
            class_name: o.category.clone(),
            det_score: None,
            mask: o.mask.clone(),
            symmetry: model_symmetry(ds, o.obj_id),
        })
        .collect();
    FrameJob {
        frame: f.clone(),
        objects,
    }
}

/// Lists the frames and objects of `opts.shard`. Frames without objects are dropped, except those
/// with a metadata problem (they get a frame-level failed record).
pub fn plan(ds: &Dataset, opts: &BatchOptions) -> Result<Plan> {
    let mut problems: Vec<String> = ds.problems.iter().map(|e| e.to_string()).collect();
    let dets = match &opts.detections {
        Some(p) => Some(detections::by_frame(detections::load_detections(p)?)),
        None => None,
    };
    let mut jobs = Vec::new();
    for f in &ds.frames {
        if !opts.shard.contains(f.scene_id, f.im_id) {
            continue;
        }
        let job = match &dets {
            Some(d) => FrameJob {
                frame: f.clone(),
                objects: d
                    .get(&(f.scene_id, f.im_id))
                    .map(Vec::as_slice)
                    .unwrap_or_default()
                    .iter()
                    .enumerate()
                    .map(|(k, det): (usize, &Detection)| ObjectJob {
                        inst_id: k as u64,
                        obj_id: det.obj_id,
                        class_name: None,
                        det_score: det.score,
                        mask: det.mask.clone(),
                        symmetry: det.obj_id.and_then(|id| model_symmetry(ds, id)),
                    })
                    .collect(),
            },
            None => frame_job(ds, f),
        };
        if job.objects.is_empty() && f.problem.is_none() {
            continue;
        }
        jobs.push(job);
    }
    if let Some(d) = &dets {
        let known: BTreeSet<(u64, u64)> = ds.frames.iter().map(|f| (f.scene_id, f.im_id)).collect();
        let unknown = d.keys().filter(|k| !known.contains(k)).count();
        if unknown > 0 {
            problems.push(format!(
                "{}: {unknown} frame(s) with detections are not in the dataset",
                opts.detections
                    .as_deref()
                    .unwrap_or(Path::new(""))
                    .display()
            ));
        }
    }
    Ok(Plan {
        jobs,
        problems,
        dataset_name: opts.dataset_name.clone(),
        seed: opts.seed,
        force: opts.force,
        no_timings: opts.no_timings,
    })
}

/// An append-only results file, opened for resuming.
#[derive(Debug)]
pub struct ResultsFile {
    path: PathBuf,
    file: Mutex<File>,
    /// Records already in the file when it was opened.
    pub existing: Vec<PredictionRecord>,
}

/// Splits `bytes` into complete lines; returns them and the length of the complete part.
fn complete_lines(bytes: &[u8]) -> (Vec<&[u8]>, usize) {
    let end = bytes.iter().rposition(|&b| b == b'\n').map_or(0, |p| p + 1);
    let lines = bytes[..end]
        .split(|&b| b == b'\n')
        .filter(|l| !l.iter().all(u8::is_ascii_whitespace))
        .collect();
    (lines, end)
}

fn parse_lines(path: &Path, lines: &[&[u8]]) -> Result<Vec<PredictionRecord>> {
    lines
        .iter()
        .enumerate()
        .map(|(k, l)| {
            serde_json::from_slice(l)
                .map_err(|e| Error::bad_file(path, format!("line {}: {e}", k + 1)))
        })
        .collect()
}

impl ResultsFile {
    /// Opens (or creates) `path`; reads its complete lines and truncates an unterminated last line.
    /// A complete line that is not a record is an error naming the file and line.
    pub fn open(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref().to_path_buf();
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        }
        let mut file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .map_err(|e| Error::io(&path, e))?;
        let mut bytes = Vec::new();
        file.read_to_end(&mut bytes)
            .map_err(|e| Error::io(&path, e))?;
        let (lines, end) = complete_lines(&bytes);
        let existing = parse_lines(&path, &lines)?;
        if end < bytes.len() {
            file.set_len(end as u64).map_err(|e| Error::io(&path, e))?;
            file.sync_data().map_err(|e| Error::io(&path, e))?;
        }
        file.seek(SeekFrom::Start(end as u64))
            .map_err(|e| Error::io(&path, e))?;
        Ok(ResultsFile {
            path,
            file: Mutex::new(file),
            existing,
        })
    }

    /// Keys of the records already present.
    pub fn done(&self) -> BTreeSet<RecordKey> {
        self.existing.iter().map(PredictionRecord::key).collect()
    }

    /// The file's path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Appends one record as a line, flushed and synced to disk.
    pub fn append(&self, rec: &PredictionRecord) -> Result<()> {
        let mut line =
            serde_json::to_string(rec).map_err(|e| Error::bad_file(&self.path, e.to_string()))?;
        line.push('\n');
        let mut f = self
            .file
            .lock()
            .map_err(|_| Error::bad_file(&self.path, "results writer poisoned"))?;
        f.write_all(line.as_bytes())
            .and_then(|()| f.flush())
            .and_then(|()| f.sync_data())
            .map_err(|e| Error::io(&self.path, e))
    }
}

/// What a [`run`] did.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct BatchSummary {
    /// Records written by this run.
    pub written: usize,
    /// Of which error records.
    pub failed: usize,
    /// Objects skipped because the file already had them.
    pub skipped: usize,
}

fn base_record(
    plan: &Plan,
    job: &FrameJob,
    o: Option<&ObjectJob>,
    error: Option<String>,
) -> PredictionRecord {
    let scene = job.frame.scene_id.to_string();
    let mut r = PredictionRecord::failed(&plan.dataset_name, &scene, job.frame.im_id, "");
    r.error = error;
    if let Some(o) = o {
        r.inst_id = Some(o.inst_id);
        r.obj_id = o.obj_id;
        r.class_name.clone_from(&o.class_name);
    }
    r
}

/// A ranked hypothesis as a record entry.
fn hypothesis_record(h: &PoseHypothesis) -> HypothesisRecord {
    let p = &h.camera_from_object;
    HypothesisRecord {
        rotation: crate::geometry::mat3_rows(p.rotation),
        translation: p.translation.to_array(),
        size: p.size.to_array(),
        weight: h.weight,
        inliers: h.inliers,
    }
}

/// The record of one estimated (or failed) object; with `hypotheses` (the estimator was asked
/// for more than one) it carries the ranked hypotheses, merged under the model's symmetry.
fn result_record(
    plan: &Plan,
    job: &FrameJob,
    o: &ObjectJob,
    result: Result<Estimate>,
    total_ms: f64,
    hypotheses: Option<&HypothesisConfig>,
) -> PredictionRecord {
    match result {
        Ok(e) => {
            let p = &e.camera_from_object;
            let mut r = PredictionRecord::new(
                &plan.dataset_name,
                &job.frame.scene_id.to_string(),
                job.frame.im_id,
                &p.rotation,
                p.translation,
                p.size,
            );
            r.inst_id = Some(o.inst_id);
            r.obj_id = o.obj_id;
            r.class_name.clone_from(&o.class_name);
            r.score = Some(o.det_score.unwrap_or(e.inlier_ratio));
            r.confidence = e.confidence;
            r.signals = Some(e.signals);
            let t = &e.timings;
            r.timings_ms = (!plan.no_timings).then(|| {
                BTreeMap::from([
                    ("preprocess".to_string(), t.preprocess_s * 1e3),
                    ("encode".to_string(), t.encode_s * 1e3),
                    ("sampler".to_string(), t.sampler_s * 1e3),
                    ("pose".to_string(), t.pose_s * 1e3),
                    ("total".to_string(), total_ms),
                ])
            });
            if let Some(cfg) = hypotheses {
                let list = match &o.symmetry {
                    Some(sym) => merge_equivalent(&e.hypotheses, cfg, sym),
                    None => e.hypotheses.clone(),
                };
                r.hypotheses = Some(list.iter().map(hypothesis_record).collect());
            }
            r
        }
        Err(err) => base_record(plan, job, Some(o), Some(err.to_string())),
    }
}

/// Estimates the pending objects of one frame in one estimator call (so the sampler batches
/// their pairs), object `o` with the seed [`object_seed`]`(seed, key)`: the same result as
/// estimating it alone. Objects whose mask cannot be loaded or does not fit the frame get their
/// error record; the others still run. `total` in the timings is the frame's wall time divided
/// by its number of objects.
fn estimate_frame(
    est: &Estimator,
    plan: &Plan,
    job: &FrameJob,
    frame: &crate::io::Frame,
    todo: &[&ObjectJob],
) -> Vec<PredictionRecord> {
    let t0 = Instant::now();
    let mut masks = Vec::with_capacity(todo.len());
    let mut seeds = Vec::with_capacity(todo.len());
    let mut slots: Vec<std::result::Result<usize, Error>> = Vec::with_capacity(todo.len());
    let intrinsics = if plan.force {
        Ok(())
    } else {
        frame.check_plausible()
    };
    for o in todo {
        match intrinsics
            .as_ref()
            .map_err(|e| Error::Implausible {
                what: "frame".into(),
                message: format!("{e} (batch --force accepts it)"),
            })
            .and_then(|_| o.mask.load(frame.width(), frame.height()))
            .and_then(|m| frame.check_mask(&m).map(|()| m))
            .and_then(|m| {
                if plan.force {
                    Ok(m)
                } else {
                    frame
                        .check_depth_plausible(&m)
                        .map(|()| m)
                        .map_err(|e| Error::Implausible {
                            what: "object".into(),
                            message: format!("{e} (batch --force accepts it)"),
                        })
                }
            }) {
            Ok(m) => {
                slots.push(Ok(masks.len()));
                masks.push(m);
                seeds.push(object_seed(plan.seed, &job.key(o)));
            }
            Err(e) => slots.push(Err(e)),
        }
    }
    let mut results: Vec<Option<Result<Estimate>>> =
        match est.estimate_with_seeds(frame, &masks, &seeds) {
            Ok(r) => r.into_iter().map(Some).collect(),
            Err(e) => (0..masks.len())
                .map(|_| Some(Err(Error::invalid("estimate", e.to_string()))))
                .collect(),
        };
    let per_object_ms = t0.elapsed().as_secs_f64() * 1e3 / todo.len().max(1) as f64;
    let cfg = est.config();
    let hypotheses = (cfg.hypotheses > 1).then_some(&cfg.hypothesis);
    todo.iter()
        .zip(slots)
        .map(|(o, slot)| {
            let result = match slot {
                Ok(i) => results[i]
                    .take()
                    .unwrap_or_else(|| Err(Error::invalid("estimate", "no result for the mask"))),
                Err(e) => Err(e),
            };
            result_record(plan, job, o, result, per_object_ms, hypotheses)
        })
        .collect()
}

/// Estimates every object of `plan` not yet in `out`, appending one record per object. Frames run
/// in parallel on the current rayon pool; `progress` is called after each record is on disk.
/// Per-frame and per-object errors become failed records; only a write error stops the run.
pub fn run(
    est: &Estimator,
    plan: &Plan,
    out: &ResultsFile,
    progress: &(dyn Fn(&PredictionRecord) + Sync),
) -> Result<BatchSummary> {
    let done = out.done();
    let skipped = plan.num_objects() - plan.num_pending(&done);
    let counts = Mutex::new((0usize, 0usize));
    let emit = |r: PredictionRecord| -> Result<()> {
        out.append(&r)?;
        if let Ok(mut c) = counts.lock() {
            c.0 += 1;
            c.1 += usize::from(r.error.is_some());
        }
        progress(&r);
        Ok(())
    };
    plan.jobs.par_iter().try_for_each(|job| -> Result<()> {
        if frame_pending(job, &done) {
            let msg = match job.frame.load() {
                Err(e) => e.to_string(),
                Ok(_) => "frame has no objects".to_string(),
            };
            return emit(base_record(plan, job, None, Some(msg)));
        }
        let todo = pending(job, &done);
        if todo.is_empty() {
            return Ok(());
        }
        match job.frame.load() {
            Err(e) => {
                let msg = e.to_string();
                for o in todo {
                    emit(base_record(plan, job, Some(o), Some(msg.clone())))?;
                }
            }
            Ok(frame) => {
                // Always the whole frame in one call, so an object's result does not depend on
                // which of its neighbours were already done (resume); only pending ones are written.
                let all: Vec<&ObjectJob> = job.objects.iter().collect();
                for (o, r) in all.iter().zip(estimate_frame(est, plan, job, &frame, &all)) {
                    if !done.contains(&job.key(o)) {
                        emit(r)?;
                    }
                }
            }
        }
        Ok(())
    })?;
    let (written, failed) = counts.into_inner().unwrap_or_default();
    Ok(BatchSummary {
        written,
        failed,
        skipped,
    })
}

/// Reads a results file for merging: complete lines only (an unterminated last line is ignored).
pub fn read_results(path: &Path) -> Result<Vec<PredictionRecord>> {
    let bytes = crate::io::read_file(path)?;
    let (lines, _) = complete_lines(&bytes);
    parse_lines(path, &lines)
}

/// Joins results files into `out`, one record per key sorted by key; on duplicate keys the last
/// record wins (later files, and later lines within a file). Each line is copied byte for byte
/// (parsed only for its key), so merging shards gives exactly the lines one unsharded run wrote.
/// `out` is written atomically ([`crate::io::write_atomic`]): a failure leaves no partial or
/// temporary file. Returns the number of records.
pub fn merge(out: &Path, inputs: &[PathBuf]) -> Result<usize> {
    let mut all: BTreeMap<RecordKey, Vec<u8>> = BTreeMap::new();
    for p in inputs {
        let bytes = crate::io::read_file(p)?;
        let (lines, _) = complete_lines(&bytes);
        for (line, rec) in lines.iter().zip(parse_lines(p, &lines)?) {
            all.insert(rec.key(), line.to_vec());
        }
    }
    let n = all.len();
    crate::io::write_atomic_with(out, |w| {
        for line in all.values() {
            w.write_all(line)?;
            w.write_all(b"\n")?;
        }
        Ok(())
    })?;
    Ok(n)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::mat3_from_rows;
    use crate::tools::eval::truth::GroundTruth;
    use glam::DVec3;

    #[test]
    fn shard_parse_and_env() {
        assert_eq!(Shard::parse("2/3").unwrap(), Shard { index: 2, count: 3 });
        assert!(Shard::parse("3/3").is_err());
        assert!(Shard::parse("x").is_err());
        let env = |pairs: &'static [(&'static str, &'static str)]| {
            move |k: &str| {
                pairs
                    .iter()
                    .find(|(n, _)| *n == k)
                    .map(|(_, v)| v.to_string())
            }
        };
        let s = Shard::from_env_with(
            env(&[
                ("SLURM_ARRAY_TASK_ID", "5"),
                ("SLURM_ARRAY_TASK_MIN", "1"),
                ("SLURM_ARRAY_TASK_COUNT", "8"),
            ]),
            None,
        )
        .unwrap();
        assert_eq!(s, Some(Shard { index: 4, count: 8 }));
        let s = Shard::from_env_with(
            env(&[("JOB_COMPLETION_INDEX", "2"), (SHARD_COUNT_ENV, "3")]),
            None,
        )
        .unwrap();
        assert_eq!(s, Some(Shard { index: 2, count: 3 }));
        assert!(Shard::from_env_with(env(&[("JOB_COMPLETION_INDEX", "2")]), None).is_err());
        let s = Shard::from_env_with(env(&[("JOB_COMPLETION_INDEX", "2")]), Some(4)).unwrap();
        assert_eq!(s, Some(Shard { index: 2, count: 4 }));
        assert_eq!(Shard::from_env_with(env(&[]), None).unwrap(), None);
    }

    #[test]
    fn shards_partition_frames() {
        for n in 1..5 {
            for scene in 0..20 {
                for im in 0..20 {
                    let hits = (0..n)
                        .filter(|&k| Shard::new(k, n).unwrap().contains(scene, im))
                        .count();
                    assert_eq!(hits, 1);
                }
            }
        }
    }

    #[test]
    fn seeds_depend_on_every_key_part() {
        let k = ("3".to_string(), 1, Some(2));
        let s = object_seed(7, &k);
        assert_ne!(s, object_seed(8, &k));
        assert_ne!(s, object_seed(7, &("4".into(), 1, Some(2))));
        assert_ne!(s, object_seed(7, &("3".into(), 2, Some(2))));
        assert_ne!(s, object_seed(7, &("3".into(), 1, None)));
    }

    #[test]
    fn resume_truncates_partial_line() {
        let dir = std::env::temp_dir().join(format!("unipose9d_batch_{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("r.jsonl");
        let a = PredictionRecord::failed("d", "1", 0, "x");
        let mut text = serde_json::to_string(&a).unwrap();
        text.push_str("\n{\"schema_version\":1,\"sce");
        std::fs::write(&p, &text).unwrap();
        let f = ResultsFile::open(&p).unwrap();
        assert_eq!(f.existing, vec![a.clone()]);
        let b = PredictionRecord::failed("d", "1", 1, "y");
        f.append(&b).unwrap();
        drop(f);
        assert_eq!(read_results(&p).unwrap(), vec![a, b]);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// `estimate --frame` joins a frame's objects with their ground truth by the keys a batch
    /// run gives them ([`frame_job`], [`GroundTruth::for_keys`]).
    #[test]
    fn joins_a_frame_by_record_key() -> Result<()> {
        let gt = GroundTruth::open(&crate::tools::eval::truth::tests::sample())?;
        assert_eq!(gt.first_scene()?, "0");
        let rec = gt.frame(None, None)?;
        assert_eq!((rec.scene_id, rec.im_id, rec.objects.len()), (0, 0, 4));
        // The keys of a batch run over this frame find each object's own ground truth.
        let job = frame_job(&gt.dataset, rec);
        let keys = job.keys();
        let want: Vec<(String, u64, Option<u64>)> =
            (0..4).map(|i| ("0".into(), 0, Some(i))).collect();
        assert_eq!(keys, want);
        let joined = gt
            .for_keys(&keys)
            .ok_or(Error::invalid("test", "no truth"))?;
        let ids: Vec<_> = joined.iter().map(|g| (g.inst_id, g.obj_id)).collect();
        assert_eq!(
            ids,
            [(0, Some(1)), (1, Some(2)), (2, Some(3)), (3, Some(4))]
        );
        assert_eq!(joined[0].class(), "chair");
        assert_eq!(joined[1].class(), "mug");
        // The ground-truth box centre is R·(min + size/2) + t of models_info (metres).
        let r = mat3_from_rows(joined[0].rotation);
        let t = DVec3::new(-0.9217551303094679, -40.720619423338654, 606.6608949728302) * 1e-3;
        let min = DVec3::new(-44.0636049352228, -94.39410680868605, -38.51004741393495) * 1e-3;
        let size = DVec3::from_array(joined[0].size);
        let centre = r * (min + size * 0.5) + t;
        assert!((DVec3::from_array(joined[0].translation) - centre).length() < 1e-12);
        // Scene ids are compared canonically; a key without an instance or with an unknown one
        // has nothing to join.
        assert_eq!(gt.get("000000", 0, 1), Some(&joined[1]));
        assert_eq!(gt.for_keys(&[("0".into(), 0, None)]), None);
        assert_eq!(
            gt.for_keys(&[keys[0].clone(), ("0".into(), 0, Some(4))]),
            None
        );
        assert_eq!(
            gt.instances("0", 0, &[1, 0])?,
            [joined[1].clone(), joined[0].clone()]
        );
        Ok(())
    }
}
