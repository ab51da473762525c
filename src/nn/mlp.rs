//! Dense building blocks: a PyTorch-initialised linear layer and the MLP
//! (layers x units, ELU, optional LayerNorm) used by every head of DRIVE.

use serde::{Deserialize, Serialize};
use tch::nn::{self, Module};
use tch::Tensor;

/// Where an [`Mlp`] applies LayerNorm (after each hidden linear layer, before ELU).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum LayerNormAt {
    /// Every hidden layer (the paper's posterior q_phi and policy pi_theta).
    All,
    /// The first hidden layer only (the paper's value distribution p_psi).
    First,
    /// No normalisation (the world model's heads).
    #[default]
    None,
}

impl LayerNormAt {
    /// Parses the script-facing names `"all"`, `"first"`, `"none"`.
    pub fn parse(name: &str) -> anyhow::Result<Self> {
        match name {
            "all" => Ok(Self::All),
            "first" => Ok(Self::First),
            "none" => Ok(Self::None),
            other => anyhow::bail!("unknown layer_norm '{other}' (expected all, first or none)"),
        }
    }
}

/// Shape of an [`Mlp`]: `layers` hidden layers of `units` ELU units.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MlpConfig {
    /// Number of hidden layers.
    pub layers: usize,
    /// Width of every hidden layer.
    pub units: i64,
    /// Which hidden layers are followed by LayerNorm.
    pub layer_norm: LayerNormAt,
}

impl Default for MlpConfig {
    /// The paper's heads: 3 x 300 ELU, no LayerNorm.
    fn default() -> Self {
        Self {
            layers: 3,
            units: 300,
            layer_norm: LayerNormAt::None,
        }
    }
}

/// A linear layer initialised as PyTorch's `nn.Linear`: weight and bias
/// uniform in `±1/sqrt(in_dim)`, so runs start from the same distribution as
/// the reference code.
pub fn linear(path: nn::Path, in_dim: i64, out_dim: i64) -> nn::Linear {
    let bound = 1.0 / (in_dim as f64).sqrt();
    let init = nn::Init::Uniform {
        lo: -bound,
        up: bound,
    };
    nn::linear(
        path,
        in_dim,
        out_dim,
        nn::LinearConfig {
            ws_init: init,
            bs_init: Some(init),
            bias: true,
        },
    )
}

/// A multi-layer perceptron: `[Linear -> (LayerNorm) -> ELU] x layers -> Linear`.
#[derive(Debug)]
pub struct Mlp {
    hidden: Vec<(nn::Linear, Option<nn::LayerNorm>)>,
    out: nn::Linear,
}

impl Mlp {
    /// Builds the MLP's variables under `path` (names `l0`, `ln0`, ..., `out`).
    pub fn new(path: nn::Path, in_dim: i64, out_dim: i64, cfg: &MlpConfig) -> Self {
        let mut hidden = Vec::with_capacity(cfg.layers);
        let mut width = in_dim;
        for k in 0..cfg.layers {
            let lin = linear(&path / format!("l{k}"), width, cfg.units);
            let with_norm = match cfg.layer_norm {
                LayerNormAt::All => true,
                LayerNormAt::First => k == 0,
                LayerNormAt::None => false,
            };
            let norm = with_norm.then(|| {
                nn::layer_norm(
                    &path / format!("ln{k}"),
                    vec![cfg.units],
                    Default::default(),
                )
            });
            hidden.push((lin, norm));
            width = cfg.units;
        }
        let out = linear(&path / "out", width, out_dim);
        Self { hidden, out }
    }
}

impl Module for Mlp {
    fn forward(&self, xs: &Tensor) -> Tensor {
        let mut x = xs.shallow_clone();
        for (lin, norm) in &self.hidden {
            x = super::precision::apply_linear(lin, &x);
            if let Some(norm) = norm {
                x = norm.forward(&x);
            }
            x = x.elu();
        }
        super::precision::apply_linear(&self.out, &x)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{Device, Kind};

    /// LayerNorm placement gives the expected variables and output shape.
    #[test]
    fn mlp_layer_norm_placement_and_shape() {
        for (at, norms) in [
            (LayerNormAt::All, 3),
            (LayerNormAt::First, 1),
            (LayerNormAt::None, 0),
        ] {
            let vs = nn::VarStore::new(Device::Cpu);
            let mlp = Mlp::new(
                vs.root() / "m",
                5,
                2,
                &MlpConfig {
                    layers: 3,
                    units: 8,
                    layer_norm: at,
                },
            );
            let vars = vs.variables();
            let ln = vars.keys().filter(|k| k.contains(".ln")).count();
            assert_eq!(ln, 2 * norms, "{at:?}: {:?}", vars.keys());
            assert_eq!(vars.len(), 2 * 4 + 2 * norms);
            let y = mlp.forward(&Tensor::randn([4, 5], (Kind::Float, Device::Cpu)));
            assert_eq!(y.size(), vec![4, 2]);
        }
        assert!(LayerNormAt::parse("sometimes").is_err());
    }
}
