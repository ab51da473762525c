//! Closed forms for the diagonal Normal distributions used by the world model
//! and the behavior objective (same formulas as `torch.distributions`).

use tch::Tensor;

const HALF_LOG_2PI: f64 = 0.918_938_533_204_672_7;

/// Element-wise `log N(x; mean, std)`.
pub fn normal_log_prob(x: &Tensor, mean: &Tensor, std: &Tensor) -> Tensor {
    let z = (x - mean) / std;
    -(z.square() * 0.5) - std.log() - HALF_LOG_2PI
}

/// Element-wise `KL(N(m1, s1) || N(m2, s2))`.
pub fn normal_kl(m1: &Tensor, s1: &Tensor, m2: &Tensor, s2: &Tensor) -> Tensor {
    let var_ratio = (s1 / s2).square();
    let t1 = ((m1 - m2) / s2).square();
    (var_ratio.shallow_clone() + t1 - 1.0 - var_ratio.log()) * 0.5
}

/// Element-wise entropy of `N(mean, std)`.
pub fn normal_entropy(std: &Tensor) -> Tensor {
    std.log() + 0.5 + HALF_LOG_2PI
}
