//! [`UopBackend`] under autodiff: each fused norm is one node of the graph whose backward step
//! calls the inner backend's backward kernel. The step keeps the operation's inputs (for the
//! EdgeConv norm: two `[points, c]` terms and the indices, not the `[points · k, c]` edges) and
//! the batch statistics; everything else is recomputed in the backward pass.

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::Autodiff;
use burn::tensor::backend::AutodiffBackend;
use burn::tensor::ops::{FloatTensor, IntTensor};

use super::ops::{EdgeInput, NormAct, NormOutput, UopBackend};

/// Backward step of [`UopBackend::norm_act`]; parents: x, γ, β.
#[derive(Debug)]
struct NormActBackward;

/// Inner-backend tensors kept for the backward pass: x, γ, β, mean, var.
type NormState<B> = (
    FloatTensor<B>,
    FloatTensor<B>,
    FloatTensor<B>,
    FloatTensor<B>,
    FloatTensor<B>,
    NormAct,
);

impl<B: UopBackend> Backward<B, 3> for NormActBackward {
    type State = NormState<B>;

    fn backward(self, ops: Ops<Self::State, 3>, grads: &mut Gradients, _: &mut Checkpointer) {
        let (x, gamma, beta, mean, var, p) = ops.state;
        let grad = grads.consume::<B>(&ops.node);
        let g = B::norm_act_backward(x, gamma, beta, mean, var, grad, p);
        let [px, pg, pb] = ops.parents;
        for (parent, value) in [(px, g.x), (pg, g.gamma), (pb, g.beta)] {
            if let Some(node) = parent {
                grads.register::<B>(node.id, value);
            }
        }
    }
}

/// Backward step of [`UopBackend::edge_norm_act`]; parents: neighbour, centre, γ, β.
#[derive(Debug)]
struct EdgeNormActBackward;

/// Inner-backend tensors kept for the backward pass: neighbour, centre, indices, k, γ, β,
/// mean, var.
type EdgeState<B> = (
    FloatTensor<B>,
    FloatTensor<B>,
    IntTensor<B>,
    usize,
    [FloatTensor<B>; 4],
    NormAct,
);

impl<B: UopBackend> Backward<B, 4> for EdgeNormActBackward {
    type State = EdgeState<B>;

    fn backward(self, ops: Ops<Self::State, 4>, grads: &mut Gradients, _: &mut Checkpointer) {
        let (neighbour, centre, idx, k, [gamma, beta, mean, var], p) = ops.state;
        let grad = grads.consume::<B>(&ops.node);
        let input = EdgeInput {
            neighbour,
            centre,
            idx,
            k,
        };
        let g = B::edge_norm_act_backward(input, gamma, beta, mean, var, grad, p);
        let [pn, pc, pg, pb] = ops.parents;
        for (parent, value) in [
            (pn, g.neighbour),
            (pc, g.centre),
            (pg, g.gamma),
            (pb, g.beta),
        ] {
            if let Some(node) = parent {
                grads.register::<B>(node.id, value);
            }
        }
    }
}

/// Backward step of [`UopBackend::max_over_rows`]; parent: x.
#[derive(Debug)]
struct MaxOverRowsBackward;

impl<B: UopBackend> Backward<B, 1> for MaxOverRowsBackward {
    /// The row each output value came from, and the input's rows.
    type State = (IntTensor<B>, usize);

    fn backward(self, ops: Ops<Self::State, 1>, grads: &mut Gradients, _: &mut Checkpointer) {
        let (from, rows) = ops.state;
        let grad = grads.consume::<B>(&ops.node);
        if let [Some(node)] = ops.parents {
            grads.register::<B>(node.id, B::max_over_rows_backward(grad, from, rows));
        }
    }
}

impl<B: UopBackend, C: CheckpointStrategy> UopBackend for Autodiff<B, C> {
    fn max_over_rows(x: FloatTensor<Self>, k: usize) -> FloatTensor<Self> {
        let rows = burn::tensor::TensorMetadata::shape(&x.primitive)[0];
        match MaxOverRowsBackward
            .prepare::<C>([x.node.clone()])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => {
                let (value, from) = B::max_over_rows_with_rows(x.primitive, k);
                prep.finish((from, rows), value)
            }
            OpsKind::UnTracked(prep) => prep.finish(B::max_over_rows(x.primitive, k)),
        }
    }

    fn knn(x: FloatTensor<Self>, k: usize) -> IntTensor<Self> {
        // No gradient flows through the neighbour choice.
        B::knn(x.primitive, k)
    }

    fn norm_act(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        p: NormAct,
    ) -> NormOutput<Self> {
        let prep = NormActBackward
            .prepare::<C>([x.node.clone(), gamma.node.clone(), beta.node.clone()])
            .compute_bound()
            .stateful();
        let out = B::norm_act(
            x.primitive.clone(),
            gamma.primitive.clone(),
            beta.primitive.clone(),
            p,
        );
        let y = match prep {
            OpsKind::Tracked(prep) => prep.finish(
                (
                    x.primitive,
                    gamma.primitive,
                    beta.primitive,
                    out.mean.clone(),
                    out.var.clone(),
                    p,
                ),
                out.y,
            ),
            OpsKind::UnTracked(prep) => prep.finish(out.y),
        };
        NormOutput {
            y,
            mean: Self::from_inner(out.mean),
            var: Self::from_inner(out.var),
        }
    }

    fn edge_norm_act(
        input: EdgeInput<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        p: NormAct,
    ) -> NormOutput<Self> {
        let EdgeInput {
            neighbour,
            centre,
            idx,
            k,
        } = input;
        let prep = EdgeNormActBackward
            .prepare::<C>([
                neighbour.node.clone(),
                centre.node.clone(),
                gamma.node.clone(),
                beta.node.clone(),
            ])
            .compute_bound()
            .stateful();
        let inner = EdgeInput {
            neighbour: neighbour.primitive.clone(),
            centre: centre.primitive.clone(),
            idx: idx.clone(),
            k,
        };
        let out = B::edge_norm_act(inner, gamma.primitive.clone(), beta.primitive.clone(), p);
        let y = match prep {
            OpsKind::Tracked(prep) => prep.finish(
                (
                    neighbour.primitive,
                    centre.primitive,
                    idx,
                    k,
                    [
                        gamma.primitive,
                        beta.primitive,
                        out.mean.clone(),
                        out.var.clone(),
                    ],
                    p,
                ),
                out.y,
            ),
            OpsKind::UnTracked(prep) => prep.finish(out.y),
        };
        NormOutput {
            y,
            mean: Self::from_inner(out.mean),
            var: Self::from_inner(out.var),
        }
    }

    fn affine_act(
        x: FloatTensor<Self>,
        scale: FloatTensor<Self>,
        shift: FloatTensor<Self>,
        slope: f64,
    ) -> FloatTensor<Self> {
        // Inference only: constants, no graph.
        Self::from_inner(B::affine_act(
            x.primitive,
            scale.primitive,
            shift.primitive,
            slope,
        ))
    }

    fn edge_affine_act(
        input: EdgeInput<Self>,
        scale: FloatTensor<Self>,
        shift: FloatTensor<Self>,
        slope: f64,
    ) -> FloatTensor<Self> {
        let inner = EdgeInput {
            neighbour: input.neighbour.primitive,
            centre: input.centre.primitive,
            idx: input.idx,
            k: input.k,
        };
        Self::from_inner(B::edge_affine_act(
            inner,
            scale.primitive,
            shift.primitive,
            slope,
        ))
    }
}
