//! Adam on plain tensors, with global gradient-norm clipping.
//!
//! tch's built-in optimiser cannot export its moments, so checkpoints could
//! not resume bit-for-bit. This one keeps its whole state (step count, first
//! and second moments) as named tensors. The update is PyTorch's
//! `torch.optim.Adam` (no weight decay, no amsgrad), and the clipping is
//! `torch.nn.utils.clip_grad_norm_` with the L2 norm.

use anyhow::{bail, Context, Result};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use tch::{nn::VarStore, Kind, Tensor};

/// Hyperparameters of [`Adam`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AdamConfig {
    /// Learning rate.
    pub lr: f64,
    /// Decay of the first moment.
    pub beta1: f64,
    /// Decay of the second moment.
    pub beta2: f64,
    /// Added to the denominator (the paper uses 1e-7; PyTorch's default is 1e-8).
    pub eps: f64,
    /// Clip the global L2 norm of all gradients to this value; `None` disables.
    pub clip_norm: Option<f64>,
}

impl Default for AdamConfig {
    /// The paper's common settings: eps 1e-7, no clipping, lr 1e-3.
    fn default() -> Self {
        Self {
            lr: 1e-3,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-7,
            clip_norm: None,
        }
    }
}

/// An optimiser state read and validated, not yet applied
/// ([`Adam::stage_state`]).
#[derive(Debug)]
pub struct AdamState {
    step: i64,
    /// `exp_avg` and `exp_avg_sq` of each parameter in turn.
    moments: Vec<Tensor>,
}

/// Adam over a fixed, named list of parameters.
#[derive(Debug)]
pub struct Adam {
    /// Hyperparameters; `lr` may be changed between steps.
    pub cfg: AdamConfig,
    params: Vec<(String, Tensor)>,
    exp_avg: Vec<Tensor>,
    exp_avg_sq: Vec<Tensor>,
    step: i64,
}

impl Adam {
    /// Optimises every trainable variable of `vs` (in name order, so the
    /// state layout does not depend on hash order).
    pub fn new(vs: &VarStore, cfg: AdamConfig) -> Self {
        let mut params: Vec<(String, Tensor)> = vs
            .variables()
            .into_iter()
            .filter(|(_, t)| t.requires_grad())
            .collect();
        params.sort_by(|a, b| a.0.cmp(&b.0));
        Self::from_params(params, cfg)
    }

    /// Optimises the given named parameters.
    pub fn from_params(params: Vec<(String, Tensor)>, cfg: AdamConfig) -> Self {
        let zeros = |p: &Tensor| tch::no_grad(|| p.zeros_like());
        let exp_avg = params.iter().map(|(_, p)| zeros(p)).collect();
        let exp_avg_sq = params.iter().map(|(_, p)| zeros(p)).collect();
        Self {
            cfg,
            params,
            exp_avg,
            exp_avg_sq,
            step: 0,
        }
    }

    /// Number of updates taken so far.
    pub fn step_count(&self) -> i64 {
        self.step
    }

    /// The optimised parameters.
    pub fn params(&self) -> &[(String, Tensor)] {
        &self.params
    }

    /// Zeroes every parameter's gradient.
    pub fn zero_grad(&mut self) {
        for (_, p) in self.params.iter_mut() {
            p.zero_grad();
        }
    }

    /// Zeroes the gradients, back-propagates `loss`, clips and steps.
    /// Returns the global gradient norm before clipping.
    pub fn backward_step(&mut self, loss: &Tensor) -> f64 {
        self.backward_step_as(loss, ["backward", "adam"])
    }

    /// [`Adam::backward_step`] with its two phases named for
    /// `drive bench learner --profile` (`["wm/backward", "wm/adam"]`).
    pub fn backward_step_as(&mut self, loss: &Tensor, phases: [&'static str; 2]) -> f64 {
        self.zero_grad();
        super::profile::time(phases[0], || loss.backward());
        super::profile::time(phases[1], || self.step())
    }

    /// The global L2 norm of the current gradients (parameters without a
    /// gradient count as zero).
    pub fn grad_norm(&self) -> f64 {
        tch::no_grad(|| {
            let norms: Vec<Tensor> = self
                .params
                .iter()
                .map(|(_, p)| p.grad())
                .filter(|g| g.defined())
                .map(|g| g.norm())
                .collect();
            if norms.is_empty() {
                0.0
            } else {
                Tensor::stack(&norms, 0).norm().double_value(&[])
            }
        })
    }

    /// Clips the gradients to `clip_norm` and applies one Adam update to every
    /// parameter that has a gradient. Returns the norm before clipping.
    pub fn step(&mut self) -> f64 {
        let norm = self.grad_norm();
        let AdamConfig {
            lr,
            beta1,
            beta2,
            eps,
            clip_norm,
        } = self.cfg;
        // clip_grad_norm_: scale by max_norm / (norm + 1e-6) when that is below 1.
        let scale = clip_norm
            .map(|max| (max / (norm + 1e-6)).min(1.0))
            .unwrap_or(1.0);
        self.step += 1;
        let bias1 = 1.0 - beta1.powi(self.step as i32);
        let bias2_sqrt = (1.0 - beta2.powi(self.step as i32)).sqrt();
        let step_size = lr / bias1;
        tch::no_grad(|| {
            for ((_, p), (m, v)) in self
                .params
                .iter_mut()
                .zip(self.exp_avg.iter_mut().zip(self.exp_avg_sq.iter_mut()))
            {
                let mut g = p.grad();
                if !g.defined() {
                    continue;
                }
                if scale < 1.0 {
                    let _ = g.g_mul_scalar_(scale);
                }
                let _ = m.lerp_(&g, 1.0 - beta1);
                let _ = v.g_mul_scalar_(beta2);
                let _ = v.addcmul_(&(&g * (1.0 - beta2)), &g);
                let denom = v.sqrt() / bias2_sqrt + eps;
                let _ = p.addcdiv_(&(&*m * -step_size), &denom);
            }
        });
        norm
    }

    /// The full state as named tensors under `prefix` (`prefix.step`,
    /// `prefix.exp_avg.<param>`, `prefix.exp_avg_sq.<param>`), for
    /// [`crate::nn::checkpoint`].
    pub fn state_tensors(&self, prefix: &str) -> Vec<(String, Tensor)> {
        let mut out = vec![(format!("{prefix}.step"), Tensor::from(self.step))];
        for ((name, _), (m, v)) in self
            .params
            .iter()
            .zip(self.exp_avg.iter().zip(&self.exp_avg_sq))
        {
            out.push((format!("{prefix}.exp_avg.{name}"), m.shallow_clone()));
            out.push((format!("{prefix}.exp_avg_sq.{name}"), v.shallow_clone()));
        }
        out
    }

    /// Restores the state written by [`Adam::state_tensors`] with the same
    /// `prefix`; every moment must be present with its parameter's shape.
    /// On error nothing is changed.
    pub fn load_state(&mut self, tensors: &HashMap<String, Tensor>, prefix: &str) -> Result<()> {
        let staged = self.stage_state(tensors, prefix)?;
        self.apply_state(staged);
        Ok(())
    }

    /// Validates the state [`Adam::load_state`] would restore and copies it
    /// to the parameters' devices, changing nothing: a load of several parts
    /// stages them all before it applies any ([`Adam::apply_state`]).
    pub fn stage_state(
        &self,
        tensors: &HashMap<String, Tensor>,
        prefix: &str,
    ) -> Result<AdamState> {
        let get = |key: &str| {
            tensors
                .get(key)
                .with_context(|| format!("optimiser state '{key}' is missing from the checkpoint"))
        };
        let step = get(&format!("{prefix}.step"))?;
        if step.kind() != Kind::Int64 || step.numel() != 1 {
            bail!(
                "optimiser state '{prefix}.step' must be one int64, got {:?} {:?}",
                step.kind(),
                step.size()
            );
        }
        let step = step.f_int64_value(&[])?;
        let mut moments = Vec::with_capacity(2 * self.params.len());
        for (name, p) in &self.params {
            for which in ["exp_avg", "exp_avg_sq"] {
                let key = format!("{prefix}.{which}.{name}");
                let t = get(&key)?;
                if t.size() != p.size() || t.kind() != p.kind() {
                    bail!(
                        "optimiser state '{key}' has shape {:?} ({:?}), the parameter has {:?} ({:?})",
                        t.size(),
                        t.kind(),
                        p.size(),
                        p.kind()
                    );
                }
                moments.push(t.f_to_device(p.device())?);
            }
        }
        Ok(AdamState { step, moments })
    }

    /// Applies a state [`Adam::stage_state`] validated (cannot fail).
    pub fn apply_state(&mut self, staged: AdamState) {
        tch::no_grad(|| {
            for (k, t) in staged.moments.iter().enumerate() {
                let dst = if k % 2 == 0 {
                    &mut self.exp_avg[k / 2]
                } else {
                    &mut self.exp_avg_sq[k / 2]
                };
                dst.copy_(t);
            }
        });
        self.step = staged.step;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// One step on a 2-element parameter against the update worked out by hand.
    #[test]
    fn adam_matches_hand_computed_step() {
        let p = Tensor::from_slice(&[1.0f64, -2.0]).set_requires_grad(true);
        let cfg = AdamConfig {
            lr: 0.1,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-7,
            clip_norm: None,
        };
        let mut opt = Adam::from_params(vec![("p".into(), p.shallow_clone())], cfg);
        // loss = sum(p^2) / 2 * [3, 1] -> grad = [3 * 1, 1 * -2] = [3, -2]
        let loss = (p.square() * Tensor::from_slice(&[1.5f64, 0.5])).sum(Kind::Double);
        let norm = opt.backward_step(&loss);
        assert!((norm - 13f64.sqrt()).abs() < 1e-12);
        // m = 0.1 g, v = 0.001 g^2; m_hat = g, v_hat = g^2 -> step = lr * g / (|g| + eps)
        let expect = [
            1.0 - 0.1 * 3.0 / (3.0 + 1e-7),
            -2.0 + 0.1 * 2.0 / (2.0 + 1e-7),
        ];
        let got: Vec<f64> = Vec::try_from(&p.detach()).unwrap();
        for (g, e) in got.iter().zip(expect) {
            assert!((g - e).abs() < 1e-12, "got {got:?}, expected {expect:?}");
        }
        // Second step, by hand: g2 = [3 * p0, -p1 ... ] via the same loss.
        let g2 = [3.0 * got[0], got[1]];
        let m = [0.09 * 3.0 + 0.1 * g2[0], 0.09 * -2.0 + 0.1 * g2[1]];
        let v = [
            0.999 * 0.001 * 9.0 + 0.001 * g2[0] * g2[0],
            0.999 * 0.001 * 4.0 + 0.001 * g2[1] * g2[1],
        ];
        let (b1, b2) = (1.0 - 0.9f64.powi(2), (1.0 - 0.999f64.powi(2)).sqrt());
        let loss = (p.square() * Tensor::from_slice(&[1.5f64, 0.5])).sum(Kind::Double);
        opt.backward_step(&loss);
        let got2: Vec<f64> = Vec::try_from(&p.detach()).unwrap();
        for k in 0..2 {
            let e = got[k] - 0.1 / b1 * m[k] / (v[k].sqrt() / b2 + 1e-7);
            assert!((got2[k] - e).abs() < 1e-12, "step 2: got {got2:?}");
        }
        assert_eq!(opt.step_count(), 2);
    }

    /// Clipping rescales the gradient to the maximum norm and reports the
    /// norm before clipping, as clip_grad_norm_ does.
    #[test]
    fn adam_clips_global_grad_norm() {
        let a = Tensor::from_slice(&[0.0f64]).set_requires_grad(true);
        let b = Tensor::from_slice(&[0.0f64]).set_requires_grad(true);
        let cfg = AdamConfig {
            clip_norm: Some(1.0),
            ..Default::default()
        };
        let mut opt = Adam::from_params(
            vec![
                ("a".into(), a.shallow_clone()),
                ("b".into(), b.shallow_clone()),
            ],
            cfg,
        );
        let loss = (&a * 3.0 + &b * 4.0).sum(Kind::Double);
        let norm = opt.backward_step(&loss);
        assert!((norm - 5.0).abs() < 1e-12);
        let ga = a.grad().double_value(&[0]);
        assert!((ga - 3.0 / (5.0 + 1e-6)).abs() < 1e-12, "clipped grad {ga}");
    }

    /// State round-trips through named tensors; a shape mismatch is an error.
    #[test]
    fn adam_state_round_trip_and_mismatch() {
        let p = Tensor::from_slice(&[1.0f32, 2.0]).set_requires_grad(true);
        let mut opt =
            Adam::from_params(vec![("w".into(), p.shallow_clone())], AdamConfig::default());
        opt.backward_step(&p.square().sum(Kind::Float));
        let state: HashMap<String, Tensor> = opt
            .state_tensors("opt")
            .into_iter()
            .map(|(k, t)| (k, t.copy()))
            .collect();
        let q = Tensor::from_slice(&[1.0f32, 2.0]).set_requires_grad(true);
        let mut fresh =
            Adam::from_params(vec![("w".into(), q.shallow_clone())], AdamConfig::default());
        fresh.load_state(&state, "opt").unwrap();
        assert_eq!(fresh.step_count(), 1);
        assert!(fresh.exp_avg[0].equal(&opt.exp_avg[0]));
        let r = Tensor::from_slice(&[1.0f32, 2.0, 3.0]).set_requires_grad(true);
        let mut wrong = Adam::from_params(vec![("w".into(), r)], AdamConfig::default());
        let err = wrong.load_state(&state, "opt").unwrap_err().to_string();
        assert!(err.contains("opt.exp_avg.w"), "{err}");
    }
}
