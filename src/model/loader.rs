//! Loading the network from a safetensors file (`docs/WEIGHTS.md`).
//!
//! The file's header is read first and every tensor name and shape is checked against the list the
//! config implies ([`expected_tensors`]); all missing, unexpected and mis-shaped tensors are
//! reported at once as [`Error::IncompatibleWeights`]. The tensors are then read through a
//! memory map (a `VarBuilder` backend like `from_mmaped_safetensors`): each is copied once out of
//! the mapping into the network and its pages are released right after (`MADV_DONTNEED`), so the
//! process holds one copy of the weights, not two.

use std::collections::{BTreeMap, HashMap};
use std::io::Read;
use std::path::Path;

use candle_core::{DType, Device};
use candle_nn::VarBuilder;

use super::config::ModelConfig;
use super::network::UniPose9DNet;
use super::ops::Kernels;
use crate::{Error, Result};

/// Metadata key of the model config (JSON).
pub const META_CONFIG: &str = "unipose9d.config";
/// Metadata key of the format version.
pub const META_FORMAT: &str = "unipose9d.format";
/// Metadata key of the source checkpoint's file name.
pub const META_SOURCE: &str = "unipose9d.source";
/// Metadata key of the source checkpoint's sha256 (hex).
pub const META_SOURCE_SHA256: &str = "unipose9d.source_sha256";

fn push_lin(v: &mut Vec<(String, Vec<usize>)>, p: &str, d_in: usize, d_out: usize) {
    v.push((format!("{p}.weight"), vec![d_out, d_in]));
    v.push((format!("{p}.bias"), vec![d_out]));
}

fn push_res(v: &mut Vec<(String, Vec<usize>)>, p: &str, d_in: usize, d_out: usize) {
    if d_in != d_out {
        push_lin(v, &format!("{p}.fc0"), d_in, d_out);
    }
    push_lin(v, &format!("{p}.fc1"), d_in, d_out);
    push_lin(v, &format!("{p}.fc2"), d_out, d_out);
}

fn push_chain(v: &mut Vec<(String, Vec<usize>)>, p: &str, d_in: usize, dims: &[usize]) -> usize {
    let mut a = d_in;
    for (i, &b) in dims.iter().enumerate() {
        push_res(v, &format!("{p}.{i}"), a, b);
        a = b;
    }
    a
}

/// Every tensor the network for `cfg` needs, with its shape, in a fixed order.
pub fn expected_tensors(cfg: &ModelConfig) -> Vec<(String, Vec<usize>)> {
    let mut v = Vec::new();
    let vit = &cfg.vit;
    let d = vit.embed_dim;
    let p = vit.patch_size;
    let g0 = vit.pos_embed_grid;
    let b = "visual.backbone";
    v.push((format!("{b}.cls_token"), vec![1, 1, d]));
    v.push((format!("{b}.pos_embed"), vec![1, 1 + g0 * g0, d]));
    if vit.num_register_tokens > 0 {
        v.push((
            format!("{b}.register_tokens"),
            vec![1, vit.num_register_tokens, d],
        ));
    }
    v.push((format!("{b}.patch_embed.proj.weight"), vec![d, 3, p, p]));
    v.push((format!("{b}.patch_embed.proj.bias"), vec![d]));
    for i in 0..vit.depth {
        let k = format!("{b}.blocks.{i}");
        v.push((format!("{k}.norm1.weight"), vec![d]));
        v.push((format!("{k}.norm1.bias"), vec![d]));
        push_lin(&mut v, &format!("{k}.attn.qkv"), d, 3 * d);
        push_lin(&mut v, &format!("{k}.attn.proj"), d, d);
        v.push((format!("{k}.ls1.gamma"), vec![d]));
        v.push((format!("{k}.norm2.weight"), vec![d]));
        v.push((format!("{k}.norm2.bias"), vec![d]));
        push_lin(&mut v, &format!("{k}.mlp.fc1"), d, vit.mlp_ratio * d);
        push_lin(&mut v, &format!("{k}.mlp.fc2"), vit.mlp_ratio * d, d);
        v.push((format!("{k}.ls2.gamma"), vec![d]));
    }
    v.push((format!("{b}.norm.weight"), vec![d]));
    v.push((format!("{b}.norm.bias"), vec![d]));
    v.push(("visual.refine_conv.weight".to_string(), vec![d, d, 3, 3]));
    v.push(("visual.refine_conv.bias".to_string(), vec![d]));
    push_lin(&mut v, "visual.proj", d, cfg.embed_dim);

    let pn = &cfg.pointnet;
    let mut cat = 0;
    for k in 0..pn.radii.len() {
        cat += push_chain(&mut v, &format!("pointnet.radii.{k}"), 3, &pn.radius_dims);
    }
    let f = push_chain(&mut v, "pointnet.fuse", cat, &pn.fuse_dims);
    push_lin(&mut v, "pointnet.proj", f, cfg.embed_dim);

    let pair = vec![cfg.pair_dim; cfg.pair_layers];
    let pd = push_chain(&mut v, "pair_encoder", 3 + 4 * cfg.embed_dim, &pair);
    push_chain(&mut v, "box_head", pd, &cfg.box_dims);
    let mut nocs = cfg.nocs_dims.clone();
    nocs.push(cfg.gm_output_dim());
    push_chain(
        &mut v,
        "nocs_head.mlp",
        pd + cfg.time_dim + cfg.nocs_channels,
        &nocs,
    );
    let hidden = cfg.nocs_dims.last().copied().unwrap_or(pd);
    push_lin(&mut v, "nocs_head.logstd", hidden, 1);
    v
}

/// One tensor's entry in a safetensors header.
#[derive(Clone, Debug, PartialEq)]
pub struct TensorEntry {
    pub dtype: String,
    pub shape: Vec<usize>,
}

/// A safetensors header: tensor entries and the `__metadata__` map.
#[derive(Clone, Debug, Default)]
pub struct Header {
    pub tensors: BTreeMap<String, TensorEntry>,
    pub metadata: BTreeMap<String, String>,
}

impl Header {
    /// The model config stored in the metadata, if any.
    pub fn config(&self, path: &Path) -> Result<Option<ModelConfig>> {
        match self.metadata.get(META_CONFIG) {
            None => Ok(None),
            Some(s) => serde_json::from_str(s)
                .map(Some)
                .map_err(|e| Error::BadWeights {
                    path: path.to_path_buf(),
                    message: format!("metadata {META_CONFIG} is not a model config: {e}"),
                }),
        }
    }
}

/// Reads only the header of a safetensors file.
pub fn read_header(path: &Path) -> Result<Header> {
    let bad = |m: String| Error::BadWeights {
        path: path.to_path_buf(),
        message: m,
    };
    let mut f = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let meta = f.metadata().map_err(|e| Error::io(path, e))?;
    if meta.is_dir() {
        return Err(bad("is a folder, not a safetensors weights file".into()));
    }
    let file_len = meta.len();
    let mut n = [0u8; 8];
    f.read_exact(&mut n)
        .map_err(|_| bad("too short for a safetensors header".into()))?;
    let n = u64::from_le_bytes(n);
    if n > 100_000_000 || n + 8 > file_len {
        return Err(bad(format!(
            "header length {n} does not fit the file ({file_len} bytes)"
        )));
    }
    let mut buf = vec![0u8; n as usize];
    f.read_exact(&mut buf).map_err(|e| Error::io(path, e))?;
    parse_header(&buf, path)
}

/// The header of a whole safetensors file held in memory; `name` stands for the file in errors.
pub fn header_from_bytes(bytes: &[u8], name: &Path) -> Result<Header> {
    let bad = |m: String| Error::BadWeights {
        path: name.to_path_buf(),
        message: m,
    };
    let n = bytes
        .get(..8)
        .map(|b| u64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]))
        .ok_or_else(|| bad("too short for a safetensors header".into()))?;
    let end = usize::try_from(n)
        .ok()
        .and_then(|n| n.checked_add(8))
        .filter(|&e| e <= bytes.len())
        .ok_or_else(|| {
            bad(format!(
                "header length {n} does not fit the file ({} bytes)",
                bytes.len()
            ))
        })?;
    parse_header(&bytes[8..end], name)
}

/// Parses the JSON header (the bytes after the 8-byte length).
fn parse_header(buf: &[u8], path: &Path) -> Result<Header> {
    let bad = |m: String| Error::BadWeights {
        path: path.to_path_buf(),
        message: m,
    };
    let json: serde_json::Map<String, serde_json::Value> =
        serde_json::from_slice(buf).map_err(|e| bad(format!("header is not JSON: {e}")))?;
    let mut h = Header::default();
    for (k, v) in json {
        if k == "__metadata__" {
            if let Some(m) = v.as_object() {
                for (mk, mv) in m {
                    h.metadata
                        .insert(mk.clone(), mv.as_str().unwrap_or_default().to_string());
                }
            }
            continue;
        }
        let dtype = v
            .get("dtype")
            .and_then(|d| d.as_str())
            .ok_or_else(|| bad(format!("tensor {k}: no dtype")))?
            .to_string();
        let shape = v
            .get("shape")
            .and_then(|s| s.as_array())
            .ok_or_else(|| bad(format!("tensor {k}: no shape")))?
            .iter()
            .map(|d| d.as_u64().map(|d| d as usize))
            .collect::<Option<Vec<_>>>()
            .ok_or_else(|| bad(format!("tensor {k}: bad shape")))?;
        h.tensors.insert(k, TensorEntry { dtype, shape });
    }
    Ok(h)
}

/// Checks names and shapes of `available` against the config; lists every problem.
pub fn check_tensors(
    path: &Path,
    available: &BTreeMap<String, Vec<usize>>,
    cfg: &ModelConfig,
) -> Result<()> {
    let expected = expected_tensors(cfg);
    let want: HashMap<&str, &Vec<usize>> = expected.iter().map(|(n, s)| (n.as_str(), s)).collect();
    let mut problems = Vec::new();
    for (name, shape) in &expected {
        match available.get(name) {
            None => problems.push(format!("missing tensor {name} (expected shape {shape:?})")),
            Some(s) if s != shape => {
                problems.push(format!("tensor {name} has shape {s:?}, expected {shape:?}"))
            }
            Some(_) => {}
        }
    }
    for name in available.keys() {
        if !want.contains_key(name.as_str()) {
            problems.push(format!("unexpected tensor {name}"));
        }
    }
    if problems.is_empty() {
        Ok(())
    } else {
        Err(Error::IncompatibleWeights {
            path: path.to_path_buf(),
            problems,
        })
    }
}

/// Loads the network from a safetensors file. The config comes from `cfg` or, when `None`, from
/// the file's metadata.
pub fn load_network(path: &Path, cfg: Option<&ModelConfig>) -> Result<(UniPose9DNet, ModelConfig)> {
    load_network_with(path, cfg, &Kernels::default())
}

/// [`load_network`] with every layer on `kernels` (weights packed for them as they are read).
pub fn load_network_with(
    path: &Path,
    cfg: Option<&ModelConfig>,
    kernels: &Kernels,
) -> Result<(UniPose9DNet, ModelConfig)> {
    let header = read_header(path)?;
    build_network(header, path, cfg, kernels, || MmapWeights::open(path))
}

/// As [`load_network_with`] for a safetensors file held in memory for the whole run (e.g.
/// weights compiled into the binary with `include_bytes!`); `name` stands for the file in errors.
pub fn load_network_from_static(
    bytes: &'static [u8],
    name: &Path,
    cfg: Option<&ModelConfig>,
    kernels: &Kernels,
) -> Result<(UniPose9DNet, ModelConfig)> {
    let header = header_from_bytes(bytes, name)?;
    build_network(header, name, cfg, kernels, || {
        MmapWeights::new(WeightBytes::Static(bytes), name)
    })
}

fn build_network(
    header: Header,
    path: &Path,
    cfg: Option<&ModelConfig>,
    kernels: &Kernels,
    open: impl FnOnce() -> Result<MmapWeights>,
) -> Result<(UniPose9DNet, ModelConfig)> {
    let cfg = match cfg {
        Some(c) => c.clone(),
        None => header.config(path)?.ok_or_else(|| Error::BadWeights {
            path: path.to_path_buf(),
            message: format!("no {META_CONFIG} in the metadata and no config given"),
        })?,
    };
    // An out-of-bound size stops here: the tensor list of such a config cannot be computed.
    let (bounds, mut problems) = cfg.problems();
    if !bounds.is_empty() {
        return Err(Error::IncompatibleWeights {
            path: path.to_path_buf(),
            problems: bounds
                .into_iter()
                .map(|p| format!("model config: {p}"))
                .collect(),
        });
    }
    for p in &mut problems {
        *p = format!("model config: {p}");
    }
    for (name, e) in &header.tensors {
        if !matches!(e.dtype.as_str(), "F32" | "F16" | "BF16" | "F64") {
            problems.push(format!(
                "tensor {name} has dtype {}, expected a float type",
                e.dtype
            ));
        }
    }
    let shapes: BTreeMap<String, Vec<usize>> = header
        .tensors
        .iter()
        .map(|(k, e)| (k.clone(), e.shape.clone()))
        .collect();
    if let Err(Error::IncompatibleWeights { problems: p, .. }) = check_tensors(path, &shapes, &cfg)
    {
        problems.extend(p);
    }
    if !problems.is_empty() {
        return Err(Error::IncompatibleWeights {
            path: path.to_path_buf(),
            problems,
        });
    }
    let vb = VarBuilder::from_backend(Box::new(open()?), DType::F32, Device::Cpu);
    let net = UniPose9DNet::with_kernels(vb, &cfg, kernels).map_err(|e| Error::NetworkBuild {
        path: path.to_path_buf(),
        source: e.into(),
    })?;
    Ok((net, cfg))
}

/// A memory-mapped safetensors file as a VarBuilder backend that releases each tensor's pages
/// (`madvise(MADV_DONTNEED)`) as soon as the tensor has been copied out, so the process never
/// holds the mapped file and the network's copy of the weights at the same time.
struct MmapWeights {
    mmap: WeightBytes,
    data_start: usize,
    meta: safetensors::tensor::Metadata,
    path: std::path::PathBuf,
}

impl MmapWeights {
    fn open(path: &Path) -> Result<Self> {
        let f = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
        // SAFETY: the mapping is read-only and only read while the file is not being modified
        // (the same contract as candle's `from_mmaped_safetensors`).
        let mmap = unsafe { memmap2::Mmap::map(&f) }.map_err(|e| Error::io(path, e))?;
        Self::new(WeightBytes::Mapped(mmap), path)
    }

    fn new(mmap: WeightBytes, path: &Path) -> Result<Self> {
        let (n, meta) =
            safetensors::SafeTensors::read_metadata(&mmap[..]).map_err(|e| Error::BadWeights {
                path: path.to_path_buf(),
                message: e.to_string(),
            })?;
        Ok(MmapWeights {
            mmap,
            data_start: 8 + n,
            meta,
            path: path.to_path_buf(),
        })
    }

    fn load(&self, name: &str) -> candle_core::Result<candle_core::Tensor> {
        let info = self
            .meta
            .info(name)
            .ok_or_else(|| candle_core::Error::CannotFindTensor {
                path: name.to_string(),
            })?;
        let (b, e) = info.data_offsets;
        let (b, e) = (self.data_start + b, self.data_start + e);
        let bytes = self.mmap.get(b..e).ok_or_else(|| {
            candle_core::Error::Msg(format!(
                "{}: tensor {name} lies outside the file",
                self.path.display()
            ))
        })?;
        use safetensors::Dtype as S;
        let v: Vec<f32> = match info.dtype {
            S::F32 => bytes
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect(),
            S::F16 => bytes
                .chunks_exact(2)
                .map(|c| half::f16::from_le_bytes([c[0], c[1]]).to_f32())
                .collect(),
            S::BF16 => bytes
                .chunks_exact(2)
                .map(|c| half::bf16::from_le_bytes([c[0], c[1]]).to_f32())
                .collect(),
            S::F64 => bytes
                .chunks_exact(8)
                .map(|c| {
                    f64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]) as f32
                })
                .collect(),
            d => candle_core::bail!("{}: tensor {name} has dtype {d:?}", self.path.display()),
        };
        if let Some(i) = v.iter().position(|x| !x.is_finite()) {
            candle_core::bail!(
                "{}: tensor {name} has a non-finite value ({}) at index {i}",
                self.path.display(),
                v[i]
            );
        }
        // SAFETY: DONTNEED on a read-only file mapping only drops clean pages; a later read of the
        // same range (a neighbouring tensor sharing a page) faults them back in from the file.
        if let WeightBytes::Mapped(m) = &self.mmap {
            let _ =
                unsafe { m.unchecked_advise_range(memmap2::UncheckedAdvice::DontNeed, b, e - b) };
        }
        candle_core::Tensor::from_vec(v, info.shape.as_slice(), &Device::Cpu)
    }
}

/// The bytes of a safetensors file: a read-only memory map, or a buffer that lives for the
/// whole run.
enum WeightBytes {
    Mapped(memmap2::Mmap),
    Static(&'static [u8]),
}

impl std::ops::Deref for WeightBytes {
    type Target = [u8];
    fn deref(&self) -> &[u8] {
        match self {
            WeightBytes::Mapped(m) => m,
            WeightBytes::Static(b) => b,
        }
    }
}

impl candle_nn::var_builder::SimpleBackend for MmapWeights {
    fn get(
        &self,
        s: candle_core::Shape,
        name: &str,
        _: candle_nn::Init,
        dtype: DType,
        dev: &Device,
    ) -> candle_core::Result<candle_core::Tensor> {
        let t = self.load(name)?;
        if t.shape() != &s {
            candle_core::bail!(
                "{}: tensor {name} has shape {:?}, expected {:?}",
                self.path.display(),
                t.dims(),
                s.dims()
            );
        }
        t.to_dtype(dtype)?.to_device(dev)
    }

    fn get_unchecked(
        &self,
        name: &str,
        dtype: DType,
        dev: &Device,
    ) -> candle_core::Result<candle_core::Tensor> {
        self.load(name)?.to_dtype(dtype)?.to_device(dev)
    }

    fn contains_tensor(&self, name: &str) -> bool {
        self.meta.info(name).is_some()
    }
}

/// A copy of a whole safetensors file (`bytes`) with `entries` set in its `__metadata__` (added
/// or replaced): the header is rewritten (padded with spaces to a multiple of 8 bytes, as
/// safetensors allows) and the tensor bytes are copied unchanged. `name` stands for the file in
/// errors.
///
/// # Errors
/// [`Error::BadWeights`] when `bytes` is not a safetensors file.
pub fn with_metadata(bytes: &[u8], name: &Path, entries: &[(&str, String)]) -> Result<Vec<u8>> {
    let bad = |m: String| Error::BadWeights {
        path: name.to_path_buf(),
        message: m,
    };
    // Checks the length and that the header parses.
    header_from_bytes(bytes, name)?;
    let n = u64::from_le_bytes(bytes[..8].try_into().map_err(|_| bad("too short".into()))?);
    let end = 8 + n as usize;
    let mut json: serde_json::Map<String, serde_json::Value> =
        serde_json::from_slice(&bytes[8..end]).map_err(|e| bad(format!("header is not JSON: {e}")))?;
    let meta = json
        .entry("__metadata__")
        .or_insert_with(|| serde_json::Value::Object(serde_json::Map::new()));
    let serde_json::Value::Object(meta) = meta else {
        return Err(bad("__metadata__ is not a JSON object".into()));
    };
    for (k, v) in entries {
        meta.insert(k.to_string(), serde_json::Value::String(v.clone()));
    }
    let mut header = serde_json::to_vec(&json).map_err(|e| bad(e.to_string()))?;
    while header.len() % 8 != 0 {
        header.push(b' ');
    }
    let mut out = Vec::with_capacity(8 + header.len() + bytes.len() - end);
    out.extend_from_slice(&(header.len() as u64).to_le_bytes());
    out.extend_from_slice(&header);
    out.extend_from_slice(&bytes[end..]);
    Ok(out)
}

/// Writes tensors as a safetensors file with the config (and any extra metadata) in its header.
pub fn save_weights(
    path: &Path,
    tensors: &HashMap<String, candle_core::Tensor>,
    cfg: &ModelConfig,
    extra: &[(&str, String)],
) -> Result<()> {
    let mut meta = HashMap::new();
    meta.insert(
        META_CONFIG.to_string(),
        serde_json::to_string(cfg).map_err(|e| Error::Config {
            message: e.to_string(),
        })?,
    );
    meta.insert(META_FORMAT.to_string(), "1".to_string());
    for (k, v) in extra {
        meta.insert(k.to_string(), v.clone());
    }
    let mut names: Vec<&String> = tensors.keys().collect();
    names.sort();
    let mut views = Vec::with_capacity(names.len());
    let mut datas = Vec::with_capacity(names.len());
    for n in &names {
        let t = tensors[*n].to_dtype(DType::F32)?.contiguous()?;
        let v: Vec<f32> = t.flatten_all()?.to_vec1()?;
        let bytes: Vec<u8> = v.iter().flat_map(|x| x.to_le_bytes()).collect();
        datas.push((n.as_str(), t.dims().to_vec(), bytes));
    }
    for (n, shape, bytes) in &datas {
        let view =
            safetensors::tensor::TensorView::new(safetensors::Dtype::F32, shape.clone(), bytes)
                .map_err(|e| Error::BadWeights {
                    path: path.to_path_buf(),
                    message: format!("tensor {n}: {e}"),
                })?;
        views.push((*n, view));
    }
    let bytes = safetensors::serialize(views, Some(meta)).map_err(|e| Error::BadWeights {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    crate::io::write_atomic(path, &bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vits14_tensor_count_and_sizes() {
        let cfg = ModelConfig::vits14();
        let t = expected_tensors(&cfg);
        let numel = |prefix: &str| -> usize {
            t.iter()
                .filter(|(n, _)| n.starts_with(prefix))
                .map(|(_, s)| s.iter().product::<usize>())
                .sum()
        };
        // DINOv2 ViT-S/14 without mask_token: 22 056 192 parameters (the hub model has 22 056 576 with
        // its 384-wide mask token).
        assert_eq!(numel("visual.backbone."), 22_056_192);
        assert!(
            t.iter()
                .any(|(n, s)| n == "nocs_head.mlp.0.fc0.weight" && s == &vec![512, 1030])
        );
        assert!(
            t.iter()
                .any(|(n, s)| n == "nocs_head.mlp.2.fc1.weight" && s == &vec![224, 512])
        );
        assert!(
            t.iter()
                .any(|(n, s)| n == "pair_encoder.0.fc1.weight" && s == &vec![512, 2051])
        );
        assert!(!t.iter().any(|(n, _)| n == "pair_encoder.1.fc0.weight"));
        assert!(
            t.iter()
                .any(|(n, s)| n == "nocs_head.logstd.weight" && s == &vec![1, 512])
        );
    }

    #[test]
    fn with_metadata_adds_a_key_and_keeps_the_tensors() {
        let a: Vec<u8> = (0..24u8).collect();
        let b: Vec<u8> = (100..108u8).collect();
        let views = vec![
            (
                "a",
                safetensors::tensor::TensorView::new(safetensors::Dtype::F32, vec![2, 3], &a)
                    .unwrap(),
            ),
            (
                "b",
                safetensors::tensor::TensorView::new(safetensors::Dtype::F32, vec![2], &b)
                    .unwrap(),
            ),
        ];
        let meta = HashMap::from([(META_FORMAT.to_string(), "1".to_string())]);
        let bytes = safetensors::serialize(views, Some(meta)).unwrap();
        let name = Path::new("w.safetensors");
        let out = with_metadata(&bytes, name, &[("k.x", "{\"v\": 1}".to_string())]).unwrap();
        let h = header_from_bytes(&out, name).unwrap();
        assert_eq!(h.metadata.get("k.x").map(String::as_str), Some("{\"v\": 1}"));
        assert_eq!(h.metadata.get(META_FORMAT).map(String::as_str), Some("1"));
        let n = u64::from_le_bytes(out[..8].try_into().unwrap()) as usize;
        assert_eq!(n % 8, 0);
        let st = safetensors::SafeTensors::deserialize(&out).unwrap();
        assert_eq!(st.tensor("a").unwrap().data(), &a[..]);
        assert_eq!(st.tensor("b").unwrap().data(), &b[..]);
        assert_eq!(st.tensor("a").unwrap().shape(), &[2, 3]);
        // Replacing the key again keeps one value; garbage is a typed error.
        let again = with_metadata(&out, name, &[("k.x", "2".to_string())]).unwrap();
        assert_eq!(header_from_bytes(&again, name).unwrap().metadata["k.x"], "2");
        assert!(matches!(
            with_metadata(b"\x05\0\0\0\0\0\0\0{oops", name, &[]),
            Err(Error::BadWeights { .. })
        ));
    }

    #[test]
    fn check_lists_every_problem() {
        let cfg = ModelConfig::small();
        let mut avail: BTreeMap<String, Vec<usize>> = expected_tensors(&cfg).into_iter().collect();
        avail.remove("visual.proj.bias");
        avail.remove("box_head.2.fc2.weight");
        avail.insert("pointnet.proj.weight".into(), vec![1, 2]);
        avail.insert("visual.backbone.mask_token".into(), vec![1, 96]);
        let err = check_tensors(Path::new("w.safetensors"), &avail, &cfg).unwrap_err();
        let Error::IncompatibleWeights { problems, .. } = &err else {
            panic!("{err}")
        };
        assert_eq!(problems.len(), 4, "{problems:?}");
        let msg = err.to_string();
        for needle in [
            "w.safetensors",
            "missing tensor visual.proj.bias",
            "missing tensor box_head.2.fc2.weight",
            "pointnet.proj.weight has shape [1, 2], expected [64, 64]",
            "unexpected tensor visual.backbone.mask_token",
        ] {
            assert!(msg.contains(needle), "{needle} not in {msg}");
        }
    }
}
