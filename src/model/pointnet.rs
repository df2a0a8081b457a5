//! Geometric branch: the multi-radius PointNet (paper §3.2, supplement "Geometric Branch"; CONVENTIONS §4).
//!
//! For each of the N points and each radius `r_k` (0.02, 0.04, 0.08 m), a ball query among the same
//! N points as PointNet++ does it: the first `K_k` (16, 32, 64) neighbours in index order with
//! `‖p_j − p_i‖ < r_k` (the point itself always qualifies), missing slots filled with the first
//! neighbour found; local coordinates `(p_j − p_i) / r_k` → three ResLayers (3 → 128 → 128 → 128) →
//! max over the neighbours. The three per-radius features are concatenated (384) and fused by three
//! ResLayers (384 → 256 → 256 → 512), then projected by Linear(512 → d) (W_g).

use candle_core::{Module, Result, Tensor};
use candle_nn::VarBuilder;

use super::config::PointNetConfig;
use super::ops::{self, Kernels};
use super::reslayer::{FusedChain, Lin, ResLayer, forward_chain, res_chain};

/// Neighbourhood rows per chunk of the per-radius chain (see [`PointNet::forward_stages`]).
const CHUNK_ROWS: usize = 4096;

/// Indices `[N·K]` of the first `k` points within `radius` of each point, in index order, padded
/// with the first one found (CONVENTIONS §4). The squared distance is compared with `radius²` in f32.
pub fn ball_query(points: &[[f32; 3]], radius: f32, k: usize) -> Vec<usize> {
    ball_query_multi(points, &[(radius, k)]).remove(0)
}

/// [`ball_query`] for several `(radius, k)` at once: one scan over the points per point (each
/// squared distance computed once), parallel over points. The same indices as separate calls.
pub fn ball_query_multi(points: &[[f32; 3]], balls: &[(f32, usize)]) -> Vec<Vec<usize>> {
    use rayon::prelude::*;
    let n = points.len();
    let r2: Vec<f32> = balls.iter().map(|&(r, _)| r * r).collect();
    let width: usize = balls.iter().map(|&(_, k)| k).sum();
    // Row i of `all` holds every ball's slots of point i, ball after ball.
    let mut all = vec![0usize; n * width];
    if width > 0 {
        all.par_chunks_mut(width).enumerate().for_each(|(i, row)| {
            let p = points[i];
            let mut found = [0usize; 8];
            let mut found_vec;
            let found: &mut [usize] = if balls.len() <= found.len() {
                &mut found[..balls.len()]
            } else {
                found_vec = vec![0usize; balls.len()];
                &mut found_vec
            };
            let mut open = balls.iter().filter(|&&(_, k)| k > 0).count();
            for (j, q) in points.iter().enumerate() {
                if open == 0 {
                    break;
                }
                let dx = q[0] - p[0];
                let dy = q[1] - p[1];
                let dz = q[2] - p[2];
                let d2 = dx * dx + dy * dy + dz * dz;
                let mut off = 0;
                for (b, &(_, k)) in balls.iter().enumerate() {
                    if found[b] < k && d2 < r2[b] {
                        row[off + found[b]] = j;
                        found[b] += 1;
                        if found[b] == k {
                            open -= 1;
                        }
                    }
                    off += k;
                }
            }
            let mut off = 0;
            for (b, &(_, k)) in balls.iter().enumerate() {
                let slots = &mut row[off..off + k];
                // The point itself is always within the ball, so found ≥ 1 for finite input; a
                // non-finite point finds nothing and uses itself.
                if k > 0 {
                    if found[b] == 0 {
                        slots[0] = i;
                        found[b] = 1;
                    }
                    let first = slots[0];
                    for slot in slots.iter_mut().skip(found[b]) {
                        *slot = first;
                    }
                }
                off += k;
            }
        });
    }
    let mut out: Vec<Vec<usize>> = balls
        .iter()
        .map(|&(_, k)| Vec::with_capacity(n * k))
        .collect();
    for row in all.chunks_exact(width.max(1)).take(n) {
        let mut off = 0;
        for (o, &(_, k)) in out.iter_mut().zip(balls) {
            o.extend_from_slice(&row[off..off + k]);
            off += k;
        }
    }
    out
}

/// Local coordinates `(p_j − p_i) / r` of the grouped neighbours: `[N·K, 3]` row-major.
pub fn grouped_local(points: &[[f32; 3]], idx: &[usize], k: usize, radius: f32) -> Vec<f32> {
    let mut out = Vec::with_capacity(idx.len() * 3);
    for (i, p) in points.iter().enumerate() {
        for &j in &idx[i * k..(i + 1) * k] {
            let q = points[j];
            for c in 0..3 {
                out.push((q[c] - p[c]) / radius);
            }
        }
    }
    out
}

/// Neighbourhood rows per task of the fused per-radius chain: the chunk's activations
/// (`rows × 128` floats, four buffers) stay in the core's L2 cache.
const FUSED_CHUNK_ROWS: usize = 1024;

impl FusedChain<'_> {
    /// `[N, width_out]` row-major: the max over each point's `k` neighbours of the chain applied
    /// to `(p_j − p_i) / r` (`idx` `[N·k]` from the ball query).
    fn forward_max(&self, pts: &[[f32; 3]], idx: &[usize], k: usize, r: f32) -> Vec<f32> {
        use rayon::prelude::*;
        let n = pts.len();
        let c = self.width_out;
        let per_chunk = (FUSED_CHUNK_ROWS / k.max(1)).max(1);
        let rows_max = per_chunk * k;
        let mut out = vec![0f32; n * c];
        if n == 0 || k == 0 || c == 0 {
            return out;
        }
        out.par_chunks_mut(per_chunk * c)
            .enumerate()
            .for_each(|(ci, o)| {
                super::kernels::with_buffers(rows_max * self.width_max, |bufs| {
                let p0 = ci * per_chunk;
                let np = o.len() / c;
                let rows = np * k;
                let cur = &mut bufs[0];
                // Local coordinates (p_j − p_i) / r of the chunk's neighbourhoods, [rows, 3].
                for (pi, i) in (p0..p0 + np).enumerate() {
                    let p = pts[i];
                    for (s, &j) in idx[i * k..(i + 1) * k].iter().enumerate() {
                        let q = pts[j];
                        let row = &mut cur[(pi * k + s) * 3..(pi * k + s + 1) * 3];
                        for ((o, qc), pc) in row.iter_mut().zip(q).zip(p) {
                            *o = (qc - pc) / r;
                        }
                    }
                }
                self.run_layers(bufs, rows, 3, None, None);
                let cur = &bufs[0];
                // Max over each point's k rows.
                for (pi, orow) in o.chunks_exact_mut(c).enumerate() {
                    orow.copy_from_slice(&cur[pi * k * c..(pi * k + 1) * c]);
                    for s in 1..k {
                        let row = &cur[(pi * k + s) * c..(pi * k + s + 1) * c];
                        for (m, &v) in orow.iter_mut().zip(row) {
                            *m = if v > *m { v } else { *m };
                        }
                    }
                }
                })
            });
        out
    }
}

/// Every stage of the PointNet (conformance names in brackets).
#[derive(Clone, Debug)]
pub struct PointNetStages {
    /// Per radius `[N, K_k]` i64 ball-query indices (`pointnet.ball{k}`).
    pub ball: Vec<Tensor>,
    /// Per radius `[N, 128]` after the max (`pointnet.radius{k}`).
    pub radius: Vec<Tensor>,
    /// `[N, 512]` (`pointnet.fuse`).
    pub fuse: Tensor,
    /// `[N, d]` (`pointnet.proj`).
    pub proj: Tensor,
}

/// The multi-radius PointNet with its W_g projection.
#[derive(Clone, Debug)]
pub struct PointNet {
    pub radii: Vec<Vec<ResLayer>>,
    pub fuse: Vec<ResLayer>,
    pub proj: Lin,
    pub cfg: PointNetConfig,
}

impl PointNet {
    /// Weights under `vb` = `pointnet`; `d` = the common embedding width.
    pub fn new(vb: VarBuilder, cfg: &PointNetConfig, d: usize, k: &Kernels) -> Result<Self> {
        if let Some(bad) = cfg
            .neighbours
            .iter()
            .find(|&&n| !(1..=super::config::MAX_NEIGHBOURS).contains(&n))
        {
            candle_core::bail!(
                "pointnet config: neighbour count {bad} must be in 1..={}",
                super::config::MAX_NEIGHBOURS
            );
        }
        if cfg.radii.len() != cfg.neighbours.len() {
            candle_core::bail!(
                "pointnet config: {} radii but {} neighbour counts",
                cfg.radii.len(),
                cfg.neighbours.len()
            );
        }
        let radii = (0..cfg.radii.len())
            .map(|i| res_chain(vb.pp("radii").pp(i), 3, &cfg.radius_dims, k))
            .collect::<Result<Vec<_>>>()?;
        let rd = cfg.radius_dims.last().copied().unwrap_or(3);
        let fuse = res_chain(vb.pp("fuse"), rd * cfg.radii.len(), &cfg.fuse_dims, k)?;
        let fd = cfg
            .fuse_dims
            .last()
            .copied()
            .unwrap_or(rd * cfg.radii.len());
        Ok(PointNet {
            radii,
            fuse,
            proj: Lin::new(vb.pp("proj"), fd, d, k)?,
            cfg: cfg.clone(),
        })
    }

    /// Runs the branch on camera-frame points `[N, 3]` (metres).
    pub fn forward_stages(&self, points: &Tensor) -> Result<PointNetStages> {
        let pts: Vec<[f32; 3]> = points
            .to_dtype(candle_core::DType::F32)?
            .to_vec2::<f32>()?
            .into_iter()
            .map(|r| [r[0], r[1], r[2]])
            .collect();
        let n = pts.len();
        let balls: Vec<(f32, usize)> = self
            .cfg
            .radii
            .iter()
            .zip(&self.cfg.neighbours)
            .map(|(&r, &k)| (r as f32, k))
            .collect();
        let indices = ball_query_multi(&pts, &balls);
        let mut radius = Vec::with_capacity(self.radii.len());
        let mut ball = Vec::with_capacity(self.radii.len());
        for (layers, (&(r, k), idx)) in self.radii.iter().zip(balls.iter().zip(&indices)) {
            let idx64: Vec<i64> = idx.iter().map(|&i| i as i64).collect();
            ball.push(Tensor::from_vec(idx64, (n, k), points.device())?);
            if let Some(chain) = FusedChain::new(layers)? {
                let c = chain.width_out;
                let feat = chain.forward_max(&pts, idx, k, r);
                radius.push(Tensor::from_vec(feat, (n, c), points.device())?);
                continue;
            }
            radius.push(radius_chain_tensor(layers, &pts, idx, k, r, points.device())?);
        }
        let cat = Tensor::cat(&radius, 1)?;
        let fuse = forward_chain(&self.fuse, &cat)?;
        let proj = self.proj.forward(&fuse)?;
        Ok(PointNetStages {
            ball,
            radius,
            fuse,
            proj,
        })
    }
}

/// One radius's chain on tensors (the path when [`FusedChain`] does not apply: candle ops, or a
/// bf16-held weight): `[N, C]`, the max over each point's `k` neighbours.
fn radius_chain_tensor(
    layers: &[ResLayer],
    pts: &[[f32; 3]],
    idx: &[usize],
    k: usize,
    r: f32,
    dev: &candle_core::Device,
) -> Result<Tensor> {
    let n = pts.len();
        let local = grouped_local(pts, idx, k, r);
        // The N·K neighbourhood rows go through the chain in chunks of whole points, so the
        // intermediate activations (rows × 128) stay in cache instead of streaming N·K × 128
        // floats through memory per layer; rows are independent, so this is the same function.
        let per_chunk = (CHUNK_ROWS / k.max(1)).max(1);
        let mut parts = Vec::with_capacity(n.div_ceil(per_chunk));
        for c0 in (0..n).step_by(per_chunk) {
            let c1 = (c0 + per_chunk).min(n);
            let rows = (c1 - c0) * k;
            let chunk =
                Tensor::from_slice(&local[c0 * k * 3..c1 * k * 3], (rows, 3), dev)?;
            let h = forward_chain(layers, &chunk)?;
            let c = h.dim(1)?;
            parts.push(ops::max_over(&h.reshape((c1 - c0, k, c))?, 1)?);
        }
        if parts.len() == 1 {
            Ok(parts.remove(0))
        } else {
            Tensor::cat(&parts, 0)
        }
}

impl Module for PointNet {
    fn forward(&self, points: &Tensor) -> Result<Tensor> {
        Ok(self.forward_stages(points)?.proj)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ball_query_first_in_index_order_padded_with_first() {
        let pts = [
            [0.0f32, 0.0, 0.0],
            [0.5, 0.0, 0.0],
            [0.05, 0.0, 0.0],
            [0.0, 0.09, 0.0],
            [0.0, 0.0, 0.11],
        ];
        // radius 0.1: point 0 sees 0, 2, 3 (index order), padded with 0.
        let idx = ball_query(&pts, 0.1, 5);
        assert_eq!(&idx[0..5], &[0, 2, 3, 0, 0]);
        // point 1 sees only itself.
        assert_eq!(&idx[5..10], &[1, 1, 1, 1, 1]);
        // point 2 (0.05, 0, 0) sees 0, 2 (point 3 is √(0.05²+0.09²) = 0.103 away).
        assert_eq!(&idx[10..15], &[0, 2, 0, 0, 0]);
        // K = 2 truncates: point 0 → 0, 2.
        let idx = ball_query(&pts, 0.1, 2);
        assert_eq!(&idx[0..2], &[0, 2]);
        // Strict inequality: exactly at the radius is outside.
        let idx = ball_query(&[[0.0, 0.0, 0.0], [0.5, 0.0, 0.0]], 0.5, 2);
        assert_eq!(idx, vec![0, 0, 1, 1]);
        let local = grouped_local(&pts, &ball_query(&pts, 0.1, 2), 2, 0.1);
        assert_eq!(&local[0..6], &[0.0, 0.0, 0.0, 0.5, 0.0, 0.0]);
    }

    /// The fused per-radius chain gives the tensor path's numbers bitwise: f32 on the best ISA
    /// and on scalar code, and the bf16 tier (its bf16-held layers on AMX / AVX512-BF16 where
    /// this CPU has them, and emulated on any CPU; on one and on three threads).
    #[test]
    fn fused_chain_is_the_tensor_path_bitwise_in_both_precisions() {
        use crate::model::golden_init::golden_network_with;
        use crate::model::kernels::select::Bf16Choice;
        use crate::model::{IsaCap, KernelConfig, MatmulPath, ModelConfig, Precision};
        let cfg = ModelConfig::small();
        let pts: Vec<[f32; 3]> = (0..200)
            .map(|i| {
                let t = i as f32 * 0.37;
                [
                    0.05 * t.sin(),
                    0.04 * (1.3 * t).cos(),
                    0.6 + 0.03 * (0.7 * t).sin(),
                ]
            })
            .collect();
        let dev = candle_core::Device::Cpu;
        let (hw, emu) = (Bf16Choice::Hardware, Bf16Choice::Emulated);
        let runs = [
            (IsaCap::Auto, Precision::F32, hw, 2),
            (IsaCap::Scalar, Precision::F32, hw, 2),
            (IsaCap::Auto, Precision::Bf16, hw, 1),
            (IsaCap::Auto, Precision::Bf16, hw, 3),
            (IsaCap::Auto, Precision::Bf16, emu, 1),
            (IsaCap::Auto, Precision::Bf16, emu, 3),
        ];
        let (mut bf16_layers, mut emulated_layers) = (0, 0);
        for (isa, precision, bf16, threads) in runs {
            let kc = KernelConfig {
                isa,
                bf16,
                ..KernelConfig::default()
            };
            let kern = Kernels::new(&kc, precision);
            let net = golden_network_with(&cfg, 11, &kern).unwrap();
            let pn = &net.pointnet;
            let balls: Vec<(f32, usize)> = pn
                .cfg
                .radii
                .iter()
                .zip(&pn.cfg.neighbours)
                .map(|(&r, &k)| (r as f32, k))
                .collect();
            let all = ball_query_multi(&pts, &balls);
            for (layers, (&(r, k), idx)) in pn.radii.iter().zip(balls.iter().zip(&all)) {
                let held: Vec<MatmulPath> = layers
                    .iter()
                    .flat_map(|l| [Some(&l.fc1), Some(&l.fc2), l.fc0.as_ref()])
                    .flatten()
                    .map(|f| f.weight.path())
                    .filter(|&p| p != MatmulPath::F32)
                    .collect();
                bf16_layers += held.len();
                emulated_layers += held.iter().filter(|&&p| p == MatmulPath::Emulated).count();
                let chain = FusedChain::new(layers)
                    .unwrap()
                    .expect("packed weights take the fused chain");
                let pool = rayon::ThreadPoolBuilder::new()
                    .num_threads(threads)
                    .build()
                    .unwrap();
                let fused = pool.install(|| chain.forward_max(&pts, idx, k, r));
                let tensor = radius_chain_tensor(layers, &pts, idx, k, r, &dev)
                    .unwrap()
                    .flatten_all()
                    .unwrap()
                    .to_vec1::<f32>()
                    .unwrap();
                assert_eq!(fused, tensor, "{isa:?} {precision:?} {bf16:?}, radius {r}");
            }
        }
        let bf16_tier = Kernels::new(&KernelConfig::default(), Precision::Bf16);
        if bf16_tier.matmul() != MatmulPath::F32 {
            assert!(bf16_layers > emulated_layers, "the bf16 tier holds some layers in bf16");
        }
        assert!(emulated_layers > 0, "the emulated tier holds some PointNet layers in bf16");
    }
}
