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
    edge_norm_act_backward_tensor, float, knn_tensor, neg_sq_dist, prim, EdgeGrads, EdgeInput,
    NormAct, NormGrads, NormOutput, UopBackend,
};

/// Rows per rayon task: large enough that the per-task channel vectors cost nothing.
const BLOCK_ROWS: usize = 2048;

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
                for ((v, s), t) in o.iter_mut().zip(scale).zip(shift) {
                    let y = *v * s + t;
                    *v = if y > 0.0 { y } else { y * slope };
                }
            }
        });
    out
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
            if pre <= 0.0 {
                g[j] *= self.slope;
            }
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
        let [b, n, _] = x.dims();
        let Some(d) = f32_data(&prim(neg_sq_dist(x.clone()))) else {
            return knn_tensor(x, k);
        };
        let d = slice(&d);
        let mut out = vec![0i64; b * n * k];
        // A selection per row (O(n)) instead of sorting it; the k found are in no order.
        out.par_chunks_mut(k)
            .zip(d.par_chunks(n))
            .enumerate()
            .for_each_init(
                || Vec::with_capacity(n),
                |order: &mut Vec<u32>, (row, (dst, dist))| {
                    order.clear();
                    order.extend(0..n as u32);
                    if k < n {
                        order.select_nth_unstable_by(k - 1, |a, b| {
                            dist[*b as usize].total_cmp(&dist[*a as usize])
                        });
                    }
                    let base = (row / n * n) as i64;
                    for (o, &j) in dst.iter_mut().zip(&order[..k]) {
                        *o = base + i64::from(j);
                    }
                },
            );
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

fn shape2(t: &FlexTensor) -> [usize; 2] {
    let s = t.shape();
    assert_eq!(s.num_dims(), 2, "a [rows, channels] tensor");
    [s[0], s[1]]
}
