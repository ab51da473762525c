#!/usr/bin/env python3
"""PyTorch reference of one DRIVE learner iteration, for `drive bench learner`.

What it is
    Our own PyTorch version of the update that drive's native learner runs in
    `bench_drive` (src/bench/learner.rs): one world-model update
    (`WorldModel::train_step`) followed by one DRIVE behavior update
    (`Agent::behavior_step`), on random data at the paper's sizes (Table 2).
    `drive bench learner` runs it beside drive's learner at the same thread
    count and reports the ratio of seconds per iteration.

What it mirrors (layer shapes, losses, backward passes and optimizer steps,
so the FLOPs, not bitwise values)
    src/world_model/codec.rs   conv encoder 32-64-128-256 (k4 s2, ReLU) to a
                               1024 embedding; decoder dense 1024, then
                               transposed convs 128-64-32-3 (k5 k5 k6 k6, s2)
    src/world_model/rssm.rs    RSSM: elu(Linear[s, a]) into a GRU cell (belief
                               200), prior and posterior heads (200 hidden,
                               stoch 30, std softplus + 0.1)
    src/world_model/model.rs   the ELBO of eq. 16: Normal(mu, 1) pixel
                               log-likelihood, learned-std reward head
                               (3x300 ELU, std softplus + 0.1), KL summed over
                               the state, meaned, clamped at 3 free nats; Adam
                               lr 6e-4, eps 1e-7, clip 150
    src/agent/mod.rs,          DRIVE behavior (Algorithm 1): first action from
    src/agent/config.rs,       the posterior q_phi (branching), H=15 imagined
    src/behavior/objective.rs, steps with actions from pi_theta through the
    src/behavior/distributions.rs  frozen world model (N=1), sampled rewards
                               read at x_{t+1..t+H}, bootstrap from p_psi at
                               (x_{t+H}, a_{t+H}), q(U|x,a) of eq. 12, J_U with
                               u = exp, J_KL1 (Beta KL) and J_KL2 (Normal KL),
                               loss of eq. 14, then the closed-form value loss
                               of eq. 13; Beta heads softplus + 1 with
                               LayerNorm on every hidden layer, value head
                               with LayerNorm on the first; two Adams, lr 8e-5,
                               eps 1e-7, clip 100
    src/nn/mlp.rs, src/nn/adam.rs, src/nn/dist.rs  the MLP, Adam with global
                               norm clipping, the Normal closed forms

CLI (parsed by src/bench/learner.rs; keep it)
    python tools/bench/ref_drive.py --iters N --threads T --device cpu|cuda
        --B 50 --L 50 [--tuned] [--variant auto|NAME] [--probe-iters 1]
        [--compile-budget 300] [--flops]
    One warm-up iteration, then N timed iterations.

    Without --tuned the variant is `plain`: eager fp32, NCHW, the RSSM written
    step by step as in Dreamer, the default torch.optim.Adam. --tuned is what a
    PyTorch user who knows the tricks would field: the time-independent GEMMs
    of the posterior rollout hoisted out of the loop, fused Adam where the
    device supports it, and on top of that channels-last convolutions, bf16
    autocast (only where the hardware has bf16 units: avx512_bf16 / amx_bf16
    on the CPU, AMP on CUDA) and torch.compile (dropped, and said so, when it
    fails or runs past --compile-budget seconds). `--variant auto` (the
    default for --tuned) times each applicable variant for one warm-up plus
    --probe-iters iterations and keeps the fastest; `--variant NAME` picks one
    (plain, channels_last, channels_last+bf16, channels_last+compile,
    channels_last+bf16+compile; on CUDA without bf16, fp16 for bf16).

Printed
    A line `ref_drive: warm-up ...` with the first iteration's losses
    (wm_loss=, recon=, reward_ll=, kl=, actor_loss=, value_loss=) and the
    parameter counts of every part, one `ref_drive: probe ...` line per
    variant timed by --variant auto, then one line with
    spi_model=<s> spi_behavior=<s> spi_total=<s> (medians over the N
    iterations; model = world-model update, behavior = behavior update) and
    variant=, tuned=, device=, threads=, B=, L=, iters=, torch=, cpu_flags=
    (which of avx2, avx512f, avx512_bf16, amx_tile, amx_bf16 /proc/cpuinfo
    lists), bf16= (hardware bf16 units: yes/no), compile= (off, ok:<warm-up
    s>, timeout><budget>s, failed:<error>, unavailable:<why>; whether the
    chosen variant compiles is in its name), rssm= (stepwise/hoisted), adam=
    (for-loop/foreach/fused), wm_params=, agent_params=, peak_rss_mib=
    (ru_maxrss of this process, MiB, variant probes included).
"""

import argparse
import math
import os
import platform
import resource
import shutil
import signal
import statistics
import sys
import time

import torch
import torch.nn as nn
import torch.nn.functional as F

# Sizes and hyperparameters: drive's defaults (WorldModelConfig::default,
# AgentConfig::default) as bench_drive builds them (action_dim 6).
ACTION = 6
STOCH = 30
BELIEF = 200
HIDDEN = 200
DEPTH = 32  # cnn_depth: conv channels d, 2d, 4d, 8d
EMBED = 32 * DEPTH  # 8d channels x 2 x 2 out of the conv encoder
FEATURES = BELIEF + STOCH
UNITS, LAYERS = 300, 3


def set_sizes(depth, stoch, belief, units, layers):
    """The sizes `drive bench learner --cnn-depth .. --units ..` times (the
    classes below read these globals when they are built)."""
    global DEPTH, EMBED, STOCH, BELIEF, HIDDEN, FEATURES, UNITS, LAYERS
    DEPTH, STOCH, BELIEF, HIDDEN = depth, stoch, belief, belief
    EMBED, FEATURES = 32 * depth, belief + stoch
    UNITS, LAYERS = units, layers
HORIZON, TRAJECTORIES, GAMMA = 15, 1, 0.99
STATE_MIN_STD, REWARD_MIN_STD, VALUE_MIN_STD = 0.1, 0.1, 1e-3
FREE_NATS = 3.0
WM_LR, WM_CLIP = 6e-4, 150.0
ACTOR_LR, ACTOR_CLIP = 8e-5, 100.0
VALUE_LR, VALUE_CLIP = 8e-5, 100.0
ADAM_EPS = 1e-7
HALF_LOG_2PI = 0.5 * math.log(2.0 * math.pi)
LN2 = math.log(2.0)

VARIANTS = [
    "plain",
    "channels_last",
    "channels_last+bf16",
    "channels_last+compile",
    "channels_last+bf16+compile",
]
CPU_FLAGS_OF_INTEREST = ["avx2", "avx512f", "avx512_bf16", "amx_tile", "amx_bf16"]


# ----------------------------------------------------------------------------
# Closed forms (src/nn/dist.rs, src/behavior/distributions.rs)


def normal_log_prob(x, mean, std):
    z = (x - mean) / std
    return -0.5 * z * z - std.log() - HALF_LOG_2PI


def normal_kl(m1, s1, m2, s2):
    """KL(N(m1, s1) || N(m2, s2)), elementwise."""
    ratio = (s1 / s2).square()
    return 0.5 * (ratio + ((m1 - m2) / s2).square() - 1.0 - ratio.log())


def normal_cross_entropy(mq, sq, mp, sp):
    """E_{N(mq, sq)}[-log N(U; mp, sp)], elementwise."""
    return sp.log() + HALF_LOG_2PI + 0.5 * ((sq / sp).square() + ((mq - mp) / sp).square())


def beta_from_raw(raw):
    """Concentrations softplus(raw) + 1, alpha half first."""
    alpha, beta = (F.softplus(raw.float()) + 1.0).chunk(2, -1)
    return alpha, beta


def log_beta_fn(a, b):
    return torch.lgamma(a) + torch.lgamma(b) - torch.lgamma(a + b)


def beta_kl(a1, b1, a2, b2):
    """KL(Beta(a1, b1) || Beta(a2, b2)), elementwise."""
    return (
        log_beta_fn(a2, b2)
        - log_beta_fn(a1, b1)
        + (a1 - a2) * torch.digamma(a1)
        + (b1 - b2) * torch.digamma(b1)
        + (a2 - a1 + b2 - b1) * torch.digamma(a1 + b1)
    )


def beta_entropy(a, b):
    """Entropy of the action 2x - 1 on [-1, 1], elementwise."""
    total = a + b
    unit = (
        log_beta_fn(a, b)
        - (a - 1.0) * torch.digamma(a)
        - (b - 1.0) * torch.digamma(b)
        + (total - 2.0) * torch.digamma(total)
    )
    return unit + LN2


def beta_rsample(a, b):
    """Reparameterised action on [-1, 1]: X / (X + Y) with X ~ Gamma(a),
    Y ~ Gamma(b), as drive does it (`_standard_gamma` carries the implicit
    gradient into each concentration)."""
    x = torch._standard_gamma(a)
    y = torch._standard_gamma(b)
    return 2.0 * x / (x + y) - 1.0


def summed_entropy(a, b):
    """Reported only: no graph (drive computes it the same way)."""
    with torch.no_grad():
        return beta_entropy(a.detach(), b.detach()).sum(-1)


# ----------------------------------------------------------------------------
# Networks


class Mlp(nn.Module):
    """[Linear -> (LayerNorm) -> ELU] x 3 -> Linear, as src/nn/mlp.rs."""

    def __init__(self, inp, out, layer_norm="none"):
        super().__init__()
        layers, width = [], inp
        for k in range(LAYERS):
            layers.append(nn.Linear(width, UNITS))
            if layer_norm == "all" or (layer_norm == "first" and k == 0):
                layers.append(nn.LayerNorm(UNITS))
            layers.append(nn.ELU())
            width = UNITS
        layers.append(nn.Linear(width, out))
        self.net = nn.Sequential(*layers)

    def forward(self, x):
        return self.net(x)


class Encoder(nn.Module):
    """[N, 3, 64, 64] -> [N, 32 d] (1024 at the paper's d = 32)."""

    def __init__(self):
        super().__init__()
        chans, layers = [3, DEPTH, 2 * DEPTH, 4 * DEPTH, 8 * DEPTH], []
        for cin, cout in zip(chans[:-1], chans[1:]):
            layers += [nn.Conv2d(cin, cout, 4, stride=2), nn.ReLU()]
        self.net = nn.Sequential(*layers)

    def forward(self, x):
        return self.net(x).flatten(1)


class Decoder(nn.Module):
    """[N, 230] -> image means [N, 3, 64, 64] (1x1 -> 5 -> 13 -> 30 -> 64)."""

    def __init__(self, channels_last=False):
        super().__init__()
        d = DEPTH
        self.dense = nn.Linear(FEATURES, EMBED)
        self.net = nn.Sequential(
            nn.ConvTranspose2d(EMBED, 4 * d, 5, stride=2),
            nn.ReLU(),
            nn.ConvTranspose2d(4 * d, 2 * d, 5, stride=2),
            nn.ReLU(),
            nn.ConvTranspose2d(2 * d, d, 6, stride=2),
            nn.ReLU(),
            nn.ConvTranspose2d(d, 3, 6, stride=2),
        )
        self.channels_last = channels_last

    def forward(self, features):
        x = self.dense(features).reshape(-1, EMBED, 1, 1)
        if self.channels_last:
            x = x.contiguous(memory_format=torch.channels_last)
        return self.net(x)


class Rssm(nn.Module):
    """Transition, prior and posterior of src/world_model/rssm.rs."""

    def __init__(self):
        super().__init__()
        self.input = nn.Linear(STOCH + ACTION, HIDDEN)
        self.gru = nn.GRUCell(HIDDEN, BELIEF)
        self.prior_hidden = nn.Linear(BELIEF, HIDDEN)
        self.prior_out = nn.Linear(HIDDEN, 2 * STOCH)
        self.post_hidden = nn.Linear(BELIEF + EMBED, HIDDEN)
        self.post_out = nn.Linear(HIDDEN, 2 * STOCH)

    @staticmethod
    def stats(raw):
        mean, pre = raw.float().chunk(2, -1)
        return mean, F.softplus(pre) + STATE_MIN_STD

    def gru_step(self, x, h):
        # Under CPU autocast the cell's input may come back in bf16 while the
        # belief is fp32: give the cell one dtype.
        return self.gru(x.to(h.dtype), h)

    def transition(self, h, s, a):
        return self.gru_step(F.elu(self.input(torch.cat([s, a], -1))), h)

    def prior_raw(self, h):
        return self.prior_out(F.elu(self.prior_hidden(h)))

    def post_raw(self, h, e):
        return self.post_out(F.elu(self.post_hidden(torch.cat([h, e], -1))))


class ObsCell(nn.Module):
    """One posterior step with the time-independent halves of the input and
    posterior layers precomputed (`act_part`, `emb_part`), as drive's
    `Rssm::observe` groups them. Same sums, fewer small GEMMs."""

    def __init__(self, rssm):
        super().__init__()
        self.rssm = rssm

    def forward(self, h, s, act_part, emb_part):
        r = self.rssm
        x = F.elu(F.linear(s, r.input.weight[:, :STOCH]) + act_part)
        h = r.gru_step(x, h)
        raw = r.post_out(F.elu(F.linear(h, r.post_hidden.weight[:, :BELIEF]) + emb_part))
        mean, std = Rssm.stats(raw)
        s = mean + std * torch.randn_like(std)
        return h, s, raw


class ImgCell(nn.Module):
    """One prior step: h' = GRU(h, elu(W[s, a])), s' ~ p(s'|h')."""

    def __init__(self, rssm):
        super().__init__()
        self.rssm = rssm

    def forward(self, h, s, a):
        r = self.rssm
        h = r.transition(h, s, a)
        mean, std = Rssm.stats(r.prior_raw(h))
        s = mean + std * torch.randn_like(std)
        return h, s


def count(module):
    return sum(p.numel() for p in module.parameters())


# ----------------------------------------------------------------------------
# The machine


def cpu_flags():
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("flags"):
                    have = set(line.split(":", 1)[1].split())
                    return [f for f in CPU_FLAGS_OF_INTEREST if f in have]
    except OSError:
        pass
    return []


def bf16_units(device, flags):
    """Whether bf16 autocast has hardware behind it, and its dtype."""
    if device.type == "cuda":
        return True, (torch.bfloat16 if torch.cuda.is_bf16_supported() else torch.float16)
    return ("avx512_bf16" in flags or "amx_bf16" in flags), torch.bfloat16


def compile_available(device):
    if not hasattr(torch, "compile"):
        return False, "no_torch_compile"
    if device.type == "cpu":
        cxx = os.environ.get("CXX", "g++")
        if shutil.which(cxx) is None and shutil.which("c++") is None:
            return False, "no_cxx_compiler"
    else:
        try:
            import triton  # noqa: F401
        except Exception:
            return False, "no_triton"
    return True, "ok"


class CompileTimeout(Exception):
    pass


def _on_alarm(signum, frame):
    raise CompileTimeout()


def sync(device):
    if device.type == "cuda":
        torch.cuda.synchronize(device)


# ----------------------------------------------------------------------------
# The learner


class Learner:
    """World model + DRIVE agent + optimisers + one random batch."""

    def __init__(self, variant, device, B, L, amp_dtype, seed=0):
        self.variant = variant
        self.device = device
        self.B, self.L = B, L
        self.tuned = variant != "plain"
        self.channels_last = "channels_last" in variant
        self.amp_dtype = amp_dtype if "bf16" in variant else None
        self.compiled = "compile" in variant
        torch.manual_seed(seed)

        # World model (src/world_model/model.rs).
        self.encoder = Encoder().to(device)
        self.decoder = Decoder(self.channels_last).to(device)
        self.rssm = Rssm().to(device)
        self.reward_head = Mlp(FEATURES, 2).to(device)
        if self.channels_last:
            self.encoder.to(memory_format=torch.channels_last)
            self.decoder.to(memory_format=torch.channels_last)
        self.wm_modules = [self.encoder, self.decoder, self.rssm, self.reward_head]
        self.wm_params = [p for m in self.wm_modules for p in m.parameters()]

        # Agent (src/agent/mod.rs): Beta heads with LayerNorm on every hidden
        # layer, the Normal value head with LayerNorm on the first.
        self.policy = Mlp(FEATURES, 2 * ACTION, "all").to(device)
        self.posterior = Mlp(FEATURES, 2 * ACTION, "all").to(device)
        self.value = Mlp(FEATURES + ACTION, 2, "first").to(device)
        self.actor_params = list(self.policy.parameters()) + list(self.posterior.parameters())
        self.value_params = list(self.value.parameters())

        self.adam_kind = "for-loop"
        self.wm_opt = self._adam(self.wm_params, WM_LR)
        self.actor_opt = self._adam(self.actor_params, ACTOR_LR)
        self.value_opt = self._adam(self.value_params, VALUE_LR)
        # fp16 (CUDA without bf16) needs loss scaling; bf16 does not.
        use_scaler = self.amp_dtype == torch.float16
        self.scalers = {
            k: torch.amp.GradScaler("cuda", enabled=use_scaler) for k in ("wm", "actor", "value")
        }

        # The batch as replay hands it out: float pixels x/255 - 0.5, NCHW.
        g = torch.Generator(device="cpu").manual_seed(seed + 1)
        self.obs = (torch.rand(L, B, 3, 64, 64, generator=g) - 0.5).to(device)
        self.actions = (torch.rand(L, B, ACTION, generator=g) * 2.0 - 1.0).to(device)
        self.rewards = torch.rand(L, B, generator=g).to(device)
        self.discounts = torch.tensor([GAMMA**k for k in range(HORIZON)], device=device)

        # What the steps call: the modules, or their compiled versions.
        self.obs_cell = ObsCell(self.rssm)
        self.img_cell = ImgCell(self.rssm)
        self.f = {
            "encoder": self.encoder,
            "decoder": self.decoder,
            "reward": self.reward_head,
            "policy": self.policy,
            "posterior": self.posterior,
            "value": self.value,
            "obs_cell": self.obs_cell,
            "img_cell": self.img_cell,
        }
        if self.compiled:
            self.f = {k: torch.compile(m, dynamic=False) for k, m in self.f.items()}

    def _adam(self, params, lr):
        if self.tuned:
            try:
                opt = torch.optim.Adam(params, lr=lr, eps=ADAM_EPS, fused=True)
                self.adam_kind = "fused"
                return opt
            except (RuntimeError, TypeError, ValueError):
                opt = torch.optim.Adam(params, lr=lr, eps=ADAM_EPS, foreach=True)
                self.adam_kind = "foreach"
                return opt
        return torch.optim.Adam(params, lr=lr, eps=ADAM_EPS)

    def autocast(self):
        return torch.autocast(
            self.device.type,
            dtype=self.amp_dtype or torch.bfloat16,
            enabled=self.amp_dtype is not None,
        )

    def _update(self, which, opt, loss, params, clip):
        """zero_grad, backward, clip the global L2 norm, Adam step
        (src/nn/adam.rs: Adam::backward_step)."""
        scaler = self.scalers[which]
        opt.zero_grad(set_to_none=True)
        scaler.scale(loss).backward()
        scaler.unscale_(opt)
        norm = nn.utils.clip_grad_norm_(params, clip)
        scaler.step(opt)
        scaler.update()
        return norm

    # -- world model: WorldModel::train_step ---------------------------------

    def observe(self, embed, actions):
        """Posterior rollout from the zero state (eq. 16). Returns beliefs,
        posterior samples, posterior raw and prior raw outputs, [L, B, ..]."""
        L, B = self.L, self.B
        h = torch.zeros(B, BELIEF, device=self.device)
        s = torch.zeros(B, STOCH, device=self.device)
        hs, ss, post, prior = [], [], [], []
        if not self.tuned:
            # Dreamer's obs_step, one step at a time.
            r = self.rssm
            for t in range(L):
                h = r.transition(h, s, actions[t])
                prior.append(r.prior_raw(h))
                raw = r.post_raw(h, embed[t])
                mean, std = Rssm.stats(raw)
                s = mean + std * torch.randn_like(std)
                hs.append(h)
                ss.append(s)
                post.append(raw)
            return torch.stack(hs), torch.stack(ss), torch.stack(post), torch.stack(prior)
        # As drive's Rssm::observe: the action half of the input layer and the
        # embedding half of the posterior layer run once over the sequence,
        # the prior once over all beliefs after the loop.
        r = self.rssm
        act_part = F.linear(actions, r.input.weight[:, STOCH:], r.input.bias)
        emb_part = F.linear(embed, r.post_hidden.weight[:, BELIEF:], r.post_hidden.bias)
        cell = self.f["obs_cell"]
        for t in range(L):
            h, s, raw = cell(h, s, act_part[t], emb_part[t])
            hs.append(h)
            ss.append(s)
            post.append(raw)
        beliefs = torch.stack(hs)
        return beliefs, torch.stack(ss), torch.stack(post), r.prior_raw(beliefs)

    def model_step(self):
        L, B = self.L, self.B
        with self.autocast():
            x = self.obs.flatten(0, 1)
            if self.channels_last:
                x = x.contiguous(memory_format=torch.channels_last)
            embed = self.f["encoder"](x).unflatten(0, (L, B))
            beliefs, stochs, post_raw, prior_raw = self.observe(embed, self.actions)
            features = torch.cat([beliefs.to(stochs.dtype), stochs], -1)
            per_step = 1.0 / (L * B)
            # Normal(mu, 1) log-likelihood summed over pixels, mean over steps.
            mu = self.f["decoder"](features.flatten(0, 1)).float()
            squared = F.mse_loss(mu, x.float(), reduction="sum") * per_step
            recon = -0.5 * squared - HALF_LOG_2PI * (3 * 64 * 64)
            # Reward head (kappa = 0 in the bench: no target noise).
            r_mean, r_pre = self.f["reward"](features).float().chunk(2, -1)
            r_std = F.softplus(r_pre.squeeze(-1)) + REWARD_MIN_STD
            reward_ll = normal_log_prob(self.rewards, r_mean.squeeze(-1), r_std).mean()
            # KL(q || p) summed over the state, mean over steps, free nats.
            qm, qs = Rssm.stats(post_raw)
            pm, ps = Rssm.stats(prior_raw)
            kl = normal_kl(qm, qs, pm, ps).sum(-1).mean()
            loss = -(recon + reward_ll) + kl.clamp_min(FREE_NATS)
        self._update("wm", self.wm_opt, loss, self.wm_params, WM_CLIP)
        starts = (beliefs.detach().flatten(0, 1).float(), stochs.detach().flatten(0, 1).float())
        return starts, {"wm_loss": loss, "recon": recon, "reward_ll": reward_ll, "kl": kl}

    # -- behavior: Agent::behavior_step --------------------------------------

    def behavior_step(self, starts):
        frozen = self.wm_params + self.value_params
        for p in frozen:
            p.requires_grad_(False)
        try:
            with self.autocast():
                terms = self._behavior_terms(starts)
            actor_loss = terms["actor_loss"]
            self._update("actor", self.actor_opt, actor_loss, self.actor_params, ACTOR_CLIP)
        finally:
            for p in frozen:
                p.requires_grad_(True)
        # The value distribution fits q(U|x_t, a_t) at the action taken
        # (eq. 13, closed form), a_t and q detached.
        with self.autocast():
            vm, vpre = self.f["value"](torch.cat([terms["x0"], terms["a0"].detach()], -1)).float().chunk(2, -1)
            vs = F.softplus(vpre.squeeze(-1)) + VALUE_MIN_STD
            value_loss = normal_cross_entropy(
                terms["q_mean"].detach(), terms["q_std"].detach(), vm.squeeze(-1), vs
            ).mean()
        self._update("value", self.value_opt, value_loss, self.value_params, VALUE_CLIP)
        return {"actor_loss": actor_loss, "value_loss": value_loss, "kl1": terms["kl1"], "kl2": terms["kl2"]}

    def _value_dist(self, x, a):
        mean, pre = self.f["value"](torch.cat([x, a], -1)).float().chunk(2, -1)
        return mean.squeeze(-1), F.softplus(pre.squeeze(-1)) + VALUE_MIN_STD

    def _behavior_terms(self, starts):
        h0, s0 = starts
        n, batch = TRAJECTORIES, h0.shape[0]
        x0 = torch.cat([h0, s0], -1)
        # Branching: the first action from q_phi, J_KL1 = KL(q_phi || pi_theta) (eq. 9).
        pa, pb = beta_from_raw(self.f["policy"](x0))
        qa, qb = beta_from_raw(self.f["posterior"](x0))
        kl1 = beta_kl(qa, qb, pa, pb).sum(-1)
        first_entropy = summed_entropy(qa, qb)
        a0 = beta_rsample(qa, qb)

        # H imagined steps under pi_theta; the reward of a_{t+k} read at x_{t+k+1}.
        h, s, a = h0.repeat(n, 1), s0.repeat(n, 1), a0.repeat(n, 1)
        means, stds, alphas, betas = [], [], [], []
        x = None
        for _ in range(HORIZON):
            h, s = self.f["img_cell"](h, s, a)
            x = torch.cat([h.to(s.dtype), s], -1)
            rm, rpre = self.f["reward"](x).float().chunk(2, -1)
            means.append(rm.squeeze(-1))
            stds.append(F.softplus(rpre.squeeze(-1)) + REWARD_MIN_STD)
            al, be = beta_from_raw(self.f["policy"](x))
            alphas.append(al.detach())
            betas.append(be.detach())
            a = beta_rsample(al, be)
        reward_std = torch.stack(stds)
        rewards = torch.stack(means) + reward_std * torch.randn_like(reward_std)  # Algorithm 1: sample rewards
        reward_sum = (rewards * self.discounts[:, None]).sum(0).reshape(n, batch)  # R_<H (eq. 10)
        policy_entropy = summed_entropy(torch.stack(alphas), torch.stack(betas))

        # Bootstrap U_{t+H} ~ p_psi(U|x_{t+H}, a_{t+H}); targets (eq. 10); q(U|x_t, a_t) (eq. 12).
        em, es = self._value_dist(x, a)
        em, es = em.reshape(n, batch), es.reshape(n, batch)
        disc = GAMMA**HORIZON
        targets = reward_sum + disc * (em + es * torch.randn_like(es))
        shifted = reward_sum + disc * em
        q_mean = shifted.mean(0)
        spread = (shifted - q_mean.unsqueeze(0)).square().mean(0)
        q_std = (es.square().mean(0) * disc * disc + spread).sqrt()
        j_u = targets.mean(0)  # u = exp: log u(U) = U
        # J_KL2 = KL(q || p_psi(U|x_t, a_t)), psi frozen, gradient into a_t.
        sm, ss = self._value_dist(x0, a0)
        kl2 = normal_kl(q_mean, q_std, sm, ss)
        actor_loss = (-j_u + kl1 + kl2).mean()  # eq. 14
        return {
            "actor_loss": actor_loss,
            "x0": x0,
            "a0": a0,
            "q_mean": q_mean,
            "q_std": q_std,
            "kl1": kl1.mean(),
            "kl2": kl2.mean(),
            "entropy": (first_entropy.mean(), policy_entropy.mean()),
        }

    def iteration(self):
        """One timed iteration: (model seconds, behavior seconds, losses)."""
        d = self.device
        sync(d)
        t0 = time.perf_counter()
        starts, wm_terms = self.model_step()
        sync(d)
        t1 = time.perf_counter()
        ag_terms = self.behavior_step(starts)
        sync(d)
        t2 = time.perf_counter()
        return t1 - t0, t2 - t1, {**wm_terms, **ag_terms}

    def parameter_counts(self):
        return {
            "encoder": count(self.encoder),
            "decoder": count(self.decoder),
            "rssm": count(self.rssm),
            "reward": count(self.reward_head),
            "policy": count(self.policy),
            "posterior": count(self.posterior),
            "value": count(self.value),
        }


# ----------------------------------------------------------------------------
# Driver


def parse_args(argv):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--iters", type=int, default=3, help="timed iterations after one warm-up")
    p.add_argument("--threads", type=int, default=2, help="intra-op threads")
    p.add_argument("--device", default="cpu", help="cpu, cuda or cuda:N")
    p.add_argument("--B", type=int, default=50, help="sequences per batch")
    p.add_argument("--L", type=int, default=50, help="steps per sequence")
    p.add_argument("--tuned", action="store_true", help="field the tricks (see --variant)")
    p.add_argument("--variant", default=None, help="auto (default with --tuned) or one of " + ", ".join(VARIANTS))
    p.add_argument("--probe-iters", type=int, default=1, help="timed iterations per variant under --variant auto")
    p.add_argument("--compile-budget", type=int, default=300, help="seconds allowed for torch.compile's warm-up")
    p.add_argument("--flops", action="store_true", help="count the FLOPs of one iteration and exit")
    p.add_argument("--cnn-depth", type=int, default=32, help="conv depth d (channels d, 2d, 4d, 8d)")
    p.add_argument("--stoch", type=int, default=30, help="stochastic state width")
    p.add_argument("--belief", type=int, default=200, help="belief width (and RSSM hidden units)")
    p.add_argument("--units", type=int, default=300, help="units of every MLP layer")
    p.add_argument("--layers", type=int, default=3, help="hidden layers of every MLP")
    a = p.parse_args(argv)
    if min(a.cnn_depth, a.stoch, a.belief, a.units, a.layers) < 1:
        p.error("--cnn-depth, --stoch, --belief, --units and --layers must be at least 1")
    set_sizes(a.cnn_depth, a.stoch, a.belief, a.units, a.layers)
    if a.iters < 1 or a.threads < 1 or a.B < 1 or a.L < 1 or a.probe_iters < 1:
        p.error("--iters, --threads, --B, --L and --probe-iters must be at least 1")
    if a.variant is None:
        a.variant = "auto" if a.tuned else "plain"
    if a.variant != "plain":
        a.tuned = True
    if a.variant != "auto" and a.variant not in VARIANTS:
        p.error(f"--variant must be auto or one of {', '.join(VARIANTS)}")
    return a


def fmt(x):
    return f"{float(x):.6g}"


def warm_up(learner, budget):
    """The first iteration, under an alarm when it compiles. Returns its
    losses and seconds; raises CompileTimeout past the budget."""
    t0 = time.perf_counter()
    if learner.compiled:
        old = signal.signal(signal.SIGALRM, _on_alarm)
        signal.alarm(max(1, budget))
    try:
        _, _, terms = learner.iteration()
    finally:
        if learner.compiled:
            signal.alarm(0)
            signal.signal(signal.SIGALRM, old)
    return terms, time.perf_counter() - t0


def timed_out(e):
    seen = set()
    while e is not None and id(e) not in seen:
        if isinstance(e, CompileTimeout) or "CompileTimeout" in str(e):
            return True
        seen.add(id(e))
        e = e.__cause__ or e.__context__
    return False


def check_finite(terms):
    values = {k: float(v.detach()) for k, v in terms.items() if torch.is_tensor(v)}
    bad = [k for k, v in values.items() if not math.isfinite(v)]
    if bad:
        raise RuntimeError(f"non-finite losses after the warm-up: {bad} ({values})")
    return values


def reset_compiler():
    try:
        torch._dynamo.reset()
    except Exception:
        pass


def main(argv):
    a = parse_args(argv)
    torch.set_num_threads(a.threads)
    try:
        torch.set_num_interop_threads(1)
    except RuntimeError:
        pass
    device = torch.device(a.device)
    if device.type == "cuda":
        if not torch.cuda.is_available():
            raise SystemExit("ref_drive: --device cuda but torch sees no CUDA device")
        if a.tuned:
            torch.backends.cudnn.benchmark = True
    flags = cpu_flags()
    has_bf16, amp_dtype = bf16_units(device, flags)
    amp_name = "bf16" if amp_dtype == torch.bfloat16 else "fp16"
    can_compile, compile_why = compile_available(device)
    try:
        # Four MLP heads share Mlp.forward, and auto may build two compiled
        # learners: leave room for all their graphs.
        import torch._dynamo.config as dynamo_config

        name = "recompile_limit" if hasattr(dynamo_config, "recompile_limit") else "cache_size_limit"
        setattr(dynamo_config, name, max(64, getattr(dynamo_config, name)))
    except Exception:
        pass
    if device.type == "cpu":
        try:
            import torch._inductor.config as inductor_config

            inductor_config.compile_threads = max(1, min(a.threads, os.cpu_count() or 1))
        except Exception:
            pass

    def name_of(v):
        return v.replace("bf16", amp_name)

    if a.flops:
        from torch.utils.flop_counter import FlopCounterMode

        lr = Learner("plain" if not a.tuned else (a.variant if a.variant != "auto" else "channels_last"), device, a.B, a.L, amp_dtype)
        with FlopCounterMode(display=False) as fc:
            starts, _ = lr.model_step()
        fm = fc.get_total_flops()
        with FlopCounterMode(display=False) as fc:
            lr.behavior_step(starts)
        fb = fc.get_total_flops()
        print(f"gflop_model={fm / 1e9:.3f} gflop_behavior={fb / 1e9:.3f} gflop_total={(fm + fb) / 1e9:.3f} B={a.B} L={a.L}")
        return 0

    # Which variants to time.
    notes = {}
    if a.variant == "auto":
        candidates = []
        for v in VARIANTS:
            if "bf16" in v and not has_bf16:
                notes.setdefault("bf16", "no_units")
                continue
            if "compile" in v and not can_compile:
                notes.setdefault("compile", compile_why)
                continue
            candidates.append(v)
    else:
        candidates = [a.variant]

    compile_state = "off" if not any("compile" in v for v in candidates) else "pending"
    if "compile" in notes:
        compile_state = "unavailable:" + notes["compile"]
    reported_losses = False
    best = None  # (probe seconds, learner)
    for v in candidates:
        if "compile" in v and compile_state.startswith(("timeout", "failed")):
            continue  # one failure is enough for every compiled variant
        learner = Learner(v, device, a.B, a.L, amp_dtype)
        try:
            try:
                terms, warm_s = warm_up(learner, a.compile_budget)
            except Exception as e:  # noqa: BLE001
                # Inductor wraps the alarm's exception in its own.
                if "compile" in v and timed_out(e):
                    raise CompileTimeout() from e
                raise
        except CompileTimeout:
            compile_state = f"timeout>{a.compile_budget}s"
            print(f"ref_drive: variant={name_of(v)} dropped: torch.compile's warm-up ran past {a.compile_budget} s", flush=True)
            del learner
            reset_compiler()
            if a.variant != "auto":
                candidates.append(v.replace("+compile", ""))
            continue
        except Exception as e:  # noqa: BLE001 - any compile failure means eager
            if "compile" not in v:
                raise
            compile_state = f"failed:{type(e).__name__}"
            print(f"ref_drive: variant={name_of(v)} dropped: torch.compile failed: {type(e).__name__}: {str(e).splitlines()[0][:200] if str(e) else ''}", flush=True)
            del learner
            reset_compiler()
            if a.variant != "auto":
                candidates.append(v.replace("+compile", ""))
            continue
        if "compile" in v:
            compile_state = f"ok:{warm_s:.0f}s"
        values = check_finite(terms)
        if not reported_losses:
            counts = learner.parameter_counts()
            wm = counts["encoder"] + counts["decoder"] + counts["rssm"] + counts["reward"]
            agent = counts["policy"] + counts["posterior"] + counts["value"]
            words = " ".join(f"{k}={fmt(values[k])}" for k in ("wm_loss", "recon", "reward_ll", "kl", "actor_loss", "value_loss", "kl1", "kl2"))
            parts = " ".join(f"params_{k}={n}" for k, n in counts.items())
            print(f"ref_drive: warm-up variant={name_of(v)} {words} {parts} wm_params={wm} agent_params={agent} warmup_s={warm_s:.3f}", flush=True)
            reported_losses = True
        if a.variant == "auto":
            probe = []
            for _ in range(a.probe_iters):
                m, b, _ = learner.iteration()
                probe.append(m + b)
            t = statistics.median(probe)
            print(f"ref_drive: probe variant={name_of(v)} warmup_s={warm_s:.3f} spi_total={t:.4f}", flush=True)
        else:
            t = 0.0
        if best is None or t < best[0]:
            best = (t, learner)
        else:
            del learner
    if best is None:
        raise SystemExit("ref_drive: no variant ran")
    learner = best[1]

    model, behavior = [], []
    for _ in range(a.iters):
        m, b, _ = learner.iteration()
        model.append(m)
        behavior.append(b)
    total = [m + b for m, b in zip(model, behavior)]
    counts = learner.parameter_counts()
    wm = counts["encoder"] + counts["decoder"] + counts["rssm"] + counts["reward"]
    agent = counts["policy"] + counts["posterior"] + counts["value"]
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    words = [
        f"spi_model={statistics.median(model):.4f}",
        f"spi_behavior={statistics.median(behavior):.4f}",
        f"spi_total={statistics.median(total):.4f}",
        f"variant={name_of(learner.variant)}",
        f"tuned={int(a.tuned)}",
        f"device={device}",
        f"threads={torch.get_num_threads()}",
        f"B={a.B}",
        f"L={a.L}",
        f"iters={a.iters}",
        f"torch={torch.__version__}",
        f"cpu_flags={','.join(flags) or 'none'}",
        f"bf16={'yes' if has_bf16 else 'no'}" + ("" if device.type == "cpu" else f"({amp_name})"),
        f"compile={compile_state}",
        f"rssm={'hoisted' if learner.tuned else 'stepwise'}",
        f"adam={learner.adam_kind}",
        f"wm_params={wm}",
        f"agent_params={agent}",
        f"peak_rss_mib={peak:.0f}",
    ]
    if device.type == "cuda":
        words.append(f"gpu={torch.cuda.get_device_name(device).replace(' ', '_')}")
    else:
        words.append(f"cpu={platform.machine()}")
    print(" ".join(words), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
