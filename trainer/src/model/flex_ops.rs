//! The CPU backend's versions of [`UopBackend`]'s operations: one pass for the statistics, one
//! for the output, rayon over blocks of rows, no full-size temporaries besides the output.
//! Statistics accumulate in f64 (sum and sum of squares), which is exact enough for f32 data
//! and needs a single pass.

use burn::backend::flex::{Flex, FlexTensor};
use burn::prelude::*;
use burn::tensor::ops::{FloatTensor, IntTensor};
use burn::tensor::{DType, TensorData, TensorMetadata};
use rayon::prelude::*;

use super::ops::{
    self, edge_norm_act_backward_tensor, float, knn_tensor, max_over_rows_tensor, prim, EdgeGrads,
    EdgeInput, NormAct, NormGrads, NormOutput, UopBackend,
};

/// Rows per rayon task: large enough that the per-task channel vectors cost nothing.
const BLOCK_ROWS: usize = 2048;

/// Points whose neighbours one kNN task finds: a `[KNN_ROWS, n]` block of distances (2 MB at
/// n = 2048) stays in cache while it is searched.
const KNN_ROWS: usize = 256;

fn f32_data(t: &FlexTensor) -> Option<FlexTensor> {
    (t.dtype() == DType::F32).then(|| t.to_contiguous())
}

fn slice(t: &FlexTensor) -> &[f32] {
    t.as_slice::<f32>().expect("contiguous f32 tensor")
}

fn tensor(values: Vec<f32>, shape: Vec<usize>) -> FlexTensor {
    FlexTensor::from_data(TensorData::new(values, shape))
}

fn indices(t: &IntTensor<Flex>) -> Vec<usize> {
    let t = t.to_contiguous();
    match t.dtype() {
        DType::I64 => t
            .as_slice::<i64>()
            .unwrap_or(&[])
            .iter()
            .map(|&v| v as usize)
            .collect(),
        DType::I32 => t
            .as_slice::<i32>()
            .unwrap_or(&[])
            .iter()
            .map(|&v| v as usize)
            .collect(),
        other => {
            let data = t.into_data().convert::<i64>();
            let v: Vec<i64> = data
                .to_vec()
                .unwrap_or_else(|e| panic!("indices {other:?}: {e:?}"));
            v.into_iter().map(|i| i as usize).collect()
        }
    }
}

/// Per-channel (sum, sum of squares) of the rows `row(0..rows)`, each `c` wide.
fn stats<'a, F>(rows: usize, c: usize, row: F) -> (Vec<f64>, Vec<f64>)
where
    F: Fn(usize, &mut [f32]) + Sync + 'a,
{
    let blocks = rows.div_ceil(BLOCK_ROWS);
    (0..blocks)
        .into_par_iter()
        .map(|bi| {
            let mut s = vec![0f64; c];
            let mut q = vec![0f64; c];
            let mut buf = vec![0f32; c];
            for r in bi * BLOCK_ROWS..((bi + 1) * BLOCK_ROWS).min(rows) {
                row(r, &mut buf);
                for ((s, q), &v) in s.iter_mut().zip(q.iter_mut()).zip(&buf) {
                    let v = f64::from(v);
                    *s += v;
                    *q += v * v;
                }
            }
            (s, q)
        })
        .reduce(
            || (vec![0f64; c], vec![0f64; c]),
            |(mut s1, mut q1), (s2, q2)| {
                s1.iter_mut().zip(&s2).for_each(|(a, b)| *a += b);
                q1.iter_mut().zip(&q2).for_each(|(a, b)| *a += b);
                (s1, q1)
            },
        )
}

/// Mean and biased variance from sums over `m` rows.
fn moments(sum: &[f64], sumsq: &[f64], m: usize) -> (Vec<f32>, Vec<f32>) {
    let m = m.max(1) as f64;
    sum.iter()
        .zip(sumsq)
        .map(|(s, q)| {
            let mean = s / m;
            ((mean) as f32, (q / m - mean * mean).max(0.0) as f32)
        })
        .unzip()
}

/// `(scale, shift)` of `γ (x − μ) / √(σ² + ε) + β`.
fn affine(
    gamma: &[f32],
    beta: &[f32],
    mean: &[f32],
    var: &[f32],
    eps: f64,
) -> (Vec<f32>, Vec<f32>) {
    gamma
        .iter()
        .zip(beta)
        .zip(mean.iter().zip(var))
        .map(|((g, b), (m, v))| {
            let s = f64::from(*g) / (f64::from(*v) + eps).sqrt();
            (s as f32, (f64::from(*b) - f64::from(*m) * s) as f32)
        })
        .unzip()
}

/// `out[r] = LeakyReLU(row(r) · scale + shift)` for every row.
fn write_affine_act<F>(rows: usize, scale: &[f32], shift: &[f32], slope: f32, row: F) -> Vec<f32>
where
    F: Fn(usize, &mut [f32]) + Sync,
{
    let c = scale.len();
    let mut out = vec![0f32; rows * c];
    out.par_chunks_mut(BLOCK_ROWS * c)
        .enumerate()
        .for_each(|(bi, block)| {
            for (ri, o) in block.chunks_exact_mut(c).enumerate() {
                row(bi * BLOCK_ROWS + ri, o);
                affine_act_row(o, scale, shift, slope);
            }
        });
    out
}

/// The maximum over each group of `k` rows of `x` `[rows, c]`, and with `rows_wanted` the row
/// each value came from (the first of equal values; NaN wins, as in burn's max).
fn group_max(
    x: &[f32],
    rows: usize,
    c: usize,
    k: usize,
    rows_wanted: bool,
) -> (Vec<f32>, Vec<u32>) {
    let groups = rows / k;
    let per_task = (BLOCK_ROWS / k).max(1);
    let mut out = vec![0f32; groups * c];
    let mut from = vec![0u32; if rows_wanted { groups * c } else { 0 }];
    let task = |bi: usize, block: &mut [f32], from: &mut [u32]| {
        for (gi, o) in block.chunks_exact_mut(c).enumerate() {
            let g = bi * per_task + gi;
            o.copy_from_slice(&x[g * k * c..g * k * c + c]);
            if rows_wanted {
                max_rows_tracked(x, g, k, c, o, &mut from[gi * c..gi * c + c]);
            } else {
                for j in 1..k {
                    max_row(o, &x[(g * k + j) * c..(g * k + j + 1) * c]);
                }
            }
        }
    };
    if rows_wanted {
        out.par_chunks_mut(per_task * c)
            .zip(from.par_chunks_mut(per_task * c))
            .enumerate()
            .for_each(|(bi, (block, from))| task(bi, block, from));
    } else {
        out.par_chunks_mut(per_task * c)
            .enumerate()
            .for_each(|(bi, block)| task(bi, block, &mut []));
    }
    (out, from)
}

#[multiversion::multiversion(targets("x86_64+avx512f", "x86_64+avx2"))]
fn max_row(o: &mut [f32], r: &[f32]) {
    for (o, &v) in o.iter_mut().zip(r) {
        *o = if v > *o || v.is_nan() { v } else { *o };
    }
}

/// The max of group `g` into `o` (holding its first row), with each value's row into `from`.
#[inline]
fn max_rows_tracked(x: &[f32], g: usize, k: usize, c: usize, o: &mut [f32], from: &mut [u32]) {
    from.iter_mut().for_each(|f| *f = (g * k) as u32);
    for j in 1..k {
        let row = (g * k + j) as u32;
        let r = &x[(g * k + j) * c..(g * k + j + 1) * c];
        for ((o, f), &v) in o.iter_mut().zip(from.iter_mut()).zip(r) {
            // Once NaN is held nothing replaces it (`v > NaN` is false, and NaN is not taken
            // twice), as burn keeps its first NaN.
            if v > *o || (v.is_nan() && !o.is_nan()) {
                *o = v;
                *f = row;
            }
        }
    }
}

/// `v = LeakyReLU(v · scale + shift)` in place. Its own function, with `slope` by value, so
/// that it compiles to vector selects: inlined into the closure above it was a scalar loop
/// with a branch on every value's sign (a coin toss, mispredicted half the time) and `slope`
/// re-read from memory, a third of `uop predict`'s CPU time. Rust never fuses the multiply
/// and the add, so every target gives the same bits.
#[multiversion::multiversion(targets("x86_64+avx512f", "x86_64+avx2"))]
fn affine_act_row(v: &mut [f32], scale: &[f32], shift: &[f32], slope: f32) {
    for ((v, s), t) in v.iter_mut().zip(scale).zip(shift) {
        let y = *v * s + t;
        *v = y * if y > 0.0 { 1.0 } else { slope };
    }
}

/// An edge row: `neighbour[idx[r]] + centre[r / k]`.
fn edge_row<'a>(
    nbr: &'a [f32],
    centre: &'a [f32],
    idx: &'a [usize],
    k: usize,
    c: usize,
) -> impl Fn(usize, &mut [f32]) + Sync + 'a {
    move |r, out| {
        let a = &nbr[idx[r] * c..idx[r] * c + c];
        let b = &centre[(r / k) * c..(r / k) * c + c];
        for ((o, x), y) in out.iter_mut().zip(a).zip(b) {
            *o = x + y;
        }
    }
}

/// The inputs of an edge operation, contiguous, with the indices on the host.
struct Edges {
    nbr: FlexTensor,
    centre: FlexTensor,
    idx: Vec<usize>,
    k: usize,
    c: usize,
}

impl Edges {
    fn new(input: &EdgeInput<Flex>) -> Self {
        Edges {
            nbr: input.neighbour.to_contiguous(),
            centre: input.centre.to_contiguous(),
            idx: indices(&input.idx),
            k: input.k,
            c: shape2(&input.neighbour)[1],
        }
    }

    /// Edge rows (centres × k).
    fn rows(&self) -> usize {
        self.idx.len()
    }

    fn row(&self) -> impl Fn(usize, &mut [f32]) + Sync + '_ {
        edge_row(
            slice(&self.nbr),
            slice(&self.centre),
            &self.idx,
            self.k,
            self.c,
        )
    }
}

fn plain_row(x: &[f32], c: usize) -> impl Fn(usize, &mut [f32]) + Sync + '_ {
    move |r, out| out.copy_from_slice(&x[r * c..r * c + c])
}

fn norm_forward<F>(
    rows: usize,
    c: usize,
    gamma: &[f32],
    beta: &[f32],
    p: NormAct,
    row: F,
) -> NormOutput<Flex>
where
    F: Fn(usize, &mut [f32]) + Sync,
{
    let (s, q) = stats(rows, c, &row);
    let (mean, var) = moments(&s, &q, rows);
    let (scale, shift) = affine(gamma, beta, &mean, &var, p.epsilon);
    let y = write_affine_act(rows, &scale, &shift, p.slope as f32, row);
    NormOutput {
        y: tensor(y, vec![rows, c]),
        mean: tensor(mean, vec![c]),
        var: tensor(var, vec![c]),
    }
}

/// What the backward pass of a norm needs per channel, and the input gradient of one row.
struct NormBackward {
    gamma: Vec<f32>,
    mean: Vec<f32>,
    inv_std: Vec<f32>,
    /// The forward pass's affine, so the LeakyReLU's side is decided exactly as it was there.
    scale: Vec<f32>,
    shift: Vec<f32>,
    slope: f32,
    /// Σ over rows of the gradient before the LeakyReLU, and of it times x̂.
    sum_g: Vec<f32>,
    sum_gx: Vec<f32>,
    rows: f32,
}

impl NormBackward {
    fn new(
        gamma: &FlexTensor,
        beta: &FlexTensor,
        mean: &FlexTensor,
        var: &FlexTensor,
        p: NormAct,
    ) -> Self {
        let g = gamma.to_contiguous();
        let b = beta.to_contiguous();
        let m = mean.to_contiguous();
        let v = var.to_contiguous();
        let (scale, shift) = affine(slice(&g), slice(&b), slice(&m), slice(&v), p.epsilon);
        NormBackward {
            gamma: slice(&g).to_vec(),
            mean: slice(&m).to_vec(),
            scale,
            shift,
            inv_std: slice(&v)
                .iter()
                .map(|v| (1.0 / (f64::from(*v) + p.epsilon).sqrt()) as f32)
                .collect(),
            slope: p.slope as f32,
            sum_g: Vec::new(),
            sum_gx: Vec::new(),
            rows: 0.0,
        }
    }

    /// Writes x̂ into `x` and the gradient before the activation into `g`.
    #[inline]
    fn pre(&self, x: &mut [f32], g: &mut [f32]) {
        for j in 0..x.len() {
            let pre = x[j] * self.scale[j] + self.shift[j];
            g[j] *= if pre <= 0.0 { self.slope } else { 1.0 };
            x[j] = (x[j] - self.mean[j]) * self.inv_std[j];
        }
    }

    /// Accumulates the two channel sums over `rows` rows.
    fn reduce<F>(&mut self, rows: usize, grad: &[f32], row: &F)
    where
        F: Fn(usize, &mut [f32]) + Sync,
    {
        let c = self.gamma.len();
        let this = &*self;
        let (s, q) = (0..rows.div_ceil(BLOCK_ROWS))
            .into_par_iter()
            .map(|bi| {
                let mut s = vec![0f64; c];
                let mut q = vec![0f64; c];
                let (mut x, mut g) = (vec![0f32; c], vec![0f32; c]);
                for r in bi * BLOCK_ROWS..((bi + 1) * BLOCK_ROWS).min(rows) {
                    row(r, &mut x);
                    g.copy_from_slice(&grad[r * c..r * c + c]);
                    this.pre(&mut x, &mut g);
                    for j in 0..c {
                        s[j] += f64::from(g[j]);
                        q[j] += f64::from(g[j] * x[j]);
                    }
                }
                (s, q)
            })
            .reduce(
                || (vec![0f64; c], vec![0f64; c]),
                |(mut s1, mut q1), (s2, q2)| {
                    s1.iter_mut().zip(&s2).for_each(|(a, b)| *a += b);
                    q1.iter_mut().zip(&q2).for_each(|(a, b)| *a += b);
                    (s1, q1)
                },
            );
        self.sum_g = s.iter().map(|v| *v as f32).collect();
        self.sum_gx = q.iter().map(|v| *v as f32).collect();
        self.rows = rows as f32;
    }

    /// The input gradient of one row, in place of `g` (with `x` its input row).
    #[inline]
    fn input_grad(&self, x: &mut [f32], g: &mut [f32]) {
        self.pre(x, g);
        let inv_m = 1.0 / self.rows;
        for j in 0..x.len() {
            let a = self.gamma[j] * self.inv_std[j];
            g[j] = a * (g[j] - self.sum_g[j] * inv_m - x[j] * self.sum_gx[j] * inv_m);
        }
    }

    fn param_grads(&self) -> (FlexTensor, FlexTensor) {
        let c = self.gamma.len();
        (
            tensor(self.sum_gx.clone(), vec![c]),
            tensor(self.sum_g.clone(), vec![c]),
        )
    }
}

impl UopBackend for Flex {
    fn knn(x: FloatTensor<Self>, k: usize) -> IntTensor<Self> {
        let x: Tensor<Flex, 3> = float(x);
        let [b, n, c] = x.dims();
        let sq = x.clone().square().sum_dim(2);
        let Some(sq) = f32_data(&prim(sq)).filter(|_| x.dtype() == DType::F32) else {
            return knn_tensor(x, k);
        };
        let sq = slice(&sq);
        // The `[b, n, n]` distances a block of rows at a time, never all at once: at a batch
        // of 8 × 2048 points they were 134 MB per tensor, four tensors per kNN, each written
        // once and read once (a fifth of a training step, mostly zeroing fresh memory). The
        // arithmetic is the reference's, in its order: `(2 x_i·x_j − ‖x_i‖²) − ‖x_j‖²`.
        let mut out = vec![0i64; b * n * k];
        out.par_chunks_mut(n * k)
            .enumerate()
            .for_each(|(cloud, dst)| {
                let all: Tensor<Flex, 2> = x.clone().narrow(0, cloud, 1).reshape([n, c]);
                let sq = &sq[cloud * n..(cloud + 1) * n];
                let base = (cloud * n) as i64;
                dst.par_chunks_mut(KNN_ROWS * k)
                    .enumerate()
                    .for_each(|(block, dst)| {
                        let r0 = block * KNN_ROWS;
                        let r1 = (r0 + KNN_ROWS).min(n);
                        let inner = all
                            .clone()
                            .narrow(0, r0, r1 - r0)
                            .matmul(all.clone().transpose());
                        let inner = f32_data(&prim(inner)).expect("an f32 product of f32 tensors");
                        let inner = slice(&inner);
                        let mut neg = vec![0f32; n];
                        let (mut best, mut keys) = (Vec::with_capacity(k), Vec::with_capacity(n));
                        let mut sel = Vec::with_capacity(n);
                        for (i, dst) in (r0..r1).zip(dst.chunks_exact_mut(k)) {
                            let row = &inner[(i - r0) * n..(i - r0 + 1) * n];
                            neg_sq_dist_row(&mut neg, row, sq[i], sq);
                            nearest(&neg, k, &mut best, &mut keys, &mut sel);
                            for (o, &j) in dst.iter_mut().zip(best.iter()) {
                                *o = base + i64::from(j);
                            }
                        }
                    });
            });
        Tensor::<Flex, 1, Int>::from_data(TensorData::new(out, [b * n * k]), &Default::default())
            .into_primitive()
    }

    fn norm_act(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        p: NormAct,
    ) -> NormOutput<Self> {
        let [rows, c] = shape2(&x);
        let (x, g, b) = (
            x.to_contiguous(),
            gamma.to_contiguous(),
            beta.to_contiguous(),
        );
        norm_forward(rows, c, slice(&g), slice(&b), p, plain_row(slice(&x), c))
    }

    fn norm_act_backward(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        mean: FloatTensor<Self>,
        var: FloatTensor<Self>,
        grad: FloatTensor<Self>,
        p: NormAct,
    ) -> NormGrads<Self> {
        let [rows, c] = shape2(&x);
        let (x, grad) = (x.to_contiguous(), grad.to_contiguous());
        let (xs, gs) = (slice(&x), slice(&grad));
        let mut nb = NormBackward::new(&gamma, &beta, &mean, &var, p);
        let row = plain_row(xs, c);
        nb.reduce(rows, gs, &row);
        let mut dx = gs.to_vec();
        dx.par_chunks_mut(BLOCK_ROWS * c)
            .enumerate()
            .for_each(|(bi, block)| {
                let mut xr = vec![0f32; c];
                for (ri, g) in block.chunks_exact_mut(c).enumerate() {
                    row(bi * BLOCK_ROWS + ri, &mut xr);
                    nb.input_grad(&mut xr, g);
                }
            });
        let (dgamma, dbeta) = nb.param_grads();
        NormGrads {
            x: tensor(dx, vec![rows, c]),
            gamma: dgamma,
            beta: dbeta,
        }
    }

    fn edge_norm_act(
        input: EdgeInput<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        p: NormAct,
    ) -> NormOutput<Self> {
        let e = Edges::new(&input);
        let (g, b) = (gamma.to_contiguous(), beta.to_contiguous());
        norm_forward(e.rows(), e.c, slice(&g), slice(&b), p, e.row())
    }

    fn edge_norm_act_backward(
        input: EdgeInput<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        mean: FloatTensor<Self>,
        var: FloatTensor<Self>,
        grad: FloatTensor<Self>,
        p: NormAct,
    ) -> EdgeGrads<Self> {
        if grad.dtype() != DType::F32 {
            return edge_norm_act_backward_tensor(input, gamma, beta, mean, var, grad, p);
        }
        let [points, c] = shape2(&input.neighbour);
        let centres = shape2(&input.centre)[0];
        let e = Edges::new(&input);
        let (k, idx, row) = (e.k, &e.idx, e.row());
        let grad = grad.to_contiguous();
        let gs = slice(&grad);
        let mut nb = NormBackward::new(&gamma, &beta, &mean, &var, p);
        nb.reduce(idx.len(), gs, &row);
        // The centre gradient is a sum over a point's own k rows (disjoint per point); the
        // neighbour gradient scatters anywhere in the cloud, so each task adds into its own
        // buffer and the buffers are summed.
        let tasks = rayon::current_num_threads().max(1);
        let per_task = centres.div_ceil(tasks).max(1);
        let mut dcentre = vec![0f32; centres * c];
        let partial: Vec<Vec<f32>> = dcentre
            .par_chunks_mut(per_task * c)
            .enumerate()
            .map(|(t, dc)| {
                let mut dn = vec![0f32; points * c];
                let (mut xr, mut g) = (vec![0f32; c], vec![0f32; c]);
                for (pi, dc_row) in dc.chunks_exact_mut(c).enumerate() {
                    let i = t * per_task + pi;
                    for r in i * k..(i + 1) * k {
                        row(r, &mut xr);
                        g.copy_from_slice(&gs[r * c..r * c + c]);
                        nb.input_grad(&mut xr, &mut g);
                        let dst = &mut dn[idx[r] * c..idx[r] * c + c];
                        for j in 0..c {
                            dc_row[j] += g[j];
                            dst[j] += g[j];
                        }
                    }
                }
                dn
            })
            .collect();
        let mut dnbr = vec![0f32; points * c];
        dnbr.par_chunks_mut(BLOCK_ROWS * c)
            .enumerate()
            .for_each(|(bi, out)| {
                let (off, len) = (bi * BLOCK_ROWS * c, out.len());
                for part in &partial {
                    for (o, v) in out.iter_mut().zip(&part[off..off + len]) {
                        *o += v;
                    }
                }
            });
        let (dgamma, dbeta) = nb.param_grads();
        EdgeGrads {
            neighbour: tensor(dnbr, vec![points, c]),
            centre: tensor(dcentre, vec![centres, c]),
            gamma: dgamma,
            beta: dbeta,
        }
    }

    fn max_over_rows(x: FloatTensor<Self>, k: usize) -> FloatTensor<Self> {
        let [rows, c] = shape2(&x);
        let Some(x) = f32_data(&x) else {
            return max_over_rows_tensor::<Self>(float(x), k);
        };
        let (out, _) = group_max(slice(&x), rows, c, k, false);
        tensor(out, vec![rows / k, c])
    }

    fn max_over_rows_with_rows(
        x: FloatTensor<Self>,
        k: usize,
    ) -> (FloatTensor<Self>, IntTensor<Self>) {
        let [rows, c] = shape2(&x);
        let Some(x) = f32_data(&x) else {
            return ops::max_over_rows_with_rows_tensor::<Self>(float(x), k);
        };
        let (out, from) = group_max(slice(&x), rows, c, k, true);
        let from: Vec<i64> = from.into_iter().map(i64::from).collect();
        (
            tensor(out, vec![rows / k, c]),
            Tensor::<Flex, 1, Int>::from_data(
                TensorData::new(from, [rows / k * c]),
                &Default::default(),
            )
            .into_primitive(),
        )
    }

    fn max_over_rows_backward(
        grad: FloatTensor<Self>,
        from: IntTensor<Self>,
        rows: usize,
    ) -> FloatTensor<Self> {
        let [groups, c] = shape2(&grad);
        let Some(g) = f32_data(&grad) else {
            return ops::max_over_rows_backward_tensor::<Self>(float(grad), from, rows);
        };
        let (g, from) = (slice(&g), indices(&from));
        let k = rows / groups.max(1);
        let mut out = vec![0f32; rows * c];
        // Each group's rows are its own, so the groups write disjoint blocks.
        let per_task = (BLOCK_ROWS / k).max(1);
        out.par_chunks_mut(per_task * k * c)
            .enumerate()
            .for_each(|(bi, block)| {
                let first = bi * per_task;
                let groups_here = block.len() / (k * c);
                for gi in first..first + groups_here {
                    for ch in 0..c {
                        let r = from[gi * c + ch] - first * k;
                        block[r * c + ch] += g[gi * c + ch];
                    }
                }
            });
        tensor(out, vec![rows, c])
    }

    fn affine_act(
        x: FloatTensor<Self>,
        scale: FloatTensor<Self>,
        shift: FloatTensor<Self>,
        slope: f64,
    ) -> FloatTensor<Self> {
        let [rows, c] = shape2(&x);
        let (x, s, t) = (
            x.to_contiguous(),
            scale.to_contiguous(),
            shift.to_contiguous(),
        );
        let y = write_affine_act(
            rows,
            slice(&s),
            slice(&t),
            slope as f32,
            plain_row(slice(&x), c),
        );
        tensor(y, vec![rows, c])
    }

    fn edge_affine_act(
        input: EdgeInput<Self>,
        scale: FloatTensor<Self>,
        shift: FloatTensor<Self>,
        slope: f64,
    ) -> FloatTensor<Self> {
        let e = Edges::new(&input);
        let (s, t) = (scale.to_contiguous(), shift.to_contiguous());
        let y = write_affine_act(e.rows(), slice(&s), slice(&t), slope as f32, e.row());
        tensor(y, vec![e.rows(), e.c])
    }
}

/// `neg[j] = (2 inner[j] − sq_i) − sq[j]`, the reference's negative squared distance.
#[multiversion::multiversion(targets("x86_64+avx512f", "x86_64+avx2"))]
fn neg_sq_dist_row(neg: &mut [f32], inner: &[f32], sq_i: f32, sq: &[f32]) {
    for ((d, &p), &s) in neg.iter_mut().zip(inner).zip(sq) {
        *d = (p * 2.0 - sq_i) - s;
    }
}

/// The indices of the `k` largest of `neg_dist` (the nearest points) into `best`, in index
/// order; among equal values at the `k`-th, the earlier indices. `keys` and `sel` are scratch.
///
/// The values become integers that order as `f32::total_cmp` does (NaN included, as the
/// selection before it), one selection on a copy finds the `k`-th largest, and one scan takes
/// what lies above it and then the earliest of what equals it. The tie rule matters: a view
/// rendered on a pixel grid has distinct points at exactly equal distances, and a selection
/// alone would choose among them by its own internal order.
#[multiversion::multiversion(targets("x86_64+avx512f", "x86_64+avx2"))]
fn nearest(
    neg_dist: &[f32],
    k: usize,
    best: &mut Vec<u32>,
    keys: &mut Vec<i32>,
    sel: &mut Vec<i32>,
) {
    let key = |v: f32| {
        let b = v.to_bits() as i32;
        b ^ (((b >> 31) as u32) >> 1) as i32
    };
    let n = neg_dist.len();
    best.clear();
    if k >= n {
        best.extend(0..n as u32);
        return;
    }
    keys.clear();
    keys.extend(neg_dist.iter().map(|&v| key(v)));
    // A floor under the k-th largest: the smallest of the maxima of at least k blocks (as many
    // distinct values, so their smallest is at most the k-th largest). Only what reaches it can
    // be among the k, a few dozen of hundreds, so the selection runs on those few.
    let floor = keys
        .chunks(n / k)
        .map(|b| b.iter().copied().max().unwrap_or(i32::MIN))
        .min()
        .unwrap_or(i32::MIN);
    sel.clear();
    sel.extend(keys.iter().copied().filter(|&v| v >= floor));
    let m = sel.len();
    let kth = *sel.select_nth_unstable(m - k).1;
    best.extend((0..n as u32).filter(|&j| keys[j as usize] > kth));
    let tied = k - best.len();
    let at = best.len();
    best.extend(
        (0..n as u32)
            .filter(|&j| keys[j as usize] == kth)
            .take(tied),
    );
    // One ordered list, as the indices came.
    if at > 0 && tied > 0 {
        best.sort_unstable();
    }
}

fn shape2(t: &FlexTensor) -> [usize; 2] {
    let s = t.shape();
    assert_eq!(s.num_dims(), 2, "a [rows, channels] tensor");
    [s[0], s[1]]
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The CPU kernels of the max over rows and its gradient against the default versions
    /// built from burn's operations, which the CUDA backend runs and no CPU test reaches
    /// otherwise.
    #[test]
    fn max_over_rows_kernels_match_the_tensor_versions() {
        let (groups, k, c) = (37usize, 5usize, 19usize);
        let values: Vec<f32> = (0..groups * k * c)
            // Three levels only, so that most groups hold equal values in a channel and the
            // row of the first of them is what is compared.
            .map(|i| (((i * 7919) % 61) / 20) as f32 - 1.0)
            .collect();
        let x = tensor(values, vec![groups * k, c]);
        let (v, from) = Flex::max_over_rows_with_rows(x.clone(), k);
        let (v_ref, from_ref) = ops::max_over_rows_with_rows_tensor::<Flex>(float(x.clone()), k);
        let f32s = |t: FlexTensor| t.into_data().to_vec::<f32>().expect("f32");
        assert_eq!(f32s(v.clone()), f32s(v_ref));
        assert_eq!(f32s(Flex::max_over_rows(x, k)), f32s(v));
        assert_eq!(indices(&from), indices(&from_ref));
        let grad = tensor(
            (0..groups * c).map(|i| i as f32 * 0.5 - 3.0).collect(),
            vec![groups, c],
        );
        let g = Flex::max_over_rows_backward(grad.clone(), from, groups * k);
        let g_ref = ops::max_over_rows_backward_tensor::<Flex>(float(grad), from_ref, groups * k);
        assert_eq!(f32s(g), f32s(g_ref));
    }

    #[test]
    fn nearest_keeps_the_k_largest_and_the_earlier_of_equal_values() {
        let mut state = 0x2545_f491_4f6c_dd1du64;
        let (mut best, mut keys, mut sel) = (Vec::new(), Vec::new(), Vec::new());
        for (n, k) in [
            (1usize, 1usize),
            (7, 7),
            (64, 5),
            (100, 40),
            (99, 98),
            (512, 16),
            (512, 40),
        ] {
            // Values from a small set, so that many are equal, as duplicated points are; and
            // both zeros, which `total_cmp` orders.
            let v: Vec<f32> = (0..n)
                .map(|_| {
                    state ^= state << 13;
                    state ^= state >> 7;
                    state ^= state << 17;
                    match state % 25 {
                        23 => 0.0,
                        24 => -0.0,
                        r => -(r as f32) + 11.5,
                    }
                })
                .collect();
            let mut want: Vec<(f32, u32)> =
                v.iter().enumerate().map(|(j, &x)| (x, j as u32)).collect();
            // Largest first, earlier index first among equals (a stable sort keeps it).
            want.sort_by(|a, b| b.0.total_cmp(&a.0));
            let mut want: Vec<u32> = want[..k].iter().map(|w| w.1).collect();
            want.sort_unstable();
            nearest(&v, k, &mut best, &mut keys, &mut sel);
            assert_eq!(best, want, "n {n}, k {k}");
        }
    }
}
