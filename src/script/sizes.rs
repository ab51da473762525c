//! Size checks for everything a script asks to allocate.
//!
//! Every size that comes from a script is checked here, with checked
//! arithmetic, before anything is allocated: a shape whose element count
//! overflows, or exceeds the sandbox limit on one tensor
//! (`--max-tensor-elements`), is a script error naming the function and the
//! size, never an abort in the allocator or a panic in libtorch's scalar
//! conversion. The limits live per thread: the runtime sets them on the
//! thread that runs its scripts ([`set_limits`]).

use crate::script::args::{err, ApiResult};
use std::cell::Cell;

/// The default limit on the elements of one tensor made by a script:
/// 2^30 elements (4 GiB as float32). The paper's largest batch tensors are
/// about 8e7 elements.
pub const DEFAULT_MAX_TENSOR_ELEMENTS: u64 = 1 << 30;

/// The size limits in force for the scripts of one thread.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SizeLimits {
    /// Elements of one tensor (0 = no limit).
    pub max_tensor_elements: u64,
    /// Items of one array a function returns (0 = no limit).
    pub max_array_size: u64,
}

impl Default for SizeLimits {
    fn default() -> Self {
        SizeLimits {
            max_tensor_elements: DEFAULT_MAX_TENSOR_ELEMENTS,
            max_array_size: 10_000_000,
        }
    }
}

thread_local! {
    static LIMITS: Cell<SizeLimits> = Cell::new(SizeLimits::default());
}

/// Sets the limits for scripts run on this thread (the runtime does this).
pub fn set_limits(limits: SizeLimits) {
    LIMITS.with(|l| l.set(limits));
}

/// The limits in force on this thread.
pub fn limits() -> SizeLimits {
    LIMITS.with(|l| l.get())
}

/// Checks that `count` elements (already computed with checked arithmetic;
/// `None` = it overflowed) may be allocated by `op`; `what` describes the
/// size for the error (e.g. "shape [20000, 100000]").
pub fn check_elements(op: &str, count: Option<u64>, what: &str) -> ApiResult<u64> {
    let max = limits().max_tensor_elements;
    match count {
        None => Err(err(format!(
            "{op}: {what} has more elements than a 64-bit count holds"
        ))),
        Some(n) if max > 0 && n > max => Err(err(format!(
            "{op}: {what} has {n} elements, more than the limit of {max} for one tensor (raise it with --max-tensor-elements N; 0 means no limit)"
        ))),
        Some(n) => Ok(n),
    }
}

/// The element count of `shape`, with checked arithmetic; `None` when a
/// dim is negative or the product overflows.
pub fn numel(shape: &[i64]) -> Option<u64> {
    shape.iter().try_fold(1u64, |acc, &d| {
        let d = u64::try_from(d).ok()?;
        acc.checked_mul(d)
    })
}

/// Checks a shape a script gives for a new tensor: no negative dim, and
/// an element count within the limit. Returns the count.
pub fn check_shape(op: &str, shape: &[i64]) -> ApiResult<u64> {
    if let Some(d) = shape.iter().find(|&&d| d < 0) {
        return Err(err(format!(
            "{op}: shape {shape:?} has a negative size {d}"
        )));
    }
    check_elements(op, numel(shape), &format!("shape {shape:?}"))
}

/// The shape two tensors broadcast to, or `None` when they do not (libtorch
/// then reports the mismatch itself).
pub fn broadcast(a: &[i64], b: &[i64]) -> Option<Vec<i64>> {
    let n = a.len().max(b.len());
    let dim = |s: &[i64], i: usize| {
        if i + s.len() >= n {
            s[i + s.len() - n]
        } else {
            1
        }
    };
    (0..n)
        .map(|i| match (dim(a, i), dim(b, i)) {
            (x, y) if x == y => Some(x),
            (1, y) => Some(y),
            (x, 1) => Some(x),
            _ => None,
        })
        .collect()
}

/// Checks the result of an elementwise op on two broadcasting shapes.
pub fn check_broadcast(op: &str, a: &[i64], b: &[i64]) -> ApiResult<()> {
    if let Some(shape) = broadcast(a, b) {
        check_elements(
            op,
            numel(&shape),
            &format!("the broadcast of {a:?} and {b:?}, {shape:?},"),
        )?;
    }
    Ok(())
}

/// The result shape of `matmul(a, b)` under PyTorch's rules, or `None`
/// when the shapes do not multiply (libtorch then says why).
pub fn matmul_shape(a: &[i64], b: &[i64]) -> Option<Vec<i64>> {
    match (a.len(), b.len()) {
        (0, _) | (_, 0) => None,
        (1, 1) => Some(vec![]),
        (2, 1) => Some(vec![a[0]]),
        (1, 2) => Some(vec![b[1]]),
        _ => {
            let (a_batch, n) = if a.len() == 1 {
                (&a[..0], None)
            } else {
                (&a[..a.len() - 2], Some(a[a.len() - 2]))
            };
            let (b_batch, m) = if b.len() == 1 {
                (&b[..0], None)
            } else {
                (&b[..b.len() - 2], Some(b[b.len() - 1]))
            };
            let mut shape = broadcast(a_batch, b_batch)?;
            shape.extend(n);
            shape.extend(m);
            Some(shape)
        }
    }
}

/// Checks the result of `matmul(a, b)`.
pub fn check_matmul(a: &[i64], b: &[i64]) -> ApiResult<()> {
    if let Some(shape) = matmul_shape(a, b) {
        check_elements(
            "matmul",
            numel(&shape),
            &format!("the product of {a:?} and {b:?}, {shape:?},"),
        )?;
    }
    Ok(())
}

/// Checks that `op` may return an array of `n` items (the engine's array limit).
pub fn check_array(op: &str, n: u64) -> ApiResult<()> {
    let max = limits().max_array_size;
    if max > 0 && n > max {
        return Err(err(format!(
            "{op}: the result would be an array of {n} items, more than the limit of {max}"
        )));
    }
    Ok(())
}

/// Checks the sizes of a network a script configures: `widths` are its
/// layer widths (inputs, hidden units, outputs), `layers` its hidden layers.
/// The biggest weight matrix and the rough parameter count
/// `(layers + 2) * widest^2` must fit the limit of one tensor.
pub fn check_network(op: &str, widths: &[(&str, i64)], layers: i64) -> ApiResult<()> {
    if let Some((name, w)) = widths.iter().find(|(_, w)| *w < 0) {
        return Err(err(format!("{op}: `{name}` must not be negative, got {w}")));
    }
    let widest = widths.iter().map(|&(_, w)| w).max().unwrap_or(0);
    let count = numel(&[widest, widest, layers.max(0).saturating_add(2)]);
    check_elements(
        op,
        count,
        &format!(
            "a network with {layers} layers of up to {widest} units (about that many parameters)"
        ),
    )
    .map(|_| ())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_overflow_and_negative_sizes() {
        assert_eq!(numel(&[2, 3, 4]), Some(24));
        assert_eq!(numel(&[]), Some(1));
        assert_eq!(numel(&[i64::MAX, 3]), None);
        assert_eq!(numel(&[-1, 3]), None);
        let e = check_shape("zeros", &[1 << 40, 1 << 40]).unwrap_err();
        assert!(e.to_string().contains("zeros: shape"), "{e}");
        let e = check_shape("zeros", &[3, -2]).unwrap_err();
        assert!(e.to_string().contains("negative size -2"), "{e}");
    }

    #[test]
    fn limit_is_per_thread_and_zero_lifts_it() {
        let e = check_shape("ones", &[20000, 100000]).unwrap_err();
        assert!(
            e.to_string().contains("2000000000 elements")
                && e.to_string().contains("--max-tensor-elements"),
            "{e}"
        );
        std::thread::spawn(|| {
            set_limits(SizeLimits {
                max_tensor_elements: 0,
                ..SizeLimits::default()
            });
            assert!(check_shape("ones", &[20000, 100000]).is_ok());
        })
        .join()
        .unwrap();
        assert!(check_shape("ones", &[20000, 100000]).is_err());
    }

    #[test]
    fn broadcast_and_matmul_shapes_follow_pytorch() {
        assert_eq!(broadcast(&[3, 1], &[1, 4]), Some(vec![3, 4]));
        assert_eq!(broadcast(&[5, 3, 1], &[4]), Some(vec![5, 3, 4]));
        assert_eq!(broadcast(&[3], &[4]), None);
        assert_eq!(matmul_shape(&[2, 3], &[3, 5]), Some(vec![2, 5]));
        assert_eq!(matmul_shape(&[3], &[3]), Some(vec![]));
        assert_eq!(matmul_shape(&[3], &[3, 5]), Some(vec![5]));
        assert_eq!(matmul_shape(&[7, 2, 3], &[3]), Some(vec![7, 2]));
        assert_eq!(
            matmul_shape(&[7, 1, 2, 3], &[4, 3, 5]),
            Some(vec![7, 4, 2, 5])
        );
        assert_eq!(matmul_shape(&[3], &[6, 3, 5]), Some(vec![6, 5]));
        let e = check_matmul(&[20000, 1], &[1, 100000]).unwrap_err();
        assert!(e.to_string().contains("matmul: the product of"), "{e}");
    }
}
