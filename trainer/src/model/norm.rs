//! Batch normalisation over every axis but the last (channels-last layout).
//!
//! burn's `BatchNorm` wants channels on axis 1; the network keeps features on the last axis so
//! that every 1×1 convolution is a plain `Linear`, and this avoids a permute per layer.

use burn::module::{Param, RunningState};
use burn::nn::Initializer;
use burn::prelude::*;
use burn::tensor::ops::FloatTensor;

use super::ops::{float, prim, EdgeInput, NormAct, UopBackend};
use super::LEAKY_SLOPE;

/// BatchNorm over the rows of `[rows, channels]`, always followed by the network's LeakyReLU
/// (the two run as one operation).
#[derive(Module, Debug)]
pub struct BatchNormLast<B: Backend> {
    /// Per-channel scale γ.
    pub gamma: Param<Tensor<B, 1>>,
    /// Per-channel shift β.
    pub beta: Param<Tensor<B, 1>>,
    /// Running mean, used in inference.
    pub running_mean: RunningState<Tensor<B, 1>>,
    /// Running (biased) variance, used in inference.
    pub running_var: RunningState<Tensor<B, 1>>,
    /// Weight of the newest batch in the running statistics.
    pub momentum: f64,
    /// Added to the variance before its square root.
    pub epsilon: f64,
}

impl<B: Backend> BatchNormLast<B> {
    /// γ = 1, β = 0, running mean 0 and variance 1.
    pub fn new(channels: usize, momentum: f64, device: &B::Device) -> Self {
        BatchNormLast {
            gamma: Initializer::Ones.init([channels], device),
            beta: Initializer::Zeros.init([channels], device),
            running_mean: RunningState::new(Tensor::zeros([channels], device)),
            running_var: RunningState::new(Tensor::ones([channels], device)),
            momentum,
            epsilon: 1e-5,
        }
    }
}

impl<B: UopBackend> BatchNormLast<B> {
    /// `x` `[rows, c]` → LeakyReLU(BatchNorm(x)): batch statistics (and an update of the
    /// running ones) while autodiff is on (training), running statistics otherwise.
    pub fn forward_act(&self, x: Tensor<B, 2>) -> Tensor<B, 2> {
        if B::ad_enabled(&x.device()) {
            let out = B::norm_act(prim(x), self.gamma_prim(), self.beta_prim(), self.consts());
            self.update_running(out.mean, out.var);
            float(out.y)
        } else {
            let (scale, shift) = self.folded();
            float(B::affine_act(
                prim(x),
                prim(scale),
                prim(shift),
                LEAKY_SLOPE,
            ))
        }
    }

    /// [`Self::forward_act`] on EdgeConv edges `neighbour[idx[r]] + centre[r / k]` (see
    /// [`EdgeInput`]), without materialising the edges' pre-activations.
    pub fn forward_edges_act(
        &self,
        neighbour: Tensor<B, 2>,
        centre: Tensor<B, 2>,
        idx: Tensor<B, 1, Int>,
        k: usize,
    ) -> Tensor<B, 2> {
        let device = neighbour.device();
        let input = EdgeInput {
            neighbour: prim(neighbour),
            centre: prim(centre),
            idx: idx.into_primitive(),
            k,
        };
        if B::ad_enabled(&device) {
            let out = B::edge_norm_act(input, self.gamma_prim(), self.beta_prim(), self.consts());
            self.update_running(out.mean, out.var);
            float(out.y)
        } else {
            let (scale, shift) = self.folded();
            float(B::edge_affine_act(
                input,
                prim(scale),
                prim(shift),
                LEAKY_SLOPE,
            ))
        }
    }

    fn consts(&self) -> NormAct {
        NormAct {
            epsilon: self.epsilon,
            slope: LEAKY_SLOPE,
        }
    }

    fn gamma_prim(&self) -> FloatTensor<B> {
        prim(self.gamma.val())
    }

    fn beta_prim(&self) -> FloatTensor<B> {
        prim(self.beta.val())
    }

    /// Inference: BatchNorm with the running statistics is `x · scale + shift` per channel.
    fn folded(&self) -> (Tensor<B, 1>, Tensor<B, 1>) {
        let device = self.gamma.device();
        let mean = self.running_mean.value().to_device(&device);
        let var = self.running_var.value().to_device(&device);
        let scale = self.gamma.val() / var.add_scalar(self.epsilon).sqrt();
        let shift = self.beta.val() - mean * scale.clone();
        (scale, shift)
    }

    /// Moves the running statistics towards this batch's.
    fn update_running(&self, mean: FloatTensor<B>, var: FloatTensor<B>) {
        let mean: Tensor<B, 1> = float(mean);
        let var: Tensor<B, 1> = float(var);
        let device = mean.device();
        let rm = self.running_mean.value_sync().to_device(&device);
        let rv = self.running_var.value_sync().to_device(&device);
        self.running_mean.update(
            rm.mul_scalar(1.0 - self.momentum)
                .add(mean.detach().mul_scalar(self.momentum))
                .detach(),
        );
        self.running_var.update(
            rv.mul_scalar(1.0 - self.momentum)
                .add(var.detach().mul_scalar(self.momentum))
                .detach(),
        );
    }
}
