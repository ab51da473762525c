//! Tensor handles for scripts. Every operation runs natively on the whole
//! tensor, so autograd flows through script-defined functions.

/// An opaque handle to a libtorch tensor. Cloning shares storage and the
/// autograd graph (a shallow clone), as Python's references do.
#[derive(Debug)]
pub struct Tensor(pub tch::Tensor);

impl Clone for Tensor {
    fn clone(&self) -> Self {
        Tensor(self.0.shallow_clone())
    }
}

impl From<tch::Tensor> for Tensor {
    fn from(t: tch::Tensor) -> Self {
        Tensor(t)
    }
}
