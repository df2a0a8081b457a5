//! Geometric branch: the multi-radius PointNet (paper §3.2, supplement "Geometric Branch"; SPEC §4).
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
use super::reslayer::{Lin, ResLayer, forward_chain, res_chain};

/// Neighbourhood rows per chunk of the per-radius chain (see [`PointNet::forward_stages`]).
const CHUNK_ROWS: usize = 4096;

/// Indices `[N·K]` of the first `k` points within `radius` of each point, in index order, padded
/// with the first one found (SPEC §4). The squared distance is compared with `radius²` in f32.
pub fn ball_query(points: &[[f32; 3]], radius: f32, k: usize) -> Vec<usize> {
    let n = points.len();
    let r2 = radius * radius;
    let mut out = vec![0usize; n * k];
    for (i, p) in points.iter().enumerate() {
        let row = &mut out[i * k..(i + 1) * k];
        let mut found = 0;
        for (j, q) in points.iter().enumerate() {
            let dx = q[0] - p[0];
            let dy = q[1] - p[1];
            let dz = q[2] - p[2];
            if dx * dx + dy * dy + dz * dz < r2 {
                row[found] = j;
                found += 1;
                if found == k {
                    break;
                }
            }
        }
        // The point itself is always within the ball, so found ≥ 1 for finite input; a non-finite
        // point finds nothing and uses itself.
        if found == 0 {
            row[0] = i;
            found = 1;
        }
        let first = row[0];
        for slot in row.iter_mut().skip(found) {
            *slot = first;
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
        let mut radius = Vec::with_capacity(self.radii.len());
        let mut ball = Vec::with_capacity(self.radii.len());
        for (layers, (&r, &k)) in self
            .radii
            .iter()
            .zip(self.cfg.radii.iter().zip(&self.cfg.neighbours))
        {
            let r = r as f32;
            let idx = ball_query(&pts, r, k);
            let idx64: Vec<i64> = idx.iter().map(|&i| i as i64).collect();
            ball.push(Tensor::from_vec(idx64, (n, k), points.device())?);
            let local = grouped_local(&pts, &idx, k, r);
            // The N·K neighbourhood rows go through the chain in chunks of whole points, so the
            // intermediate activations (rows × 128) stay in cache instead of streaming N·K × 128
            // floats through memory per layer; rows are independent, so this is the same function.
            let per_chunk = (CHUNK_ROWS / k.max(1)).max(1);
            let mut parts = Vec::with_capacity(n.div_ceil(per_chunk));
            for c0 in (0..n).step_by(per_chunk) {
                let c1 = (c0 + per_chunk).min(n);
                let rows = (c1 - c0) * k;
                let chunk =
                    Tensor::from_slice(&local[c0 * k * 3..c1 * k * 3], (rows, 3), points.device())?;
                let h = forward_chain(layers, &chunk)?;
                let c = h.dim(1)?;
                parts.push(ops::max_over(&h.reshape((c1 - c0, k, c))?, 1)?);
            }
            radius.push(if parts.len() == 1 {
                parts.remove(0)
            } else {
                Tensor::cat(&parts, 0)?
            });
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
}
