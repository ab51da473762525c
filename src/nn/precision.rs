//! Reduced precision for the matmuls and convolutions of an update
//! (`precision: "bf16"`), with fp32 master weights and optimiser state.
//!
//! libtorch's CPU autocast is not reachable through tch (its `autocast` is
//! CUDA's), so the layers do it themselves: every linear layer, GRU cell and
//! convolution goes through the functions here, which under
//! [`Precision::Bf16`] cast inputs and weights to bfloat16, run the kernel and
//! cast the result back to fp32; a stack of convolutions (with the ReLUs
//! between) stays in bf16 until its end, where [`to_fp32`] converts it once.
//! The casts are differentiable, so gradients reach the fp32 parameters, and
//! everything else (norms, the other activations, distributions, losses,
//! Adam) stays fp32, as under PyTorch's autocast.
//!
//! The precision is a thread-local that a model sets for the length of its
//! own step ([`with`]): the world model's update for its matmuls, the
//! behavior update for the policy's, the value's and the frozen dynamics'.

use serde::{Deserialize, Serialize};
use std::cell::Cell;
use tch::{Device, Kind, Tensor};

/// The number format of matmuls and convolutions.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Precision {
    /// Everything in fp32 (the default).
    #[default]
    Fp32,
    /// Matmuls and convolutions in bfloat16, fp32 accumulation of the rest.
    Bf16,
}

impl Precision {
    /// The script-facing name.
    pub fn name(self) -> &'static str {
        match self {
            Precision::Fp32 => "fp32",
            Precision::Bf16 => "bf16",
        }
    }
}

thread_local! {
    static CURRENT: Cell<Precision> = const { Cell::new(Precision::Fp32) };
}

/// Restores the previous precision when dropped (also on an error path).
struct Restore(Precision);

impl Drop for Restore {
    fn drop(&mut self) {
        CURRENT.with(|c| c.set(self.0));
    }
}

/// Runs `f` with matmuls and convolutions in `precision`.
pub fn with<T>(precision: Precision, f: impl FnOnce() -> T) -> T {
    let _restore = Restore(CURRENT.with(|c| c.replace(precision)));
    f()
}

/// The precision in effect on this thread.
pub fn current() -> Precision {
    CURRENT.with(|c| c.get())
}

/// Whether this machine runs bf16 matmuls natively: a CUDA device, or a CPU
/// with AVX512-BF16 or AMX-BF16 (elsewhere libtorch emulates bf16, slower
/// than fp32).
pub fn native_bf16(device: Device) -> bool {
    match device {
        Device::Cuda(_) => true,
        _ => cpu_bf16_flags().is_some(),
    }
}

/// The bf16 feature flags of this CPU (`avx512_bf16`, `amx_bf16`), if any.
pub fn cpu_bf16_flags() -> Option<String> {
    let info = std::fs::read_to_string("/proc/cpuinfo").ok()?;
    let flags = info.lines().find(|l| l.starts_with("flags"))?;
    let found: Vec<&str> = flags
        .split_whitespace()
        .filter(|f| *f == "avx512_bf16" || *f == "amx_bf16")
        .collect();
    (!found.is_empty()).then(|| found.join(","))
}

/// The precision to use on `device` when `requested`: bf16 falls back to
/// fp32 where the hardware has no bf16 units, with the reason to show.
pub fn resolve(requested: Precision, device: Device) -> (Precision, Option<String>) {
    match requested {
        Precision::Bf16 if !native_bf16(device) => (
            Precision::Fp32,
            Some(
                "precision \"bf16\": this CPU has no bf16 units (avx512_bf16 / amx_bf16), \
                 where libtorch emulates bf16 slower than fp32; using fp32"
                    .to_string(),
            ),
        ),
        other => (other, None),
    }
}

/// `x` in the current compute format.
fn lower(x: &Tensor) -> Tensor {
    if current() == Precision::Bf16 && x.kind() != Kind::BFloat16 {
        x.to_kind(Kind::BFloat16)
    } else {
        x.shallow_clone()
    }
}

/// A kernel's result back in fp32.
fn raise(y: Tensor) -> Tensor {
    if y.kind() == Kind::BFloat16 {
        y.to_kind(Kind::Float)
    } else {
        y
    }
}

/// `x W^T + b` in the current precision.
pub fn linear(x: &Tensor, w: &Tensor, b: Option<&Tensor>) -> Tensor {
    if current() == Precision::Fp32 {
        return x.linear(w, b);
    }
    raise(lower(x).linear(&lower(w), b.map(lower).as_ref()))
}

/// `a @ b` in the current precision.
pub fn matmul(a: &Tensor, b: &Tensor) -> Tensor {
    if current() == Precision::Fp32 {
        return a.matmul(b);
    }
    raise(lower(a).matmul(&lower(b)))
}

/// A `tch::nn::Linear` applied in the current precision.
pub fn apply_linear(layer: &tch::nn::Linear, x: &Tensor) -> Tensor {
    linear(x, &layer.ws, layer.bs.as_ref())
}

/// One GRU cell step in the current precision.
pub fn gru_cell(
    input: &Tensor,
    h: &Tensor,
    w_ih: &Tensor,
    w_hh: &Tensor,
    b_ih: &Tensor,
    b_hh: &Tensor,
) -> Tensor {
    if current() == Precision::Fp32 {
        return input.gru_cell(h, w_ih, w_hh, Some(b_ih), Some(b_hh));
    }
    raise(lower(input).gru_cell(
        &lower(h),
        &lower(w_ih),
        &lower(w_hh),
        Some(&lower(b_ih)),
        Some(&lower(b_hh)),
    ))
}

/// `y` in fp32, for the end of a stack of the kernels below.
pub fn to_fp32(y: Tensor) -> Tensor {
    raise(y)
}

/// A stride-2, unpadded 2-d convolution in the current precision. Unlike
/// the layers above, its result stays in the compute format: a stack of
/// convolutions (and the ReLUs between) runs in bf16 from end to end, as
/// under PyTorch's autocast, and ends with [`to_fp32`]. Converting each
/// 300 MiB activation back and forth would cost more than bf16 saves.
pub fn conv2d_stride2(x: &Tensor, w: &Tensor, b: &Tensor) -> Tensor {
    lower(x).conv2d(&lower(w), Some(&lower(b)), [2, 2], [0, 0], [1, 1], 1)
}

/// A stride-2, unpadded transposed 2-d convolution in the current
/// precision; the result stays in the compute format, as [`conv2d_stride2`]'s.
pub fn conv_transpose2d_stride2(x: &Tensor, w: &Tensor, b: &Tensor) -> Tensor {
    lower(x).conv_transpose2d(
        &lower(w),
        Some(&lower(b)),
        [2, 2],
        [0, 0],
        [0, 0],
        1,
        [1, 1],
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bf16_runs_the_kernel_in_bf16_and_returns_fp32_with_gradients() {
        let w = Tensor::randn([4, 3], (Kind::Float, Device::Cpu)).set_requires_grad(true);
        let x = Tensor::randn([2, 3], (Kind::Float, Device::Cpu));
        let exact = linear(&x, &w, None);
        let low = with(Precision::Bf16, || linear(&x, &w, None));
        assert_eq!(current(), Precision::Fp32, "with() restores the precision");
        assert_eq!(low.kind(), Kind::Float);
        let diff = (&low - &exact).abs().max().double_value(&[]);
        assert!(
            diff > 0.0 && diff < 0.05,
            "bf16 rounding, not another result: {diff}"
        );
        low.sum(Kind::Float).backward();
        assert_eq!(w.grad().kind(), Kind::Float);
        assert!(w.grad().abs().sum(Kind::Float).double_value(&[]) > 0.0);
    }

    #[test]
    fn bf16_falls_back_to_fp32_without_bf16_units() {
        let (p, note) = resolve(Precision::Bf16, Device::Cpu);
        if cpu_bf16_flags().is_some() {
            assert_eq!((p, note), (Precision::Bf16, None));
        } else {
            assert_eq!(p, Precision::Fp32);
            assert!(note.unwrap().contains("no bf16 units"));
        }
        assert_eq!(
            resolve(Precision::Fp32, Device::Cpu),
            (Precision::Fp32, None)
        );
    }
}
