//! Behavior learning (Algorithm 1) must improve the policy on dynamics whose
//! optimum is known: a point on a line, pushed by the action, rewarded for
//! staying near the origin. Catches sign errors and broken gradient paths
//! that the unit tests of each term cannot see. The Dreamer v1 control
//! must learn it too.

use drive::agent::{ActMode, ActorCriticConfig, Agent, AgentConfig, DreamerAgent, DreamerConfig};
use drive::behavior::{Latent, LatentDynamics};
use tch::{Device, Kind, Tensor};

/// `h' = clamp(h + STEP * a, -LIMIT, LIMIT)`, reward `-h^2`, a constant stochastic part.
struct PointOnALine;

const STEP: f64 = 0.3;
const LIMIT: f64 = 3.0;

impl LatentDynamics for PointOnALine {
    fn belief_size(&self) -> i64 {
        1
    }
    fn stoch_size(&self) -> i64 {
        1
    }
    fn action_size(&self) -> i64 {
        1
    }
    fn img_step(&self, state: &Latent, action: &Tensor) -> Latent {
        Latent {
            belief: (&state.belief + action * STEP).clamp(-LIMIT, LIMIT),
            stoch: state.stoch.shallow_clone(),
        }
    }
    fn reward(&self, features: &Tensor) -> (Tensor, Tensor) {
        let h = features.narrow(-1, 0, 1).squeeze_dim(-1);
        let mean = -(&h * &h);
        let std = mean.ones_like();
        (mean, std)
    }
    fn parameters(&self) -> Vec<Tensor> {
        Vec::new()
    }
    fn device(&self) -> Device {
        Device::Cpu
    }
}

fn starts(batch: i64) -> Latent {
    Latent {
        belief: Tensor::rand([batch, 1], (Kind::Float, Device::Cpu)) * 4.0 - 2.0,
        stoch: Tensor::zeros([batch, 1], (Kind::Float, Device::Cpu)),
    }
}

/// Mean return of `steps` real steps under the policy mean from fixed starts.
fn rollout_return(agent: &mut Agent, world: &PointOnALine, steps: usize) -> f64 {
    rollout_return_of(|x| agent.act(x, ActMode::Mean).unwrap(), world, steps)
}

/// [`rollout_return`] for any policy `act` on features.
fn rollout_return_of(
    mut act: impl FnMut(&Tensor) -> Tensor,
    world: &PointOnALine,
    steps: usize,
) -> f64 {
    let mut state = Latent {
        belief: Tensor::linspace(-2.0, 2.0, 21, (Kind::Float, Device::Cpu)).unsqueeze(1),
        stoch: Tensor::zeros([21, 1], (Kind::Float, Device::Cpu)),
    };
    let mut total = 0.0;
    for _ in 0..steps {
        let a = act(&state.features());
        state = world.img_step(&state, &a);
        total += world
            .reward(&state.features())
            .0
            .mean(Kind::Double)
            .double_value(&[]);
    }
    total
}

fn learns_to_return_to_the_origin(cfg: AgentConfig) {
    tch::manual_seed(7);
    let world = PointOnALine;
    let mut agent = Agent::new_seeded(cfg, 7).unwrap();
    let before = rollout_return(&mut agent, &world, 20);
    for _ in 0..200 {
        agent.behavior_step(&world, &starts(32)).unwrap();
    }
    let after = rollout_return(&mut agent, &world, 20);
    // The policy mean must push towards 0 from both sides.
    let probe = Tensor::from_slice(&[1.5f32, 0.0, -1.5, 0.0]).reshape([2, 2]);
    let a: Vec<f32> =
        Vec::try_from(agent.act(&probe, ActMode::Mean).unwrap().flatten(0, -1)).unwrap();
    eprintln!("return before {before:.2}, after {after:.2}; actions at +1.5, -1.5: {a:?}");
    assert!(
        a[0] < -0.3 && a[1] > 0.3,
        "policy means {a:?} do not point to the origin"
    );
    // Staying put from these starts scores about -30; the optimum about -8.
    assert!(
        after > before + 5.0 && after > -15.0,
        "return {before} -> {after}"
    );
}

/// The small sizes and learning rates every agent of these tests gets.
fn small_common(base: ActorCriticConfig) -> ActorCriticConfig {
    ActorCriticConfig {
        feature_size: 2,
        action_size: 1,
        units: 32,
        layers: 2,
        horizon: 8,
        gamma: 0.95,
        actor_lr: 1e-3,
        value_lr: 1e-3,
        ..base
    }
}

fn small(cfg: AgentConfig) -> AgentConfig {
    AgentConfig {
        common: small_common(cfg.common),
        ..cfg
    }
}

#[test]
fn drive_learns_a_known_optimum() {
    learns_to_return_to_the_origin(small(AgentConfig::default()));
}

#[test]
fn drive_without_branching_or_regularizer_learns_too() {
    learns_to_return_to_the_origin(small(AgentConfig {
        branching: false,
        regularizer: false,
        ..AgentConfig::default()
    }));
}

/// Dreamer v1's actor-critic, the control, at the same small sizes and
/// learning rates: the actor's mean (tanh of the Normal's mean) must point
/// back to the origin and the return rise as for DRIVE.
#[test]
fn dreamer_learns_a_known_optimum() {
    tch::manual_seed(7);
    let world = PointOnALine;
    let cfg = DreamerConfig {
        common: small_common(DreamerConfig::default().common),
        ..DreamerConfig::default()
    };
    let mut agent = DreamerAgent::new_seeded(cfg, 7).unwrap();
    let before = rollout_return_of(|x| agent.act(x, ActMode::Mean).unwrap(), &world, 20);
    for _ in 0..200 {
        agent.behavior_step(&world, &starts(32)).unwrap();
    }
    let after = rollout_return_of(|x| agent.act(x, ActMode::Mean).unwrap(), &world, 20);
    let probe = Tensor::from_slice(&[1.5f32, 0.0, -1.5, 0.0]).reshape([2, 2]);
    let a: Vec<f32> =
        Vec::try_from(agent.act(&probe, ActMode::Mean).unwrap().flatten(0, -1)).unwrap();
    eprintln!("dreamer: return before {before:.2}, after {after:.2}; actions at +1.5, -1.5: {a:?}");
    assert!(
        a[0] < -0.3 && a[1] > 0.3,
        "policy means {a:?} do not point to the origin"
    );
    assert!(
        after > before + 5.0 && after > -15.0,
        "return {before} -> {after}"
    );
}
