//! Native benchmarks, one module per area (`drive bench WHAT`).

pub mod learner;
