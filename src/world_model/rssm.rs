//! The recurrent state-space model of Dreamer (paper eq. 16):
//! transition `h_t = GRU(h_{t-1}, [s_{t-1}, a_{t-1}])`, prior `p(s_t|h_t)`
//! and posterior `q(s_t|h_t, o_t)`, both diagonal Normals with a minimum std.

use crate::nn::{linear, precision};
use tch::nn;
use tch::Tensor;

/// Mean and std of a diagonal Normal over the stochastic state.
#[derive(Debug)]
pub struct NormalStats {
    /// Mean `[.., stoch]`.
    pub mean: Tensor,
    /// Std `[.., stoch]`, at least `min_std`.
    pub std: Tensor,
}

/// A GRU cell with PyTorch's `nn.GRUCell` parameters and initialisation.
#[derive(Debug)]
struct GruCell {
    w_ih: Tensor,
    w_hh: Tensor,
    b_ih: Tensor,
    b_hh: Tensor,
}

impl GruCell {
    fn new(path: nn::Path, input: i64, hidden: i64) -> Self {
        let bound = 1.0 / (hidden as f64).sqrt();
        let init = nn::Init::Uniform {
            lo: -bound,
            up: bound,
        };
        Self {
            w_ih: path.var("weight_ih", &[3 * hidden, input], init),
            w_hh: path.var("weight_hh", &[3 * hidden, hidden], init),
            b_ih: path.var("bias_ih", &[3 * hidden], init),
            b_hh: path.var("bias_hh", &[3 * hidden], init),
        }
    }

    fn step(&self, input: &Tensor, h: &Tensor) -> Tensor {
        precision::gru_cell(input, h, &self.w_ih, &self.w_hh, &self.b_ih, &self.b_hh)
    }
}

/// The RSSM's networks.
#[derive(Debug)]
pub struct Rssm {
    /// `[s, a] -> hidden`, ELU, feeding the GRU.
    input: nn::Linear,
    gru: GruCell,
    prior_hidden: nn::Linear,
    prior_out: nn::Linear,
    /// `[h, embed] -> hidden`; its weight is split in `observe` so the
    /// embedding half runs as one batched GEMM over the whole sequence.
    post_hidden: nn::Linear,
    post_out: nn::Linear,
    stoch: i64,
    belief: i64,
    action: i64,
    min_std: f64,
}

impl Rssm {
    /// Builds the RSSM under `path`.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        path: nn::Path,
        stoch: i64,
        belief: i64,
        hidden: i64,
        action: i64,
        embed: i64,
        min_std: f64,
    ) -> Self {
        Self {
            input: linear(&path / "input", stoch + action, hidden),
            gru: GruCell::new(&path / "gru", hidden, belief),
            prior_hidden: linear(&path / "prior_hidden", belief, hidden),
            prior_out: linear(&path / "prior_out", hidden, 2 * stoch),
            post_hidden: linear(&path / "post_hidden", belief + embed, hidden),
            post_out: linear(&path / "post_out", hidden, 2 * stoch),
            stoch,
            belief,
            action,
            min_std,
        }
    }

    /// Width of `h`.
    pub fn belief_size(&self) -> i64 {
        self.belief
    }

    /// Width of `s`.
    pub fn stoch_size(&self) -> i64 {
        self.stoch
    }

    /// Width of `a`.
    pub fn action_size(&self) -> i64 {
        self.action
    }

    fn stats(&self, raw: &Tensor) -> NormalStats {
        let parts = raw.chunk(2, -1);
        NormalStats {
            mean: parts[0].shallow_clone(),
            std: parts[1].softplus() + self.min_std,
        }
    }

    /// The prior `p(s_t | h_t)` for any leading shape of `h`.
    pub fn prior(&self, h: &Tensor) -> NormalStats {
        let hidden = precision::apply_linear(&self.prior_hidden, h).elu();
        self.stats(&precision::apply_linear(&self.prior_out, &hidden))
    }

    /// The deterministic transition `h' = GRU(h, elu(W [s, a]))` (eq. 16).
    pub fn transition(&self, h: &Tensor, s: &Tensor, action: &Tensor) -> Tensor {
        let x = precision::apply_linear(&self.input, &Tensor::cat(&[s, action], -1)).elu();
        self.gru.step(&x, h)
    }

    /// One prior step: `h' = GRU(h, [s, a])`, `s' ~ p(s'|h')` by
    /// reparameterisation. Returns `(h', s', prior stats)`.
    pub fn img_step(
        &self,
        h: &Tensor,
        s: &Tensor,
        action: &Tensor,
    ) -> (Tensor, Tensor, NormalStats) {
        let h = self.transition(h, s, action);
        let prior = self.prior(&h);
        let s = &prior.mean + prior.std.randn_like() * &prior.std;
        (h, s, prior)
    }

    /// One posterior step for acting: `h' = GRU(h, [s, a])`, then
    /// `s' ~ q(s'|h', e)` for the embedding `e` of the new observation.
    /// Returns `(h', s', posterior stats)`.
    pub fn obs_step(
        &self,
        h: &Tensor,
        s: &Tensor,
        action: &Tensor,
        embed: &Tensor,
    ) -> (Tensor, Tensor, NormalStats) {
        let h = self.transition(h, s, action);
        let hidden = precision::apply_linear(&self.post_hidden, &Tensor::cat(&[&h, embed], -1));
        let raw = precision::apply_linear(&self.post_out, &hidden.elu());
        let post = self.stats(&raw);
        let s = &post.mean + post.std.randn_like() * &post.std;
        (h, s, post)
    }

    /// Posterior rollout over a sequence (eq. 16). `actions[t]` is the action
    /// taken before `embed[t]` was observed (zeros state before t = 0).
    /// Inputs `[L, B, A]` and `[L, B, E]`; returns `h`, sampled `s`, and the
    /// posterior and prior stats, each `[L, B, ..]`.
    pub fn observe(&self, embed: &Tensor, actions: &Tensor, h0: &Tensor, s0: &Tensor) -> Observed {
        let steps = embed.size()[0];
        // Everything that does not depend on the recurrence runs batched over
        // the sequence: the action half of the GRU input layer and the
        // embedding half of the posterior layer (same sums as the concatenated
        // layers, grouped differently).
        let w_in = &self.input.ws;
        let w_in_s = w_in.narrow(1, 0, self.stoch);
        let action_part = precision::linear(
            actions,
            &w_in.narrow(1, self.stoch, self.action),
            self.input.bs.as_ref(),
        );
        let w_post = &self.post_hidden.ws;
        let w_post_h = w_post.narrow(1, 0, self.belief);
        let embed_width = w_post.size()[1] - self.belief;
        let embed_part = precision::linear(
            embed,
            &w_post.narrow(1, self.belief, embed_width),
            self.post_hidden.bs.as_ref(),
        );
        let (mut h, mut s) = (h0.shallow_clone(), s0.shallow_clone());
        let (mut hs, mut ss, mut post_raw) = (Vec::new(), Vec::new(), Vec::new());
        for t in 0..steps {
            let x = (precision::linear(&s, &w_in_s, None) + action_part.get(t)).elu();
            h = self.gru.step(&x, &h);
            let hidden = (precision::linear(&h, &w_post_h, None) + embed_part.get(t)).elu();
            let raw = precision::apply_linear(&self.post_out, &hidden);
            let post = self.stats(&raw);
            s = &post.mean + post.std.randn_like() * &post.std;
            hs.push(h.shallow_clone());
            ss.push(s.shallow_clone());
            post_raw.push(raw);
        }
        let beliefs = Tensor::stack(&hs, 0);
        let posterior = self.stats(&Tensor::stack(&post_raw, 0));
        // The prior depends only on h_t, so it runs once over all steps.
        let prior = self.prior(&beliefs);
        Observed {
            beliefs,
            stochs: Tensor::stack(&ss, 0),
            posterior,
            prior,
        }
    }
}

/// The result of [`Rssm::observe`], every tensor `[L, B, ..]` (time-major,
/// as the scan makes them); the world model hands it on batch-major
/// (`batch_major`), so every caller outside the scan sees `[B, L, ..]`.
#[derive(Debug)]
pub struct Observed {
    /// Beliefs `h_t`.
    pub beliefs: Tensor,
    /// Posterior samples `s_t`.
    pub stochs: Tensor,
    /// Posterior `q(s_t | h_t, o_t)`.
    pub posterior: NormalStats,
    /// Prior `p(s_t | h_t)`.
    pub prior: NormalStats,
}

impl Observed {
    /// The same tensors as batch-major `[B, L, ..]` views (no copy).
    pub fn batch_major(self) -> Observed {
        let swap = |t: Tensor| t.transpose(0, 1);
        let stats = |n: NormalStats| NormalStats {
            mean: swap(n.mean),
            std: swap(n.std),
        };
        Observed {
            beliefs: swap(self.beliefs),
            stochs: swap(self.stochs),
            posterior: stats(self.posterior),
            prior: stats(self.prior),
        }
    }
}
