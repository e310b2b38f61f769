//! Weight matrices of 8-bit integers in blocks of 32 with one f32 scale per block (Q8_0's
//! values, its f16 scales widened once at load), multiplied by activations quantized the same
//! way: AVX2 where the CPU has it (detected at run time), portable code elsewhere.
//!
//! Why not candle's Q8_0 kernel: candle 0.11.1 widens both f16 scales of every block through
//! an out-of-line call (the `half` crate's F16C path) inside its dot product, and a decode
//! step spends most of its time there; llama.cpp's AVX2 dot product (`ggml_vec_dot_q8_0_q8_0`)
//! is the same integer arithmetic with the scales at hand.

use candle_core::quantized::{GgmlDType, QTensor};
use candle_core::{Result, Tensor};

/// Values per block, each block with its own scale (GGML's `QK8_0`).
pub const BLOCK: usize = 32;
/// Q8_0's bytes per block: an f16 scale and 32 values.
const Q8_0_BLOCK_BYTES: usize = 2 + BLOCK;
/// Output features one work item computes: enough to amortize the pool's hand-off, few
/// enough that both threads get work on the narrowest matrix.
const OUTPUTS_PER_ITEM: usize = 16;

/// A `(outputs, inputs)` matrix, row-major like the GGUF tensor it came from.
pub struct Int8Matrix {
    outputs: usize,
    inputs: usize,
    quants: Vec<i8>,
    /// `outputs * inputs / BLOCK` scales, row-major.
    scales: Vec<f32>,
}

/// Activations quantized per row in blocks, ready for [`Int8Matrix::matmul`].
struct QuantizedRows {
    quants: Vec<i8>,
    scales: Vec<f32>,
}

impl Int8Matrix {
    /// The matrix of a 2-D Q8_0 GGUF tensor whose rows are whole blocks; `None` for any other
    /// (the caller keeps candle's kernel for it). The values are taken as stored (-128, which
    /// the sign trick below cannot negate, clamped to -127: llama.cpp's quantizer never
    /// writes it).
    pub fn from_qtensor(tensor: &QTensor) -> Result<Option<Self>> {
        let (outputs, inputs) = match tensor.shape().dims() {
            [outputs, inputs] => (*outputs, *inputs),
            _ => return Ok(None),
        };
        if tensor.dtype() != GgmlDType::Q8_0 || inputs % BLOCK != 0 {
            return Ok(None);
        }
        let blocks = outputs * inputs / BLOCK;
        let data = tensor.data()?;
        if data.len() != blocks * Q8_0_BLOCK_BYTES {
            candle_core::bail!(
                "a Q8_0 tensor of {outputs}x{inputs} holds {} bytes, not {}",
                data.len(),
                blocks * Q8_0_BLOCK_BYTES
            );
        }
        let mut quants = Vec::with_capacity(outputs * inputs);
        let mut scales = Vec::with_capacity(blocks);
        for block in data.chunks_exact(Q8_0_BLOCK_BYTES) {
            scales.push(half::f16::from_le_bytes([block[0], block[1]]).to_f32());
            quants.extend(block[2..].iter().map(|&b| (b as i8).max(-127)));
        }
        Ok(Some(Self {
            outputs,
            inputs,
            quants,
            scales,
        }))
    }

    /// `x (.., inputs)` times the transposed matrix: `(.., outputs)`, as `QMatMul::forward`.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let dims = x.dims();
        let Some((&inputs, leading)) = dims.split_last() else {
            candle_core::bail!("an int8 matmul of a scalar");
        };
        if inputs != self.inputs {
            candle_core::bail!(
                "an int8 matmul of {inputs} inputs with a matrix of {}",
                self.inputs
            );
        }
        let rows: usize = leading.iter().product();
        let values = x.flatten_all()?.to_vec1::<f32>()?;
        let out = self.matmul(&values, rows);
        let mut shape = leading.to_vec();
        shape.push(self.outputs);
        Tensor::from_vec(out, shape, x.device())
    }

    /// `rows` activation rows of `inputs` values (row-major) times the transposed matrix.
    fn matmul(&self, x: &[f32], rows: usize) -> Vec<f32> {
        let activations = quantize_rows(x, rows, self.inputs);
        let mut out = vec![0f32; rows * self.outputs];
        let out_start = super::SharedOut::new(&mut out);
        let items = self.outputs.div_ceil(OUTPUTS_PER_ITEM);
        let kernel = Kernel::detect();
        candle_core::utils::barrier_pool().execute_chunked(items, |range| {
            for item in range {
                let first = item * OUTPUTS_PER_ITEM;
                let last = self.outputs.min(first + OUTPUTS_PER_ITEM);
                for row in 0..rows {
                    let dots = self.dots(kernel, &activations, row, first..last);
                    // SAFETY: item `item` alone writes outputs first..last of each row, and
                    // `out` outlives the pool's call, which returns after every item.
                    unsafe {
                        let at = out_start.at(row * self.outputs + first);
                        std::ptr::copy_nonoverlapping(dots.as_ptr(), at, last - first);
                    }
                }
            }
        });
        out
    }

    /// Outputs `outputs` of activation row `row`.
    fn dots(
        &self,
        kernel: Kernel,
        activations: &QuantizedRows,
        row: usize,
        outputs: std::ops::Range<usize>,
    ) -> [f32; OUTPUTS_PER_ITEM] {
        let blocks = self.inputs / BLOCK;
        let x = &activations.quants[row * self.inputs..(row + 1) * self.inputs];
        let x_scales = &activations.scales[row * blocks..(row + 1) * blocks];
        let weights = |o: usize| {
            (
                &self.quants[o * self.inputs..(o + 1) * self.inputs],
                &self.scales[o * blocks..(o + 1) * blocks],
            )
        };
        let mut dots = [0f32; OUTPUTS_PER_ITEM];
        let mut o = outputs.start;
        while o < outputs.end {
            let slot = o - outputs.start;
            if o + 4 <= outputs.end {
                let four = [weights(o), weights(o + 1), weights(o + 2), weights(o + 3)];
                dots[slot..slot + 4].copy_from_slice(&kernel.dot4(four, x, x_scales));
                o += 4;
            } else {
                let (w, w_scales) = weights(o);
                dots[slot] = dot_portable(w, w_scales, x, x_scales);
                o += 1;
            }
        }
        dots
    }
}

/// Each row of `rows x inputs` values quantized in blocks: scale = max |value| / 127, values
/// rounded half away from zero (GGML's `quantize_row_q8_0_ref`, the scale kept in f32).
fn quantize_rows(values: &[f32], rows: usize, inputs: usize) -> QuantizedRows {
    debug_assert_eq!(values.len(), rows * inputs);
    let blocks = rows * inputs / BLOCK;
    let mut quants = Vec::with_capacity(rows * inputs);
    let mut scales = Vec::with_capacity(blocks);
    for block in values.chunks_exact(BLOCK) {
        let largest = block.iter().fold(0f32, |m, v| m.max(v.abs()));
        let scale = largest / 127.0;
        let inverse = if scale > 0.0 { 1.0 / scale } else { 0.0 };
        scales.push(scale);
        // `as` truncates (cvttss2si on any x86-64): adding half with the value's sign rounds
        // away from zero without a libm call per value.
        quants.extend(block.iter().map(|v| {
            let scaled = v * inverse;
            (scaled + 0.5f32.copysign(scaled)) as i8
        }));
    }
    QuantizedRows { quants, scales }
}

/// Σ over blocks of scale_w · scale_x · Σ w·x.
fn dot_portable(w: &[i8], w_scales: &[f32], x: &[i8], x_scales: &[f32]) -> f32 {
    w.chunks_exact(BLOCK)
        .zip(x.chunks_exact(BLOCK))
        .zip(w_scales.iter().zip(x_scales))
        .map(|((wb, xb), (ws, xs))| {
            let sum: i32 = wb.iter().zip(xb).map(|(&a, &b)| a as i32 * b as i32).sum();
            ws * xs * sum as f32
        })
        .sum()
}

/// The dot-product code this CPU runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Kernel {
    Portable,
    #[cfg(target_arch = "x86_64")]
    Avx2,
}

type WeightRow<'a> = (&'a [i8], &'a [f32]);

impl Kernel {
    fn detect() -> Self {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            return Kernel::Avx2;
        }
        Kernel::Portable
    }

    /// Four weight rows against one activation row.
    fn dot4(self, weights: [WeightRow<'_>; 4], x: &[i8], x_scales: &[f32]) -> [f32; 4] {
        for (w, w_scales) in weights {
            assert!(w.len() == x.len() && w_scales.len() == x_scales.len());
        }
        assert_eq!(x.len(), x_scales.len() * BLOCK);
        match self {
            Kernel::Portable => weights.map(|(w, ws)| dot_portable(w, ws, x, x_scales)),
            // SAFETY: AVX2 and FMA were detected; the lengths were checked above.
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx2 => unsafe { avx2::dot4(weights, x, x_scales) },
        }
    }
}

#[cfg(target_arch = "x86_64")]
pub(super) mod avx2 {
    use super::{BLOCK, WeightRow};
    use std::arch::x86_64::*;

    /// # Safety
    /// AVX2 and FMA present; every row `x.len()` values and `x_scales.len()` scales long,
    /// `x.len() == x_scales.len() * BLOCK`.
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn dot4(weights: [WeightRow<'_>; 4], x: &[i8], x_scales: &[f32]) -> [f32; 4] {
        let ones = _mm256_set1_epi16(1);
        let mut sums = [_mm256_setzero_ps(); 4];
        for (block, &x_scale) in x_scales.iter().enumerate() {
            // SAFETY: `block * BLOCK + 32 <= x.len()` by the caller's lengths.
            let xv = unsafe { _mm256_loadu_si256(x.as_ptr().add(block * BLOCK).cast()) };
            // maddubs multiplies unsigned by signed bytes: |x| times w carrying x's sign.
            let x_abs = _mm256_sign_epi8(xv, xv);
            for (sum, (w, w_scales)) in sums.iter_mut().zip(weights) {
                let wv = unsafe { _mm256_loadu_si256(w.as_ptr().add(block * BLOCK).cast()) };
                let pairs = _mm256_maddubs_epi16(x_abs, _mm256_sign_epi8(wv, xv));
                let lanes = _mm256_madd_epi16(pairs, ones);
                let scale = _mm256_set1_ps(unsafe { *w_scales.get_unchecked(block) } * x_scale);
                *sum = _mm256_fmadd_ps(scale, _mm256_cvtepi32_ps(lanes), *sum);
            }
        }
        sums.map(|v| horizontal_sum(v))
    }

    /// The sum of the eight lanes.
    #[target_feature(enable = "avx2,fma")]
    pub(crate) fn horizontal_sum(v: __m256) -> f32 {
        let halves = _mm_add_ps(_mm256_castps256_ps128(v), _mm256_extractf128_ps(v, 1));
        let pairs = _mm_add_ps(halves, _mm_movehl_ps(halves, halves));
        _mm_cvtss_f32(_mm_add_ss(pairs, _mm_movehdup_ps(pairs)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::transformer::pseudo_random;
    use candle_core::Device;

    #[test]
    fn every_kernel_computes_the_portable_dot_products() {
        let (outputs, inputs) = (37, 96);
        let w = quantize_rows(&pseudo_random(outputs * inputs, 1), outputs, inputs);
        let x = quantize_rows(&pseudo_random(2 * inputs, 2), 2, inputs);
        fn row(q: &QuantizedRows, r: usize, inputs: usize) -> WeightRow<'_> {
            let blocks = inputs / BLOCK;
            (
                &q.quants[r * inputs..(r + 1) * inputs],
                &q.scales[r * blocks..(r + 1) * blocks],
            )
        }
        let kernel = Kernel::detect();
        #[cfg(target_arch = "x86_64")]
        assert_eq!(
            kernel == Kernel::Avx2,
            std::arch::is_x86_feature_detected!("avx2")
                && std::arch::is_x86_feature_detected!("fma")
        );
        for r in 0..2 {
            let (xq, xs) = row(&x, r, inputs);
            for o in (0..outputs - 3).step_by(4) {
                let four = [
                    row(&w, o, inputs),
                    row(&w, o + 1, inputs),
                    row(&w, o + 2, inputs),
                    row(&w, o + 3, inputs),
                ];
                let fast = kernel.dot4(four, xq, xs);
                for (i, value) in fast.iter().enumerate() {
                    let (wq, ws) = row(&w, o + i, inputs);
                    let exact = dot_portable(wq, ws, xq, xs);
                    assert!(
                        (value - exact).abs() <= 1e-4 * exact.abs().max(1.0),
                        "{value} {exact}"
                    );
                }
            }
        }
    }

    #[test]
    fn the_product_is_that_of_the_quantized_values_and_keeps_its_shape() -> Result<()> {
        let (outputs, inputs, rows) = (45, 64, 3);
        let weights = pseudo_random(outputs * inputs, 3);
        let x = pseudo_random(rows * inputs, 4);
        let w = Tensor::from_vec(weights.clone(), (outputs, inputs), &Device::Cpu)?;
        let q = QTensor::quantize(&w, GgmlDType::Q8_0)?;
        let Some(matrix) = Int8Matrix::from_qtensor(&q)? else {
            panic!("a 45x64 Q8_0 matrix was refused");
        };
        let xt = Tensor::from_vec(x.clone(), (1, rows, inputs), &Device::Cpu)?;
        let ours = matrix.forward(&xt)?;
        assert_eq!(ours.dims(), &[1, rows, outputs]);
        let ours = ours.flatten_all()?.to_vec1::<f32>()?;
        // What the integers stand for: the file's Q8_0 weights, the activations rounded as
        // `quantize_rows` rounds them.
        let w_values = q
            .dequantize(&Device::Cpu)?
            .flatten_all()?
            .to_vec1::<f32>()?;
        let xq = quantize_rows(&x, rows, inputs);
        let x_values: Vec<f32> = xq
            .quants
            .iter()
            .enumerate()
            .map(|(i, &v)| v as f32 * xq.scales[i / BLOCK])
            .collect();
        let mut squared_error = 0f64;
        for r in 0..rows {
            for o in 0..outputs {
                let of = |a: &[f32], b: &[f32]| -> f32 {
                    (0..inputs)
                        .map(|i| a[r * inputs + i] * b[o * inputs + i])
                        .sum()
                };
                let (got, quantized, exact) = (
                    ours[r * outputs + o],
                    of(&x_values, &w_values),
                    of(&x, &weights),
                );
                assert!(
                    (got - quantized).abs() <= 1e-4 * quantized.abs().max(1.0),
                    "row {r} output {o}: {got} against {quantized}"
                );
                squared_error += ((got - exact) as f64).powi(2);
            }
        }
        // Two 8-bit roundings of values in [-1, 1] over 64 products: about 0.02 RMS.
        let rms = (squared_error / (rows * outputs) as f64).sqrt();
        assert!(rms < 0.04, "RMS error against f32 {rms}");
        Ok(())
    }

    #[test]
    fn rows_that_are_not_whole_blocks_are_left_to_candle() -> Result<()> {
        let w = Tensor::zeros((4, 40), candle_core::DType::F32, &Device::Cpu)?;
        let q = QTensor::quantize(&w, GgmlDType::F32)?;
        assert!(Int8Matrix::from_qtensor(&q)?.is_none());
        Ok(())
    }
}
