//! Behavior learning of DRIVE (paper sections 3-4, Algorithm 1): the
//! distributions, the variational objective's terms and the utility
//! transforms (likelihood models) that shape risk.

pub mod distributions;
pub mod utility;
