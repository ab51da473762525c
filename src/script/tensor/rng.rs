//! A seeded random generator for scripts whose state is one int, so a
//! checkpoint saves and restores it exactly (`rng(seed)`, `.state`,
//! `.set_state(s)`); it draws numbers and tensors.

use std::cell::RefCell;
use std::rc::Rc;

use rhai::plugin::*;
use rhai::{CustomType, Dynamic, FLOAT, INT};

use super::convert::new_shape;
use super::handle::{torch_error, Tensor};
use crate::replay::rng::SplitMix64;
use crate::script::args::{err, ApiResult};

/// A seeded random generator with a savable state (`rng(seed)`, `.state`, `.set_state(s)`).
#[derive(Clone, CustomType)]
#[rhai_type(name = "Rng")]
pub struct Rng(#[rhai_type(skip)] Rc<RefCell<SplitMix64>>);

impl Rng {
    fn next_f64(&self) -> f64 {
        // 53 random bits -> [0, 1).
        (self.0.borrow_mut().next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
}

#[export_module]
pub mod rng_module {
    use super::*;

    /// A random generator seeded with `seed`, whose state is one int (`.state`), so a
    /// checkpoint can save and restore it exactly.
    pub fn rng(seed: INT) -> Rng {
        Rng(Rc::new(RefCell::new(SplitMix64::new(seed as u64))))
    }
    /// The generator's state (save it; `set_state` restores it).
    #[rhai_fn(get = "state", pure)]
    pub fn rng_state(r: &mut Rng) -> INT {
        r.0.borrow().state() as INT
    }
    /// Restores a state read from `.state`.
    #[rhai_fn(pure)]
    pub fn set_state(r: &mut Rng, state: INT) {
        r.0.borrow_mut().set_state(state as u64);
    }
    /// A uniform float in [0, 1).
    #[rhai_fn(name = "uniform", pure)]
    pub fn uniform01(r: &mut Rng) -> FLOAT {
        r.next_f64()
    }
    /// A float32 tensor of `shape` (int or array), uniform in [low, high), on the default device.
    #[rhai_fn(name = "uniform", return_raw, pure)]
    pub fn uniform_tensor(
        r: &mut Rng,
        shape: Dynamic,
        low: FLOAT,
        high: FLOAT,
    ) -> ApiResult<Tensor> {
        let shape = super::new_shape(&shape, "rng.uniform")?;
        let n = crate::script::sizes::numel(&shape).unwrap_or(0);
        let values: Vec<f32> = (0..n)
            .map(|_| (low + (high - low) * r.next_f64()) as f32)
            .collect();
        tch::Tensor::from_slice(&values)
            .f_reshape(&shape)
            .and_then(|t| t.f_to_device(crate::device::default_device()))
            .map(Tensor)
            .map_err(torch_error("rng.uniform"))
    }
    /// A uniform int in [low, high).
    #[rhai_fn(name = "int", return_raw, pure)]
    pub fn rng_int(r: &mut Rng, low: INT, high: INT) -> ApiResult<INT> {
        if high <= low {
            return Err(err(format!("rng.int: empty range [{low}, {high})")));
        }
        Ok(low + r.0.borrow_mut().below((high - low) as u64) as INT)
    }
}
