//! The world model (Dreamer's RSSM, eq. 16) at tiny sizes: shapes of
//! observe / imagine / filter / decode, the free-nats clamp, overfitting a
//! fixed batch, gradients through the frozen model into actions only, and
//! bitwise determinism of world-model plus behavior steps.
//!
//! Every test reseeds libtorch's global generator, so they hold one lock.

use drive::agent::{ActMode, ActorCriticConfig, Agent, AgentConfig};
use drive::behavior::LatentDynamics;
use drive::nn::MlpConfig;
use drive::world_model::{
    Batch, ObservationConfig, ReconstructionLoss, WorldModel, WorldModelConfig,
};
use std::sync::Mutex;
use tch::{Device, Kind, Tensor};

static RNG: Mutex<()> = Mutex::new(());

const ACTIONS: i64 = 2;
const DIM: i64 = 5;

fn small_mlp() -> MlpConfig {
    MlpConfig {
        layers: 2,
        units: 32,
        ..MlpConfig::default()
    }
}

fn proprio_config() -> WorldModelConfig {
    WorldModelConfig {
        observation: ObservationConfig::Proprio {
            dim: DIM,
            embed: 16,
            mlp: small_mlp(),
        },
        action_dim: ACTIONS,
        stoch: 4,
        belief: 8,
        hidden: 16,
        reward_mlp: small_mlp(),
        ..WorldModelConfig::default()
    }
}

fn pixel_config() -> WorldModelConfig {
    WorldModelConfig {
        observation: ObservationConfig::Pixels {
            size: 64,
            depth: 32,
        },
        action_dim: ACTIONS,
        stoch: 4,
        belief: 8,
        hidden: 16,
        reward_mlp: small_mlp(),
        ..WorldModelConfig::default()
    }
}

/// A fixed batch of smooth sequences the model can learn: obs follow a
/// deterministic function of time and action.
fn proprio_batch(steps: i64, batch: i64) -> Batch {
    tch::manual_seed(1234);
    let opts = (Kind::Float, Device::Cpu);
    let actions = Tensor::rand([steps, batch, ACTIONS], opts) * 2.0 - 1.0;
    let t = Tensor::arange(steps, opts).view([steps, 1, 1]) * 0.3;
    let phase = Tensor::rand([1, batch, 1], opts) * 3.0;
    let k = Tensor::arange(DIM, opts).view([1, 1, DIM]) + 1.0;
    let obs = (&t * &k + phase).sin();
    let rewards = obs.mean_dim(-1, false, Kind::Float);
    // Built time-major, handed over batch-major as replay does.
    let bl = |t: Tensor| t.transpose(0, 1).contiguous();
    Batch::new(bl(obs), bl(actions), bl(rewards))
}

fn pixel_batch(steps: i64, batch: i64) -> Batch {
    tch::manual_seed(99);
    let opts = (Kind::Float, Device::Cpu);
    Batch::new(
        Tensor::randint(256, [batch, steps, 3, 64, 64], (Kind::Uint8, Device::Cpu)),
        Tensor::rand([batch, steps, ACTIONS], opts) * 2.0 - 1.0,
        Tensor::rand([batch, steps], opts),
    )
}

fn bits(ts: &[(String, Tensor)]) -> Vec<(String, Vec<u32>)> {
    ts.iter()
        .map(|(n, t)| {
            let v: Vec<f32> =
                Vec::try_from(t.detach().flatten(0, -1).to_kind(Kind::Float)).unwrap();
            (n.clone(), v.into_iter().map(f32::to_bits).collect())
        })
        .collect()
}

fn model_bits(wm: &WorldModel) -> Vec<(String, Vec<u32>)> {
    let mut vars: Vec<(String, Tensor)> = wm.var_store().variables().into_iter().collect();
    vars.sort_by(|a, b| a.0.cmp(&b.0));
    bits(&vars)
}

fn grad_sum(t: &Tensor) -> f64 {
    let g = t.grad();
    if g.defined() {
        g.abs().sum(Kind::Double).double_value(&[])
    } else {
        0.0
    }
}

#[test]
fn observe_imagine_filter_decode_shapes_pixels_and_vectors() {
    let _lock = RNG.lock().unwrap_or_else(|e| e.into_inner());
    for (cfg, batch, obs_shape) in [
        (pixel_config(), pixel_batch(3, 2), vec![3i64, 64, 64]),
        (proprio_config(), proprio_batch(3, 2), vec![DIM]),
    ] {
        let mut wm = WorldModel::new_seeded(cfg, Device::Cpu, 5).unwrap();
        let obs = wm.observe(&batch.obs, &batch.action).unwrap();
        // Batch-major [B, L, ..] (2 windows of 3 steps), as the batch.
        assert_eq!(obs.beliefs.size(), vec![2, 3, 8]);
        assert_eq!(obs.stochs.size(), vec![2, 3, 4]);
        assert_eq!(obs.prior.mean.size(), vec![2, 3, 4]);
        assert!(
            obs.posterior.std.min().double_value(&[]) >= 0.1 - 1e-6,
            "min std 0.1"
        );
        let out = wm.train_step(&batch).unwrap();
        assert_eq!(out.posterior.batch_size(), 6);
        let (states, actions) = wm
            .imagine(&out.posterior, 4, |f| {
                Ok(Tensor::zeros(
                    [f.size()[0], ACTIONS],
                    (Kind::Float, Device::Cpu),
                ))
            })
            .unwrap();
        assert_eq!(states.belief.size(), vec![4, 6, 8]);
        assert_eq!(actions.size(), vec![4, 6, ACTIONS]);
        let start = wm.init_state(2).unwrap();
        assert_eq!(start.features().size(), vec![2, 12]);
        assert_eq!(
            start.features().abs().sum(Kind::Double).double_value(&[]),
            0.0
        );
        let next = wm
            .filter(&start, &batch.action.select(1, 0), &batch.obs.select(1, 0))
            .unwrap();
        assert_eq!(next.belief.size(), vec![2, 8]);
        assert_eq!(next.stoch.size(), vec![2, 4]);
        let mut shape = vec![2i64];
        shape.extend(obs_shape.iter());
        assert_eq!(wm.decode(&next).unwrap().size(), shape);
        // Bad shapes are errors, not panics.
        assert!(wm
            .filter(
                &start,
                &Tensor::zeros([3, ACTIONS], (Kind::Float, Device::Cpu)),
                &batch.obs.select(1, 0)
            )
            .is_err());
        assert!(wm
            .filter(
                &start,
                &batch.action.select(1, 0),
                &batch.obs.select(1, 0).narrow(0, 0, 1)
            )
            .is_err());
    }
}

#[test]
fn float_pixels_from_replay_equal_uint8_pixels() {
    let _lock = RNG.lock().unwrap_or_else(|e| e.into_inner());
    let batch = pixel_batch(2, 2);
    let float = Batch::new(
        batch.obs.to_kind(Kind::Float) / 255.0 - 0.5,
        batch.action.shallow_clone(),
        batch.reward.shallow_clone(),
    );
    let mut a = WorldModel::new_seeded(pixel_config(), Device::Cpu, 3).unwrap();
    let mut b = WorldModel::new_seeded(pixel_config(), Device::Cpu, 3).unwrap();
    let sa = a.train_step(&batch).unwrap().stats;
    let sb = b.train_step(&float).unwrap().stats;
    assert!(
        (sa.loss - sb.loss).abs() < 1e-3 * sa.loss.abs().max(1.0),
        "{sa:?} vs {sb:?}"
    );
}

#[test]
fn free_nats_clamp_the_kl_and_stop_its_gradient() {
    let _lock = RNG.lock().unwrap_or_else(|e| e.into_inner());
    let batch = proprio_batch(4, 3);
    let prior_grad = |free_nats: f64| {
        let mut wm = WorldModel::new_seeded(
            WorldModelConfig {
                free_nats,
                ..proprio_config()
            },
            Device::Cpu,
            11,
        )
        .unwrap();
        let stats = wm.train_step(&batch).unwrap().stats;
        let g: f64 = wm
            .var_store()
            .variables()
            .iter()
            .filter(|(n, _)| n.starts_with("rssm.prior_"))
            .map(|(_, t)| grad_sum(t))
            .sum();
        (stats, g)
    };
    let (clamped, g_clamped) = prior_grad(1000.0);
    assert_eq!(clamped.kl_clamped, 1000.0);
    assert!(clamped.kl < 1000.0);
    assert!(
        (clamped.loss - (-(clamped.recon_log_lik + clamped.reward_log_lik) + 1000.0)).abs() < 1e-2
    );
    // The prior only enters the loss through the KL: clamped, it learns nothing.
    assert_eq!(g_clamped, 0.0);
    let (free, g_free) = prior_grad(0.0);
    assert_eq!(free.kl_clamped, free.kl);
    assert!(g_free > 0.0);
}

/// `0.5 ln(2 pi)`, the constant of a sigma-1 Normal log-density.
const HALF_LOG_2PI: f64 = 0.918_938_533_204_672_7;

/// The reconstruction term is the sigma-1 Normal log-likelihood summed over
/// the observation, `-0.5 sum (x - mu)^2 - 0.5 ln(2 pi) D` per step, as the
/// base code (denoised_mdp's ObservationLoss) and Dreamer score it, not the
/// doubled `-sum (x - mu)^2`.
#[test]
fn reconstruction_is_the_sigma_one_normal_log_likelihood() {
    let _lock = RNG.lock().unwrap_or_else(|e| e.into_inner());
    assert_eq!(
        WorldModelConfig::default().reconstruction,
        ReconstructionLoss::NormalLogLik
    );
    let batch = proprio_batch(6, 3);
    // Same seed, same weights, same posterior draws: only the scoring differs.
    let score = |reconstruction| {
        let cfg = WorldModelConfig {
            reconstruction,
            ..proprio_config()
        };
        WorldModel::new_seeded(cfg, Device::Cpu, 61)
            .unwrap()
            .evaluate(&batch)
            .unwrap()
    };
    let default = score(proprio_config().reconstruction);
    let squared = score(ReconstructionLoss::SquaredError);
    let expect = 0.5 * squared.recon_log_lik - HALF_LOG_2PI * DIM as f64;
    assert!(
        (default.recon_log_lik - expect).abs() < 1e-4 * expect.abs(),
        "default reconstruction term {} is not -0.5 SSE - 0.5 ln(2 pi) D = {expect}",
        default.recon_log_lik
    );
    assert!(
        (default.loss - (-(default.recon_log_lik + default.reward_log_lik) + default.kl_clamped))
            .abs()
            < 1e-3
    );
}

/// `obs_std` sigma rescales the decoder's Normal: the term is
/// `-0.5 SSE / sigma^2 - (0.5 ln(2 pi) + ln sigma) D`, so at sigma 0.1 the
/// squared error weighs 100 times more against the KL than at sigma 1.
#[test]
fn obs_std_scales_the_reconstruction_log_likelihood() {
    let _lock = RNG.lock().unwrap_or_else(|e| e.into_inner());
    let batch = proprio_batch(6, 3);
    let score = |obs_std| {
        let cfg = WorldModelConfig {
            obs_std,
            ..proprio_config()
        };
        WorldModel::new_seeded(cfg, Device::Cpu, 61)
            .unwrap()
            .evaluate(&batch)
            .unwrap()
    };
    let unit = score(1.0);
    assert_eq!(WorldModelConfig::default().obs_std, 1.0);
    // Half the sum of squared errors per step, from the sigma-1 term.
    let half_sse = -(unit.recon_log_lik + HALF_LOG_2PI * DIM as f64);
    for sigma in [0.1_f64, 0.3, 2.0] {
        let got = score(sigma);
        let expect = -half_sse / (sigma * sigma) - (HALF_LOG_2PI + sigma.ln()) * DIM as f64;
        assert!(
            (got.recon_log_lik - expect).abs() < 1e-4 * expect.abs().max(1.0),
            "sigma {sigma}: reconstruction term {} is not {expect}",
            got.recon_log_lik
        );
        // The KL and reward terms do not depend on sigma.
        assert!(
            (got.kl - unit.kl).abs() < 1e-6
                && (got.reward_log_lik - unit.reward_log_lik).abs() < 1e-6
        );
    }
    let bad = WorldModelConfig {
        obs_std: f64::NAN,
        ..proprio_config()
    };
    let Err(err) = WorldModel::new_seeded(bad, Device::Cpu, 61) else {
        panic!("NaN obs_std is refused");
    };
    assert!(format!("{err:#}").contains("obs_std"), "{err:#}");
}

/// DreamerV3's `symlog_mse`: the encoder reads symlog(x) and the term is
/// `-sum (mu - symlog x)^2`. So on observations `symexp(X)` it is exactly
/// `squared_error` (sigma 1) on `X`, with the same weights and draws; the
/// decoded values come back in the observation's units (symexp).
/// A batch whose observations are `symexp(X)`, and the same batch with `X`
/// (X = 4 x the batch's observations, so that symlog's compression matters).
fn symexp_and_plain(batch: &Batch) -> (Batch, Batch) {
    let x = &batch.obs * 4.0;
    let with = |obs| {
        Batch::new(
            obs,
            batch.action.shallow_clone(),
            batch.reward.shallow_clone(),
        )
    };
    (with(drive::world_model::config::symexp(&x)), with(x))
}

#[test]
fn symlog_mse_is_the_squared_error_in_symlog_space() {
    use drive::world_model::config::{symexp, symlog};
    let _lock = RNG.lock().unwrap_or_else(|e| e.into_inner());
    let (wide, plain) = symexp_and_plain(&proprio_batch(6, 3));
    let model = |reconstruction| {
        let cfg = WorldModelConfig {
            reconstruction,
            obs_std: 1.0,
            ..proprio_config()
        };
        WorldModel::new_seeded(cfg, Device::Cpu, 61).unwrap()
    };
    let symlog_terms = model(ReconstructionLoss::SymlogMse)
        .evaluate(&wide)
        .unwrap();
    let squared_terms = model(ReconstructionLoss::SquaredError)
        .evaluate(&plain)
        .unwrap();
    let (a, b) = (symlog_terms.recon_log_lik, squared_terms.recon_log_lik);
    assert!(
        (a - b).abs() < 1e-4 * b.abs(),
        "symlog_mse on symexp(X) {a} is not squared_error on X {b}"
    );
    assert!((symlog_terms.kl - squared_terms.kl).abs() < 1e-4);
    // The open loop compares predictions and targets in the observation's units.
    let mut m = model(ReconstructionLoss::SymlogMse);
    let ol = m.open_loop(&wide, 2).unwrap();
    let target = wide.obs.narrow(1, 2, 4);
    assert!((&ol.obs - &target).abs().max().double_value(&[]) < 1e-3);
    // symlog and symexp are inverses.
    let x = Tensor::from_slice(&[-50.0f32, -1.0, 0.0, 0.3, 7.0]);
    assert!((symexp(&symlog(&x)) - &x).abs().max().double_value(&[]) < 1e-4);
    // Pixels refuse it, naming the option.
    let cfg = WorldModelConfig {
        reconstruction: ReconstructionLoss::SymlogMse,
        ..pixel_config()
    };
    let Err(err) = WorldModel::new_seeded(cfg, Device::Cpu, 1) else {
        panic!("symlog_mse on pixels is refused");
    };
    assert!(format!("{err:#}").contains("symlog_mse"), "{err:#}");
}

/// `symlog_normal_log_lik` is `normal_log_lik` in symlog space: on
/// `symexp(X)` it scores exactly what `normal_log_lik` scores on `X`, at
/// every sigma, so `obs_std` weighs it; pixels refuse it.
#[test]
fn symlog_normal_log_lik_is_the_normal_log_lik_of_symlog_x() {
    let _lock = RNG.lock().unwrap_or_else(|e| e.into_inner());
    let (wide, plain) = symexp_and_plain(&proprio_batch(6, 3));
    for sigma in [0.1, 0.3, 1.0] {
        let model = |reconstruction| {
            let cfg = WorldModelConfig {
                reconstruction,
                obs_std: sigma,
                ..proprio_config()
            };
            WorldModel::new_seeded(cfg, Device::Cpu, 62).unwrap()
        };
        let symlog_terms = model(ReconstructionLoss::SymlogNormalLogLik)
            .evaluate(&wide)
            .unwrap();
        let normal_terms = model(ReconstructionLoss::NormalLogLik)
            .evaluate(&plain)
            .unwrap();
        let (a, b) = (symlog_terms.recon_log_lik, normal_terms.recon_log_lik);
        assert!(
            (a - b).abs() < 1e-4 * b.abs(),
            "sigma {sigma}: symlog_normal_log_lik on symexp(X) {a} is not normal_log_lik on X {b}"
        );
    }
    // Decoded values come back in the observation's units.
    let cfg = WorldModelConfig {
        reconstruction: ReconstructionLoss::SymlogNormalLogLik,
        obs_std: 0.3,
        ..proprio_config()
    };
    let mut m = WorldModel::new_seeded(cfg, Device::Cpu, 62).unwrap();
    let ol = m.open_loop(&wide, 2).unwrap();
    let target = wide.obs.narrow(1, 2, 4);
    assert!((&ol.obs - &target).abs().max().double_value(&[]) < 1e-3);
    let cfg = WorldModelConfig {
        reconstruction: ReconstructionLoss::SymlogNormalLogLik,
        ..pixel_config()
    };
    let Err(err) = WorldModel::new_seeded(cfg, Device::Cpu, 1) else {
        panic!("symlog_normal_log_lik on pixels is refused");
    };
    assert!(
        format!("{err:#}").contains("symlog_normal_log_lik"),
        "{err:#}"
    );
}

#[test]
fn rssm_overfits_a_fixed_tiny_batch() {
    let _lock = RNG.lock().unwrap_or_else(|e| e.into_inner());
    let batch = proprio_batch(8, 4);
    let cfg = WorldModelConfig {
        optimizer: drive::nn::AdamConfig {
            lr: 3e-3,
            ..proprio_config().optimizer
        },
        ..proprio_config()
    };
    let mut wm = WorldModel::new_seeded(cfg, Device::Cpu, 21).unwrap();
    let first = wm.train_step(&batch).unwrap().stats;
    let mut last = first;
    for _ in 0..200 {
        last = wm.train_step(&batch).unwrap().stats;
    }
    // The squared error from the sigma-1 log-likelihood -0.5 SSE - 0.5 ln(2 pi) D.
    let sse = |log_lik: f64| 2.0 * (-log_lik - HALF_LOG_2PI * DIM as f64);
    let (rec0, rec1) = (sse(first.recon_log_lik), sse(last.recon_log_lik));
    // Stated factor: the squared reconstruction error falls at least 10x, and
    // the reward likelihood rises.
    assert!(rec1 * 10.0 < rec0, "reconstruction {rec0} -> {rec1}");
    assert!(
        last.reward_log_lik > first.reward_log_lik,
        "{first:?} -> {last:?}"
    );
    assert!(last.loss < first.loss);
    assert_eq!(wm.updates(), 201);
}

#[test]
fn behavior_gradients_flow_through_the_frozen_world_model_into_actions_only() {
    let _lock = RNG.lock().unwrap_or_else(|e| e.into_inner());
    let batch = proprio_batch(4, 3);
    let mut wm = WorldModel::new_seeded(proprio_config(), Device::Cpu, 31).unwrap();
    let starts = wm.train_step(&batch).unwrap().posterior;
    let cfg = AgentConfig {
        common: ActorCriticConfig {
            feature_size: 12,
            action_size: ACTIONS,
            units: 16,
            horizon: 4,
            ..AgentConfig::default().common
        },
        ..AgentConfig::default()
    };
    let mut agent = Agent::new_seeded(cfg, 31).unwrap();
    // Clear the world model's gradients from its own update.
    for t in wm.parameters() {
        let mut g = t.grad();
        if g.defined() {
            let _ = g.zero_();
        }
    }
    let stats = agent.behavior_step(&wm, &starts).unwrap();
    assert!(stats.kl1 > 0.0 && stats.j_u.is_finite());
    for (name, t) in agent.named_parameters() {
        if name.starts_with("policy.l0") || name.starts_with("posterior.l0") {
            assert!(grad_sum(&t) > 0.0, "{name} got no gradient");
        }
    }
    for t in wm.parameters() {
        assert_eq!(grad_sum(&t), 0.0, "a world-model parameter got a gradient");
        assert!(
            t.requires_grad(),
            "the world model stays trainable after the step"
        );
    }
    // The gradient does pass through the model: d R_<H / d first action != 0.
    let _frozen = wm.freeze();
    let action = Tensor::zeros([starts.batch_size(), ACTIONS], (Kind::Float, Device::Cpu))
        .set_requires_grad(true);
    let next = LatentDynamics::img_step(&wm, &starts, &action);
    let (reward, _) = LatentDynamics::reward(&wm, &next.features());
    reward.sum(Kind::Float).backward();
    assert!(grad_sum(&action) > 0.0);
}

#[test]
fn save_then_load_reproduces_outputs_and_counters() {
    let _lock = RNG.lock().unwrap_or_else(|e| e.into_inner());
    let batch = proprio_batch(4, 3);
    let dir = std::env::temp_dir().join(format!("drive-wm-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("wm.ckpt");
    let mut a = WorldModel::new_seeded(proprio_config(), Device::Cpu, 41).unwrap();
    a.train_step(&batch).unwrap();
    a.save(&path).unwrap();
    let mut b = WorldModel::new_seeded(proprio_config(), Device::Cpu, 42).unwrap();
    b.load(&path).unwrap();
    assert_eq!(model_bits(&a), model_bits(&b));
    assert_eq!(a.counters(), b.counters());
    let (sa, sb) = (a.train_step(&batch).unwrap(), b.train_step(&batch).unwrap());
    assert_eq!(sa.stats, sb.stats);
    assert_eq!(model_bits(&a), model_bits(&b));
    let mut small = WorldModel::new_seeded(
        WorldModelConfig {
            belief: 6,
            ..proprio_config()
        },
        Device::Cpu,
        1,
    )
    .unwrap();
    assert!(small.load(&path).is_err());
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn world_model_and_behavior_steps_are_bitwise_reproducible() {
    let _lock = RNG.lock().unwrap_or_else(|e| e.into_inner());
    let run = |seed: u64| {
        let batch = proprio_batch(4, 3);
        // Draw from the global generator in between: the steps must not depend on it.
        let _noise = Tensor::randn([seed as i64 + 3], (Kind::Float, Device::Cpu));
        let mut wm = WorldModel::new_seeded(
            WorldModelConfig {
                kappa: 0.3,
                ..proprio_config()
            },
            Device::Cpu,
            seed,
        )
        .unwrap();
        let cfg = AgentConfig {
            common: ActorCriticConfig {
                feature_size: 12,
                action_size: ACTIONS,
                units: 16,
                horizon: 3,
                ..AgentConfig::default().common
            },
            trajectories: 2,
            ..AgentConfig::default()
        };
        let mut agent = Agent::new_seeded(cfg, seed).unwrap();
        let mut losses = Vec::new();
        for _ in 0..2 {
            let out = wm.train_step(&batch).unwrap();
            let _noise = Tensor::randn([7], (Kind::Float, Device::Cpu));
            let b = agent.behavior_step(&wm, &out.posterior).unwrap();
            losses.push((out.stats, b));
        }
        let start = wm.init_state(3).unwrap();
        let latent = wm
            .filter(&start, &batch.action.select(1, 0), &batch.obs.select(1, 0))
            .unwrap();
        let action = agent.act(&latent.features(), ActMode::Sample).unwrap();
        (
            losses,
            model_bits(&wm),
            bits(&agent.named_parameters()),
            bits(&[("a".into(), action)]),
        )
    };
    let a = run(7);
    let b = run(7);
    assert_eq!(a.0, b.0);
    assert_eq!(a.1, b.1);
    assert_eq!(a.2, b.2);
    assert_eq!(a.3, b.3);
    let c = run(8);
    assert_ne!(a.0, c.0, "another seed gives another run");
}

/// Table 2's reward noise kappa reaches q(U|x,a) under the agent's defaults
/// (N = 1, sampled rewards, closed-form eq. 13): App. B.1 adds N(0, kappa^2)
/// to the reward targets, so the learned reward std grows to about
/// sqrt(error^2 + kappa^2); imagination samples rewards with that std
/// (Algorithm 1), the value distribution fitted to the noisy targets widens
/// (eq. 13), and with it the variance gamma^2H E[sigma^2] of q (eq. 12).
#[test]
fn kappa_widens_the_reward_head_and_the_variance_of_q_under_the_defaults() {
    let _lock = RNG.lock().unwrap_or_else(|e| e.into_inner());
    tch::set_num_threads(1);
    let batch = proprio_batch(16, 8);
    let train = |kappa: f64| {
        let cfg = WorldModelConfig {
            kappa,
            optimizer: drive::nn::AdamConfig {
                lr: 3e-3,
                ..proprio_config().optimizer
            },
            ..proprio_config()
        };
        let mut wm = WorldModel::new_seeded(cfg, Device::Cpu, 51).unwrap();
        let mut starts = wm.train_step(&batch).unwrap().posterior;
        for _ in 0..200 {
            starts = wm.train_step(&batch).unwrap().posterior;
        }
        let reward_std = tch::no_grad(|| wm.reward_dist(&starts.features()).1)
            .mean(Kind::Double)
            .double_value(&[]);
        (wm, starts, reward_std)
    };
    // The mean std of q over the last of `steps` behavior updates.
    let q_std = |wm: &WorldModel, starts: &drive::behavior::Latent| {
        let cfg = AgentConfig {
            common: ActorCriticConfig {
                feature_size: 12,
                action_size: ACTIONS,
                units: 32,
                layers: 2,
                // A larger step than Table 2's 8e-5, only to converge in the test's budget.
                value_lr: 3e-3,
                ..AgentConfig::default().common
            },
            ..AgentConfig::default()
        };
        let mut agent = Agent::new_seeded(cfg, 52).unwrap();
        let (steps, tail) = (200, 50);
        let mut sum = 0.0;
        for i in 0..steps {
            let stats = agent.behavior_step(wm, starts).unwrap();
            if i >= steps - tail {
                sum += stats.u_std;
            }
        }
        sum / tail as f64
    };
    let (plain, plain_starts, plain_reward_std) = train(0.0);
    let (noisy, noisy_starts, noisy_reward_std) = train(0.3);
    let (plain_q, noisy_q) = (q_std(&plain, &plain_starts), q_std(&noisy, &noisy_starts));
    eprintln!(
        "reward std {plain_reward_std:.3} -> {noisy_reward_std:.3}; std of q {plain_q:.3} -> {noisy_q:.3}"
    );
    assert!(
        noisy_reward_std > 0.27 && noisy_reward_std > plain_reward_std + 0.1,
        "kappa 0.3 should widen the reward head: std {plain_reward_std} -> {noisy_reward_std}"
    );
    assert!(
        noisy_q > 1.5 * plain_q,
        "kappa 0.3 should widen q(U|x,a): std {plain_q} -> {noisy_q}"
    );
}

/// `precision: "bf16"` (forced here at the native level, so it runs on
/// CPUs without bf16 units too, emulated) changes only the rounding of the
/// matmuls and convolutions: one world-model update on pixels and one
/// behavior update give the fp32 losses within 1% (bf16 keeps 8 bits of
/// mantissa, about 0.4% per product), while not being the fp32 numbers
/// (so bf16 did run), and the master weights stay fp32.
#[test]
fn bf16_and_fp32_losses_of_one_update_agree() {
    use drive::nn::Precision;
    let _lock = RNG.lock().unwrap_or_else(|e| e.into_inner());
    let batch = pixel_batch(4, 2);
    let run = |precision: Precision| {
        let mut wm = WorldModel::new_seeded(
            WorldModelConfig {
                precision,
                ..pixel_config()
            },
            Device::Cpu,
            3,
        )
        .unwrap();
        let cfg = AgentConfig {
            common: ActorCriticConfig {
                feature_size: 12,
                action_size: ACTIONS,
                units: 16,
                horizon: 3,
                precision,
                ..AgentConfig::default().common
            },
            ..AgentConfig::default()
        };
        let mut agent = Agent::new_seeded(cfg, 3).unwrap();
        let out = wm.train_step(&batch).unwrap();
        let b = agent.behavior_step(&wm, &out.posterior).unwrap();
        let kinds: Vec<Kind> = wm
            .var_store()
            .variables()
            .values()
            .chain(agent.named_parameters().iter().map(|(_, t)| t))
            .map(|t| t.kind())
            .collect();
        (out.stats, b, kinds)
    };
    let (wm32, b32, _) = run(Precision::Fp32);
    let (wm16, b16, kinds) = run(Precision::Bf16);
    assert!(
        kinds.iter().all(|k| *k == Kind::Float),
        "master weights are fp32"
    );
    let close = |what: &str, a: f64, b: f64, scale: f64| {
        let rel = (a - b).abs() / scale.max(1e-6);
        assert!(
            rel < 0.01,
            "{what}: fp32 {a} vs bf16 {b} ({:.2}% of {scale})",
            rel * 100.0
        );
    };
    close("wm loss", wm32.loss, wm16.loss, wm32.loss.abs());
    close(
        "recon",
        wm32.recon_log_lik,
        wm16.recon_log_lik,
        wm32.recon_log_lik.abs(),
    );
    close(
        "reward",
        wm32.reward_log_lik,
        wm16.reward_log_lik,
        wm32.reward_log_lik.abs().max(1.0),
    );
    close("kl", wm32.kl, wm16.kl, wm32.kl.abs().max(1.0));
    assert_ne!(wm32.loss, wm16.loss, "bf16 rounded something");
    close(
        "policy loss",
        b32.policy_loss,
        b16.policy_loss,
        b32.policy_loss.abs().max(1.0),
    );
    close(
        "value loss",
        b32.value_loss,
        b16.value_loss,
        b32.value_loss.abs().max(1.0),
    );
    close("j_u", b32.j_u, b16.j_u, b32.j_u.abs().max(1.0));
}

/// CRC-32 over every variable of `wm`, sorted by name: its name, shape and
/// the bits of its values.
fn init_fingerprint(wm: &WorldModel) -> (usize, u32) {
    let mut vars: Vec<(String, Tensor)> = wm.var_store().variables().into_iter().collect();
    vars.sort_by(|a, b| a.0.cmp(&b.0));
    let mut crc = crc32fast::Hasher::new();
    for (name, t) in &vars {
        crc.update(name.as_bytes());
        for d in t.size() {
            crc.update(&d.to_le_bytes());
        }
        let v: Vec<f32> = Vec::try_from(t.detach().flatten(0, -1).to_kind(Kind::Float)).unwrap();
        for x in v {
            crc.update(&x.to_bits().to_le_bytes());
        }
    }
    (vars.len(), crc.finalize())
}

/// The paper-size pixel model (64x64, 6 actions) at seed 7, as the code
/// before `cnn_depth` built it: its variables' count and CRC-32
/// (`init_fingerprint`), read off commit 4f4805d.
const PAPER_PIXEL_MODEL_AT_SEED_7: (usize, u32) = (40, 2_592_005_328);

#[test]
fn cnn_depth_32_builds_the_paper_model_bit_for_bit() {
    let _g = RNG.lock().unwrap();
    let wm = WorldModel::new_seeded(WorldModelConfig::default(), Device::Cpu, 7).unwrap();
    let got = init_fingerprint(&wm);
    println!("paper pixel model at seed 7: {got:?}");
    assert_eq!(got, PAPER_PIXEL_MODEL_AT_SEED_7);
}
