//! The forward and backward pass of one MLP (ELU after every layer but the last) over a
//! whole minibatch, in buffers kept from one minibatch to the next, outside candle's
//! graph. The PPO update ([`crate::ppo`]) runs the actor and the critic through it on
//! f32 CPU tensors and keeps candle's autograd for the small rest of the loss
//! (log-probs, ratio, clip, value loss), whose gradients with respect to the two
//! networks' outputs start the backward passes here.
//!
//! Why: with one graph node per layer ([`crate::ops::linear`]) candle still allocates and
//! zero-fills every product's output, and its backward pass gives each activation's
//! gradient a zeroed tensor plus one addition (`GradStore::or_insert` + `add`) before
//! the layer below reads it. Here every activation and gradient lives in a
//! [`MlpWorkspace`] buffer of the right size, the matrix products are the `gemm` calls
//! candle makes for the same products (same shapes, strides and order, so the same
//! results, `learner/tests/fused_mlp.rs`), and the element-wise passes are
//! [`crate::ops`]'s: bias + ELU in place after the forward product, ELU's derivative
//! fused with the bias gradient (`Σ_rows dz`) in the backward pass. The input gradient of
//! the first layer is never formed (the observations need none).

use crate::ops;
use gemm::Parallelism;

/// One layer's parameters, PyTorch layout: `weight [n_out, n_in]` row-major, `bias [n_out]`.
#[derive(Debug, Clone, Copy)]
pub struct LayerParams<'a> {
    /// `[n_out, n_in]`, row-major.
    pub weight: &'a [f32],
    /// `[n_out]`.
    pub bias: &'a [f32],
    /// Input width.
    pub n_in: usize,
    /// Output width.
    pub n_out: usize,
}

/// One layer's gradients, in the parameters' layout.
#[derive(Debug, Clone, PartialEq)]
pub struct LayerGrads {
    /// `∂L/∂W [n_out, n_in]`.
    pub weight: Vec<f32>,
    /// `∂L/∂b [n_out]`.
    pub bias: Vec<f32>,
}

/// Buffers of one network's pass: the outputs of every layer (kept for the backward
/// pass) and two gradient buffers. They grow to the largest minibatch seen and are then
/// reused without clearing (every element is written before it is read).
#[derive(Default)]
pub struct MlpWorkspace {
    /// Post-activation output of every layer, `[rows, n_out]`.
    acts: Vec<Vec<f32>>,
    /// `∂L/∂z` of the layer being differentiated.
    dz: Vec<f32>,
    /// `∂L/∂y` arriving from the layer above.
    dy: Vec<f32>,
    rows: usize,
}

impl std::fmt::Debug for MlpWorkspace {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("MlpWorkspace")
            .field("rows", &self.rows)
            .field(
                "floats",
                &(self.acts.iter().map(Vec::len).sum::<usize>() + self.dz.len() + self.dy.len()),
            )
            .finish()
    }
}

/// Errors of a pass: inconsistent shapes (a bug in the caller, reported, never UB).
#[derive(Debug, thiserror::Error)]
pub enum FusedMlpError {
    /// A buffer or a parameter does not have the length the shapes imply.
    #[error("fused MLP: {0}")]
    Shape(String),
}

/// Resize without zeroing what is reused (new elements are zero, old ones are kept;
/// the caller overwrites every element).
fn fit(v: &mut Vec<f32>, len: usize) {
    if v.len() != len {
        v.resize(len, 0.0);
    }
}

/// `dst [m, n]` (row-major, contiguous) `= lhs · rhs`, where `lhs[i, p]` is at
/// `lhs[i·lhs_rs + p·lhs_cs]` and `rhs[p, j]` at `rhs[p·rhs_rs + j·rhs_cs]`: candle's CPU
/// matmul call (`gemm::gemm` with `alpha = 0`, `beta = 1`, the destination not read).
fn matmul(
    dst: &mut [f32],
    (m, n, k): (usize, usize, usize),
    lhs: &[f32],
    (lhs_rs, lhs_cs): (usize, usize),
    rhs: &[f32],
    (rhs_rs, rhs_cs): (usize, usize),
    par: Parallelism,
) -> Result<(), FusedMlpError> {
    let last = |rows: usize, cols: usize, rs: usize, cs: usize| {
        (rows.saturating_sub(1)) * rs + (cols.saturating_sub(1)) * cs
    };
    if dst.len() != m * n
        || (m * k > 0 && last(m, k, lhs_rs, lhs_cs) >= lhs.len())
        || (k * n > 0 && last(k, n, rhs_rs, rhs_cs) >= rhs.len())
    {
        return Err(FusedMlpError::Shape(format!(
            "matmul {m}×{k}·{k}×{n}: dst {}, lhs {} (strides {lhs_rs}, {lhs_cs}), rhs {} \
             (strides {rhs_rs}, {rhs_cs})",
            dst.len(),
            lhs.len(),
            rhs.len()
        )));
    }
    if m * n == 0 {
        return Ok(());
    }
    if k == 0 {
        dst.fill(0.0);
        return Ok(());
    }
    // SAFETY: every index gemm reads or writes is within the slices (checked above:
    // the last element of each operand is in bounds and strides are non-negative), `dst`
    // is borrowed mutably and does not alias `lhs` or `rhs` (Rust's borrow rules), and
    // `read_dst = false` with `alpha = 0` means no element of `dst` is read.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            1,
            n as isize,
            false,
            lhs.as_ptr(),
            lhs_cs as isize,
            lhs_rs as isize,
            rhs.as_ptr(),
            rhs_cs as isize,
            rhs_rs as isize,
            0.0,
            1.0,
            false,
            false,
            false,
            par,
        );
    }
    Ok(())
}

/// gemm's parallelism for `threads` threads.
pub fn parallelism(threads: usize) -> Parallelism {
    if threads > 1 {
        Parallelism::Rayon(threads)
    } else {
        Parallelism::None
    }
}

fn check_layers(layers: &[LayerParams<'_>]) -> Result<(), FusedMlpError> {
    if layers.is_empty() {
        return Err(FusedMlpError::Shape("no layers".into()));
    }
    for (i, l) in layers.iter().enumerate() {
        if l.weight.len() != l.n_in * l.n_out || l.bias.len() != l.n_out {
            return Err(FusedMlpError::Shape(format!(
                "layer {i}: weight {} for {}×{}, bias {}",
                l.weight.len(),
                l.n_out,
                l.n_in,
                l.bias.len()
            )));
        }
        if i > 0 && layers[i - 1].n_out != l.n_in {
            return Err(FusedMlpError::Shape(format!(
                "layer {i} takes {} inputs, layer {} gives {}",
                l.n_in,
                i - 1,
                layers[i - 1].n_out
            )));
        }
    }
    Ok(())
}

impl MlpWorkspace {
    /// Forward pass of `rows` input rows `x [rows, n_in]`: returns the output
    /// `[rows, n_out]` of the last layer (no activation); keeps every layer's output for
    /// [`Self::backward`]. The products use gemm with `threads` threads.
    pub fn forward(
        &mut self,
        layers: &[LayerParams<'_>],
        x: &[f32],
        rows: usize,
        threads: usize,
    ) -> Result<&[f32], FusedMlpError> {
        check_layers(layers)?;
        if x.len() != rows * layers[0].n_in {
            return Err(FusedMlpError::Shape(format!(
                "input {} values for {rows} rows of {}",
                x.len(),
                layers[0].n_in
            )));
        }
        let par = parallelism(threads);
        self.acts.resize_with(layers.len(), Vec::new);
        self.acts.truncate(layers.len());
        self.rows = rows;
        let last = layers.len() - 1;
        for (i, l) in layers.iter().enumerate() {
            let (done, rest) = self.acts.split_at_mut(i);
            let input: &[f32] = if i == 0 { x } else { &done[i - 1] };
            let out = &mut rest[0];
            fit(out, rows * l.n_out);
            // x Wᵀ: W [n_out, n_in] row-major read as Wᵀ [n_in, n_out] (strides 1, n_in).
            matmul(
                out,
                (rows, l.n_out, l.n_in),
                input,
                (l.n_in, 1),
                l.weight,
                (1, l.n_in),
                par,
            )?;
            ops::bias_act_f32(out, l.bias, i < last);
        }
        Ok(self.acts[last].as_slice())
    }

    /// Backward pass after [`Self::forward`] on the same `layers` and `x`: `d_out` is
    /// `∂L/∂output [rows, n_out]`; returns every layer's weight and bias gradients, input
    /// layer first. The input's own gradient is not formed.
    pub fn backward(
        &mut self,
        layers: &[LayerParams<'_>],
        x: &[f32],
        d_out: &[f32],
        threads: usize,
    ) -> Result<Vec<LayerGrads>, FusedMlpError> {
        check_layers(layers)?;
        let rows = self.rows;
        let last = layers.len() - 1;
        if self.acts.len() != layers.len()
            || x.len() != rows * layers[0].n_in
            || d_out.len() != rows * layers[last].n_out
        {
            return Err(FusedMlpError::Shape(format!(
                "backward: {} kept layers for {}, input {}, output gradient {} for {rows} rows",
                self.acts.len(),
                layers.len(),
                x.len(),
                d_out.len()
            )));
        }
        let par = parallelism(threads);
        let mut grads: Vec<Option<LayerGrads>> = (0..layers.len()).map(|_| None).collect();
        for i in (0..layers.len()).rev() {
            let l = &layers[i];
            let y = &self.acts[i];
            if y.len() != rows * l.n_out {
                return Err(FusedMlpError::Shape(format!("layer {i}: kept output")));
            }
            let dy: &[f32] = if i == last { d_out } else { &self.dy };
            fit(&mut self.dz, rows * l.n_out);
            let bias = ops::dz_db_f32(dy, y, l.n_out, i < last, &mut self.dz);
            let input: &[f32] = if i == 0 { x } else { &self.acts[i - 1] };
            // dW = dzᵀ x: dz [rows, n_out] read transposed (strides 1, n_out).
            let mut weight = vec![0.0f32; l.n_out * l.n_in];
            matmul(
                &mut weight,
                (l.n_out, l.n_in, rows),
                &self.dz,
                (1, l.n_out),
                input,
                (l.n_in, 1),
                par,
            )?;
            if i > 0 {
                // dx = dz W: the gradient of the layer below's output.
                fit(&mut self.dy, rows * l.n_in);
                matmul(
                    &mut self.dy,
                    (rows, l.n_in, l.n_out),
                    &self.dz,
                    (l.n_out, 1),
                    l.weight,
                    (l.n_in, 1),
                    par,
                )?;
            }
            grads[i] = Some(LayerGrads { weight, bias });
        }
        Ok(grads.into_iter().flatten().collect())
    }
}
