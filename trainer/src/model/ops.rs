//! The network's few heavy operations as backend operations, so that each backend can run them
//! its best way: kNN selection, and BatchNorm + LeakyReLU fused with the EdgeConv gather.
//!
//! Every method has a default built from burn's tensor operations, which is what CUDA (with
//! burn's kernel fusion) runs; the CPU backend overrides them with one-pass kernels
//! (`flex_ops`), and autodiff wraps them in custom backward steps (`autodiff_ops`) that keep
//! only the small inputs of each fused operation instead of every full-size intermediate.
//!
//! Shapes: `x` of a norm is `[m, c]` (rows, channels); an EdgeConv edge row `r = i·k + j` is
//! point `i`'s `j`-th neighbour, `neighbour[idx[r]] + centre[i]`.

use burn::prelude::*;
use burn::tensor::ops::{FloatTensor, IntTensor};
use burn::tensor::{IndexingUpdateOp, TensorPrimitive};

/// Constants of a fused BatchNorm + LeakyReLU.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NormAct {
    /// Added to the variance before its square root.
    pub epsilon: f64,
    /// LeakyReLU's slope for negative inputs.
    pub slope: f64,
}

/// What a training-mode fused norm returns: the activation and the batch statistics (for the
/// running averages).
#[derive(Debug, Clone)]
pub struct NormOutput<B: Backend> {
    /// `[m, c]`: LeakyReLU(γ · (x − mean) / √(var + ε) + β).
    pub y: FloatTensor<B>,
    /// `[c]`: the batch mean.
    pub mean: FloatTensor<B>,
    /// `[c]`: the biased batch variance (as BatchNorm normalises with).
    pub var: FloatTensor<B>,
}

/// Gradients of a fused norm with respect to its input and its affine parameters.
#[derive(Debug, Clone)]
pub struct NormGrads<B: Backend> {
    /// Same shape as the input.
    pub x: FloatTensor<B>,
    /// `[c]`.
    pub gamma: FloatTensor<B>,
    /// `[c]`.
    pub beta: FloatTensor<B>,
}

/// Gradients of the fused EdgeConv norm.
#[derive(Debug, Clone)]
pub struct EdgeGrads<B: Backend> {
    /// `[points, c]`, scattered back from every edge that gathered the row.
    pub neighbour: FloatTensor<B>,
    /// `[centres, c]`, summed over each centre's `k` edges.
    pub centre: FloatTensor<B>,
    /// `[c]`.
    pub gamma: FloatTensor<B>,
    /// `[c]`.
    pub beta: FloatTensor<B>,
}

/// The inputs of the fused EdgeConv norm.
#[derive(Debug, Clone)]
pub struct EdgeInput<B: Backend> {
    /// `[points, c]`: the neighbour term `x·W_a` of every point.
    pub neighbour: FloatTensor<B>,
    /// `[centres, c]`: the centre term `x·(W_b − W_a)` of every point (the centres are the
    /// points in an EdgeConv; `seg1` uses clouds as centres, see `ConvBn::forward_global_local`).
    pub centre: FloatTensor<B>,
    /// `[centres · k]`: the row of `neighbour` each edge gathers.
    pub idx: IntTensor<B>,
    /// Neighbours per point.
    pub k: usize,
}

impl<B: Backend> EdgeInput<B> {
    /// The edge pre-activations `[centres · k, c]`, materialised.
    pub fn edges(&self) -> Tensor<B, 2> {
        let centre = float2::<B>(self.centre.clone());
        let [p, c] = centre.dims();
        let k = self.k;
        let gathered =
            float2::<B>(self.neighbour.clone()).select(0, Tensor::from_primitive(self.idx.clone()));
        let centre: Tensor<B, 3> = centre.unsqueeze_dim(1);
        (gathered.reshape([p, k, c]) + centre.expand([p, k, c])).reshape([p * k, c])
    }
}

pub(crate) fn float<B: Backend, const D: usize>(t: FloatTensor<B>) -> Tensor<B, D> {
    Tensor::from_primitive(TensorPrimitive::Float(t))
}

fn float2<B: Backend>(t: FloatTensor<B>) -> Tensor<B, 2> {
    float(t)
}

pub(crate) fn prim<B: Backend, const D: usize>(t: Tensor<B, D>) -> FloatTensor<B> {
    t.into_primitive().tensor()
}

/// The backend operations UOP-Net needs beyond burn's; see the module docs.
pub trait UopBackend: Backend {
    /// Each point's `k` nearest neighbours (squared Euclidean distance in feature space, the
    /// point itself included), as indices into the flattened `[b·n]` points, `[b·n·k]`, point
    /// after point. `x` is `[b, n, c]`; `k ≤ n`. The order within a point's `k` is unspecified.
    fn knn(x: FloatTensor<Self>, k: usize) -> IntTensor<Self> {
        knn_tensor::<Self>(float(x), k)
    }

    /// Training-mode BatchNorm (batch statistics over the rows) and LeakyReLU, `x` `[m, c]`.
    fn norm_act(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        p: NormAct,
    ) -> NormOutput<Self> {
        norm_act_tensor(float(x), gamma, beta, p)
    }

    /// The gradients of [`UopBackend::norm_act`] given the gradient of its output.
    #[allow(clippy::too_many_arguments)]
    fn norm_act_backward(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        mean: FloatTensor<Self>,
        var: FloatTensor<Self>,
        grad: FloatTensor<Self>,
        p: NormAct,
    ) -> NormGrads<Self> {
        norm_act_backward_tensor(float(x), gamma, beta, mean, var, float(grad), p)
    }

    /// The first layer of an EdgeConv, fused: gather the neighbour term, add the centre term,
    /// BatchNorm (batch statistics) and LeakyReLU; `[points · k, c]`.
    fn edge_norm_act(
        input: EdgeInput<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        p: NormAct,
    ) -> NormOutput<Self> {
        norm_act_tensor(input.edges(), gamma, beta, p)
    }

    /// The gradients of [`UopBackend::edge_norm_act`].
    #[allow(clippy::too_many_arguments)]
    fn edge_norm_act_backward(
        input: EdgeInput<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        mean: FloatTensor<Self>,
        var: FloatTensor<Self>,
        grad: FloatTensor<Self>,
        p: NormAct,
    ) -> EdgeGrads<Self> {
        edge_norm_act_backward_tensor(input, gamma, beta, mean, var, grad, p)
    }

    /// The maximum over each group of `k` consecutive rows: `x` `[groups · k, c]` →
    /// `[groups, c]` (an EdgeConv's max over each point's neighbours, a max-pool over points).
    fn max_over_rows(x: FloatTensor<Self>, k: usize) -> FloatTensor<Self> {
        max_over_rows_tensor::<Self>(float(x), k)
    }

    /// [`UopBackend::max_over_rows`] and, for every output value, the row of `x` it came from
    /// (the first of equal values), `[groups · c]` row after row.
    fn max_over_rows_with_rows(
        x: FloatTensor<Self>,
        k: usize,
    ) -> (FloatTensor<Self>, IntTensor<Self>) {
        max_over_rows_with_rows_tensor::<Self>(float(x), k)
    }

    /// The gradient of [`UopBackend::max_over_rows`]: `grad` `[groups, c]` back to the rows
    /// its values came from (`from`, as [`UopBackend::max_over_rows_with_rows`] gives), zero
    /// elsewhere; `[rows, c]`.
    fn max_over_rows_backward(
        grad: FloatTensor<Self>,
        from: IntTensor<Self>,
        rows: usize,
    ) -> FloatTensor<Self> {
        max_over_rows_backward_tensor::<Self>(float(grad), from, rows)
    }

    /// Inference-mode BatchNorm folded into a per-channel affine, and LeakyReLU:
    /// `LeakyReLU(x · scale + shift)`, `x` `[m, c]`.
    fn affine_act(
        x: FloatTensor<Self>,
        scale: FloatTensor<Self>,
        shift: FloatTensor<Self>,
        slope: f64,
    ) -> FloatTensor<Self> {
        affine_act_tensor::<Self>(float(x), float(scale), float(shift), slope)
    }

    /// [`UopBackend::affine_act`] on the edge pre-activations of `input`.
    fn edge_affine_act(
        input: EdgeInput<Self>,
        scale: FloatTensor<Self>,
        shift: FloatTensor<Self>,
        slope: f64,
    ) -> FloatTensor<Self> {
        affine_act_tensor::<Self>(input.edges(), float(scale), float(shift), slope)
    }
}

pub(crate) fn knn_tensor<B: Backend>(x: Tensor<B, 3>, k: usize) -> IntTensor<B> {
    let [b, n, _] = x.dims();
    let device = x.device();
    let neg_dist = neg_sq_dist(x);
    let idx = if k < n {
        neg_dist.argtopk(k, 2)
    } else {
        neg_dist.sort_descending_with_indices(2).1
    };
    let offsets = Tensor::<B, 1, Int>::arange(0..b as i64, &device)
        .mul_scalar(n as i64)
        .reshape([b, 1, 1]);
    (idx + offsets).reshape([b * n * k]).into_primitive()
}

pub(crate) fn max_over_rows_tensor<B: Backend>(x: Tensor<B, 2>, k: usize) -> FloatTensor<B> {
    let [rows, c] = x.dims();
    prim(
        x.reshape([rows / k, k, c])
            .max_dim(1)
            .reshape([rows / k, c]),
    )
}

pub(crate) fn max_over_rows_with_rows_tensor<B: Backend>(
    x: Tensor<B, 2>,
    k: usize,
) -> (FloatTensor<B>, IntTensor<B>) {
    let [rows, c] = x.dims();
    let groups = rows / k;
    let device = x.device();
    let (value, at) = x.reshape([groups, k, c]).max_dim_with_indices(1);
    let first =
        Tensor::<B, 1, Int>::arange_step(0..rows as i64, k, &device).reshape([groups, 1, 1]);
    (
        prim(value.reshape([groups, c])),
        (at + first).reshape([groups * c]).into_primitive(),
    )
}

pub(crate) fn max_over_rows_backward_tensor<B: Backend>(
    grad: Tensor<B, 2>,
    from: IntTensor<B>,
    rows: usize,
) -> FloatTensor<B> {
    let [groups, c] = grad.dims();
    let device = grad.device();
    let from: Tensor<B, 1, Int> = Tensor::from_primitive(from);
    let channel = Tensor::<B, 1, Int>::arange(0..c as i64, &device)
        .reshape([1, c])
        .expand([groups, c])
        .reshape([groups * c]);
    let flat = from.mul_scalar(c as i64) + channel;
    prim(
        Tensor::<B, 1>::zeros([rows * c], &device)
            .select_assign(0, flat, grad.reshape([groups * c]), IndexingUpdateOp::Add)
            .reshape([rows, c]),
    )
}

pub(crate) fn edge_norm_act_backward_tensor<B: Backend>(
    input: EdgeInput<B>,
    gamma: FloatTensor<B>,
    beta: FloatTensor<B>,
    mean: FloatTensor<B>,
    var: FloatTensor<B>,
    grad: FloatTensor<B>,
    p: NormAct,
) -> EdgeGrads<B> {
    let [points, c] = float2::<B>(input.neighbour.clone()).dims();
    let centres = float2::<B>(input.centre.clone()).dims()[0];
    let k = input.k;
    let g = norm_act_backward_tensor(input.edges(), gamma, beta, mean, var, float(grad), p);
    let dz: Tensor<B, 2> = float(g.x);
    let centre = dz
        .clone()
        .reshape([centres, k, c])
        .sum_dim(1)
        .reshape([centres, c]);
    let neighbour = Tensor::<B, 2>::zeros([points, c], &dz.device()).select_assign(
        0,
        Tensor::from_primitive(input.idx),
        dz,
        IndexingUpdateOp::Add,
    );
    EdgeGrads {
        neighbour: prim(neighbour),
        centre: prim(centre),
        gamma: g.gamma,
        beta: g.beta,
    }
}

/// `−‖x_i − x_j‖²` for every pair of points of each cloud, `[b, n, n]`, computed as the
/// reference does (`2·x_i·x_j − ‖x_i‖² − ‖x_j‖²`).
pub fn neg_sq_dist<B: Backend>(x: Tensor<B, 3>) -> Tensor<B, 3> {
    let sq = x.clone().square().sum_dim(2);
    let inner = x.clone().matmul(x.swap_dims(1, 2));
    inner.mul_scalar(2.0) - sq.clone() - sq.swap_dims(1, 2)
}

pub(crate) fn affine_act_tensor<B: Backend>(
    x: Tensor<B, 2>,
    scale: Tensor<B, 1>,
    shift: Tensor<B, 1>,
    slope: f64,
) -> FloatTensor<B> {
    let c = scale.dims()[0];
    let y = x * scale.reshape([1, c]) + shift.reshape([1, c]);
    prim(burn::tensor::activation::leaky_relu(y, slope))
}

pub(crate) fn norm_act_tensor<B: Backend>(
    x: Tensor<B, 2>,
    gamma: FloatTensor<B>,
    beta: FloatTensor<B>,
    p: NormAct,
) -> NormOutput<B> {
    let c = x.dims()[1];
    let mean = x.clone().mean_dim(0);
    let var = (x.clone() - mean.clone()).square().mean_dim(0);
    let scale = float::<B, 1>(gamma).reshape([1, c]) / var.clone().add_scalar(p.epsilon).sqrt();
    let shift = float::<B, 1>(beta).reshape([1, c]) - mean.clone() * scale.clone();
    let y = affine_act_tensor(x, scale.reshape([c]), shift.reshape([c]), p.slope);
    NormOutput {
        y,
        mean: prim(mean.reshape([c])),
        var: prim(var.reshape([c])),
    }
}

pub(crate) fn norm_act_backward_tensor<B: Backend>(
    x: Tensor<B, 2>,
    gamma: FloatTensor<B>,
    beta: FloatTensor<B>,
    mean: FloatTensor<B>,
    var: FloatTensor<B>,
    grad: Tensor<B, 2>,
    p: NormAct,
) -> NormGrads<B> {
    let [m, c] = x.dims();
    let gamma = float::<B, 1>(gamma).reshape([1, c]);
    let beta = float::<B, 1>(beta).reshape([1, c]);
    let inv_std = float::<B, 1>(var)
        .add_scalar(p.epsilon)
        .sqrt()
        .recip()
        .reshape([1, c]);
    let xhat = (x - float::<B, 1>(mean).reshape([1, c])) * inv_std.clone();
    let pre = xhat.clone() * gamma.clone() + beta;
    // d LeakyReLU: 1 where the input was positive, the slope elsewhere.
    let dact = pre
        .greater_elem(0.0)
        .float()
        .mul_scalar(1.0 - p.slope)
        .add_scalar(p.slope);
    let gp = grad * dact;
    let dbeta = gp.clone().sum_dim(0);
    let dgamma = (gp.clone() * xhat.clone()).sum_dim(0);
    let dx = (gp.mul_scalar(m as f64) - dbeta.clone() - xhat * dgamma.clone())
        * (gamma * inv_std).div_scalar(m as f64);
    NormGrads {
        x: prim(dx),
        gamma: prim(dgamma.reshape([c])),
        beta: prim(dbeta.reshape([c])),
    }
}

#[cfg(feature = "cuda")]
impl UopBackend for crate::CudaBackend {}
