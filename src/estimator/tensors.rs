//! Host data ↔ tensors: one preprocessed object's network inputs, and the NOCS head wrapped as
//! the sampler's [`GmHead`].

use candle_core::{DType, Device, Tensor};

use crate::Result;
use crate::model::heads::NocsPairPart;
use crate::model::visual::CropWindow;
use crate::model::{NetworkInputs, UniPose9DNet};
use crate::preprocess::Preprocessed;
use crate::sampler::{GmHead, GmOutput};

/// The network inputs of one preprocessed object with the given pairs.
pub fn network_inputs(prep: &Preprocessed, pairs: &[[usize; 2]]) -> Result<NetworkInputs> {
    let dev = Device::Cpu;
    let s = prep.image_size;
    let n = prep.points.len();
    let crop = Tensor::from_slice(&prep.crop, (1, 3, s, s), &dev)?;
    let pts: Vec<f32> = prep.points.iter().flatten().copied().collect();
    let uv: Vec<f32> = prep.uv.iter().flatten().copied().collect();
    let pr: Vec<u32> = pairs.iter().flatten().map(|&i| i as u32).collect();
    Ok(NetworkInputs {
        crop,
        points: Tensor::from_vec(pts, (n, 3), &dev)?,
        uv: Tensor::from_vec(uv, (n, 2), &dev)?,
        window: CropWindow::square(prep.x0 as f64, prep.y0 as f64, prep.side as f64),
        pairs: Tensor::from_vec(pr, (pairs.len(), 2), &dev)?,
    })
}

pub(super) fn rows3(t: &Tensor) -> Result<Vec<[f32; 3]>> {
    let v: Vec<f32> = t.to_dtype(DType::F32)?.flatten_all()?.to_vec1()?;
    Ok(v.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect())
}

/// The NOCS head as a [`GmHead`] over precomputed pair columns (CONVENTIONS §6 linear split).
pub(super) struct NetHead<'a> {
    pub(super) net: &'a UniPose9DNet,
    pub(super) pair: NocsPairPart,
    pub(super) components: usize,
    pub(super) channels: usize,
}

impl GmHead for NetHead<'_> {
    fn eval(&self, x_t: &[f32], t: f64) -> Result<GmOutput> {
        let b = x_t.len() / self.channels;
        let dev = Device::Cpu;
        let x = Tensor::from_slice(x_t, (b, self.channels), &dev)?;
        let head = &self.net.nocs_head;
        let time = head.time_part(&[t as f32], &dev)?;
        let out = head.forward_split(&self.pair, &time, &x)?;
        let raw: Vec<f32> = out.raw.flatten_all()?.to_vec1()?;
        let logstd: Vec<f32> = out.logstd.flatten_all()?.to_vec1()?;
        GmOutput::from_raw(&raw, &logstd, b, self.components, self.channels)
    }
}
