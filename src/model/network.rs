//! The whole UniPose9D network (paper §3.2–3.3; CONVENTIONS §3–§6): visual branch, geometric branch,
//! point features `f_i = [W_v f_img ⊕ W_g f_geo]`, ROI scale, pair encoder, box head and NOCS head.
//!
//! [`UniPose9DNet::forward_stages`] returns every intermediate under the stage names of
//! `conformance/README.md`; the sampler uses [`UniPose9DNet::encode`] once per object and the NOCS
//! head's split evaluation ([`NocsHead::pair_part`], [`NocsHead::time_part`],
//! [`NocsHead::forward_split`]) once per step.

use candle_core::{Module, Result, Tensor};
use candle_nn::VarBuilder;

use super::config::ModelConfig;
use super::heads::{BoxHead, NocsHead, NocsOutput, PairEncoder, time_embedding};
use super::ops::Kernels;
use super::pointnet::{PointNet, PointNetStages};
use super::visual::{CropWindow, VisualBranch, VisualStages};

/// The network's inputs for one object.
#[derive(Clone, Debug)]
pub struct NetworkInputs {
    /// Normalized crop `[1, 3, S, S]`.
    pub crop: Tensor,
    /// Camera-frame points `[N, 3]` (m).
    pub points: Tensor,
    /// Pixel `(u, v)` of each point `[N, 2]`.
    pub uv: Tensor,
    /// Where the crop sits in the image.
    pub window: CropWindow,
    /// Pair indices `[T, 2]` (i64 or u32).
    pub pairs: Tensor,
}

/// Everything computed once per object, before the sampler.
#[derive(Clone, Debug)]
pub struct Encoded {
    pub visual: VisualStages,
    pub pointnet: PointNetStages,
    /// `[N, 2d]`.
    pub point_feat: Tensor,
    /// ROI scale r (m).
    pub roi_scale: f32,
    /// `[T, 512]`.
    pub pair_feat: Tensor,
    /// `[T, 3]` metric box size per pair.
    pub box_size: Tensor,
}

/// Every stage, named as in `conformance/README.md`.
#[derive(Clone, Debug)]
pub struct NetworkStages {
    pub encoded: Encoded,
    /// φ(t) `[T, time_dim]` at the given t.
    pub time_emb: Tensor,
    /// NOCS head output at the given `(x_t, t)`.
    pub nocs: NocsOutput,
}

impl NetworkStages {
    /// `(stage name, tensor)` in pipeline order.
    pub fn named(&self) -> Result<Vec<(String, Tensor)>> {
        let e = &self.encoded;
        let dev = e.point_feat.device();
        let mut v = vec![
            ("dino.pos_embed".to_string(), e.visual.pos_embed.clone()),
            (
                "dino.patch_tokens".to_string(),
                e.visual.patch_tokens.clone(),
            ),
            ("dino.refined".to_string(), e.visual.refined.clone()),
            ("visual.grid_xy".to_string(), e.visual.grid_xy.clone()),
            ("visual.sampled".to_string(), e.visual.sampled.clone()),
            ("visual.proj".to_string(), e.visual.proj.clone()),
        ];
        for (k, t) in e.pointnet.ball.iter().enumerate() {
            v.push((format!("pointnet.ball{k}"), t.clone()));
        }
        for (k, t) in e.pointnet.radius.iter().enumerate() {
            v.push((format!("pointnet.radius{k}"), t.clone()));
        }
        v.push(("pointnet.fuse".to_string(), e.pointnet.fuse.clone()));
        v.push(("pointnet.proj".to_string(), e.pointnet.proj.clone()));
        v.push(("point_feat".to_string(), e.point_feat.clone()));
        v.push((
            "roi_scale".to_string(),
            Tensor::from_vec(vec![e.roi_scale], 1, dev)?,
        ));
        v.push(("pair.feat".to_string(), e.pair_feat.clone()));
        v.push(("box.size".to_string(), e.box_size.clone()));
        v.push(("nocs.time_emb".to_string(), self.time_emb.clone()));
        v.push(("nocs.raw".to_string(), self.nocs.raw.clone()));
        v.push(("nocs.logstd".to_string(), self.nocs.logstd.clone()));
        Ok(v)
    }
}

/// ROI scale `r = max_i ‖p_i − c‖`, `c` the centroid (CONVENTIONS §2.4).
pub fn roi_scale(points: &Tensor) -> Result<f32> {
    let c = points.mean_keepdim(0)?;
    let d = points.broadcast_sub(&c)?.sqr()?.sum(1)?.sqrt()?;
    d.max(0)?
        .to_dtype(candle_core::DType::F32)?
        .to_scalar::<f32>()
}

/// The UniPose9D network.
#[derive(Clone, Debug)]
pub struct UniPose9DNet {
    pub cfg: ModelConfig,
    pub visual: VisualBranch,
    pub pointnet: PointNet,
    pub pair_encoder: PairEncoder,
    pub box_head: BoxHead,
    pub nocs_head: NocsHead,
    kernels: Kernels,
}

impl UniPose9DNet {
    /// Builds the network from weights named as in `docs/WEIGHTS.md`, on the default kernels
    /// (fast, packed, f32, the best ISA of this CPU).
    pub fn new(vb: VarBuilder, cfg: &ModelConfig) -> Result<Self> {
        Self::with_kernels(vb, cfg, &Kernels::default())
    }

    /// As [`UniPose9DNet::new`], every layer on `kernels` (weights packed for them once).
    pub fn with_kernels(vb: VarBuilder, cfg: &ModelConfig, kernels: &Kernels) -> Result<Self> {
        let k = kernels;
        Ok(UniPose9DNet {
            cfg: cfg.clone(),
            visual: VisualBranch::new(vb.pp("visual"), cfg, k)?,
            pointnet: PointNet::new(vb.pp("pointnet"), &cfg.pointnet, cfg.embed_dim, k)?,
            pair_encoder: PairEncoder::new(vb.pp("pair_encoder"), cfg, k)?,
            box_head: BoxHead::new(vb.pp("box_head"), cfg, k)?,
            nocs_head: NocsHead::new(vb.pp("nocs_head"), cfg, k)?,
            kernels: *k,
        })
    }

    /// The kernels every layer runs on.
    pub fn kernels(&self) -> &Kernels {
        &self.kernels
    }

    /// Everything before the sampler: both branches, point features, ROI scale, pair features and
    /// box sizes.
    pub fn encode(&self, inputs: &NetworkInputs) -> Result<Encoded> {
        let visual = self
            .visual
            .forward_stages(&inputs.crop, &inputs.uv, inputs.window)?;
        let pointnet = self.pointnet.forward_stages(&inputs.points)?;
        let point_feat = Tensor::cat(&[&visual.proj, &pointnet.proj], 1)?;
        let r = roi_scale(&inputs.points)?;
        let pair_feat =
            self.pair_encoder
                .forward_pairs(&inputs.points, &point_feat, &inputs.pairs, r)?;
        let box_size = self.box_head.forward(&pair_feat)?;
        Ok(Encoded {
            visual,
            pointnet,
            point_feat,
            roi_scale: r,
            pair_feat,
            box_size,
        })
    }

    /// Every stage, with the NOCS head evaluated once at `(x_t [T, 6], t [T])`.
    pub fn forward_stages(
        &self,
        inputs: &NetworkInputs,
        x_t: &Tensor,
        t: &[f32],
    ) -> Result<NetworkStages> {
        let encoded = self.encode(inputs)?;
        let nocs = self.nocs_head.forward(&encoded.pair_feat, x_t, t)?;
        let time_emb = time_embedding(t, self.cfg.time_dim, x_t.device())?;
        Ok(NetworkStages {
            encoded,
            time_emb,
            nocs,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::golden_init::golden_network_with;
    use candle_core::Device;

    #[test]
    fn fast_kernels_agree_with_candle_ops_on_the_small_network() {
        let cfg = ModelConfig::small();
        let net = golden_network_with(&cfg, 5, &Kernels::default()).unwrap();
        let reference = golden_network_with(&cfg, 5, &Kernels::candle()).unwrap();
        let dev = Device::Cpu;
        let n = 64;
        let crop = Tensor::randn(0f32, 1.0, (1, 3, 112, 112), &dev).unwrap();
        let points = (Tensor::rand(0f32, 0.1, (n, 3), &dev).unwrap() + 0.5).unwrap();
        let uv = Tensor::rand(100f32, 200.0, (n, 2), &dev).unwrap();
        let pairs: Vec<i64> = (0..32).flat_map(|i| [i, (i + 7) % n as i64]).collect();
        let inputs = NetworkInputs {
            crop,
            points,
            uv,
            window: CropWindow::square(90.0, 95.0, 120.0),
            pairs: Tensor::from_vec(pairs, (32, 2), &dev).unwrap(),
        };
        let x_t = Tensor::randn(0f32, 1.0, (32, 6), &dev).unwrap();
        let t = vec![250.0f32; 32];
        let fast = net
            .forward_stages(&inputs, &x_t, &t)
            .unwrap()
            .named()
            .unwrap();
        let slow = reference
            .forward_stages(&inputs, &x_t, &t)
            .unwrap()
            .named()
            .unwrap();
        for ((name, a), (_, b)) in fast.iter().zip(&slow) {
            let a = a.to_dtype(candle_core::DType::F32).unwrap();
            let b = b.to_dtype(candle_core::DType::F32).unwrap();
            let d: f32 = (&a - &b)
                .unwrap()
                .abs()
                .unwrap()
                .flatten_all()
                .unwrap()
                .max(0)
                .unwrap()
                .to_scalar()
                .unwrap();
            let m: f32 = b
                .abs()
                .unwrap()
                .flatten_all()
                .unwrap()
                .max(0)
                .unwrap()
                .to_scalar()
                .unwrap();
            assert!(d <= 1e-5 * m.max(1e-3), "{name}: {d} vs max {m}");
        }
    }
}
