//! Native benchmarks, one module per area (`drive bench WHAT`).

pub mod env;
pub mod learner;
