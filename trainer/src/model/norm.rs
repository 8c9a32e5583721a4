//! Batch normalisation over every axis but the last (channels-last layout).
//!
//! burn's `BatchNorm` wants channels on axis 1; the network keeps features on the last axis so
//! that every 1×1 convolution is a plain `Linear`, and this avoids a permute per layer.

use burn::module::{Param, RunningState};
use burn::nn::Initializer;
use burn::prelude::*;

#[derive(Module, Debug)]
pub struct BatchNormLast<B: Backend> {
    pub gamma: Param<Tensor<B, 1>>,
    pub beta: Param<Tensor<B, 1>>,
    pub running_mean: RunningState<Tensor<B, 1>>,
    pub running_var: RunningState<Tensor<B, 1>>,
    pub momentum: f64,
    pub epsilon: f64,
}

impl<B: Backend> BatchNormLast<B> {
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

    /// Batch statistics while autodiff is on (training), running statistics otherwise.
    pub fn forward<const D: usize>(&self, x: Tensor<B, D>) -> Tensor<B, D> {
        let dims = x.dims();
        let c = dims[D - 1];
        let m = dims.iter().product::<usize>() / c;
        let mut bshape = [1usize; D];
        bshape[D - 1] = c;
        let device = x.device();
        let (mean, var) = if B::ad_enabled(&device) {
            let flat = x.clone().reshape([m, c]);
            let mean = flat.clone().mean_dim(0);
            let var = flat.sub(mean.clone()).square().mean_dim(0);
            let mean = mean.reshape([c]);
            let var = var.reshape([c]);
            let rm = self.running_mean.value_sync().to_device(&device);
            let rv = self.running_var.value_sync().to_device(&device);
            self.running_mean.update(
                rm.mul_scalar(1.0 - self.momentum)
                    .add(mean.clone().detach().mul_scalar(self.momentum))
                    .detach(),
            );
            self.running_var.update(
                rv.mul_scalar(1.0 - self.momentum)
                    .add(var.clone().detach().mul_scalar(self.momentum))
                    .detach(),
            );
            (mean, var)
        } else {
            (
                self.running_mean.value().to_device(&device),
                self.running_var.value().to_device(&device),
            )
        };
        let std = var.add_scalar(self.epsilon).sqrt().reshape(bshape);
        x.sub(mean.reshape(bshape))
            .div(std)
            .mul(self.gamma.val().reshape(bshape))
            .add(self.beta.val().reshape(bshape))
    }
}
