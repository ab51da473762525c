//! Environments: the DeepMind Control Suite on MuJoCo (one file per domain,
//! as dm_control has) and the bandit of the paper's Fig. 3 / App. C.3.
//!
//! Every environment speaks the same small interface, modelled on
//! dm_env: `reset` and `step` return a [`TimeStep`].

pub mod bandit;
pub mod dmc;
pub mod vector;

/// One named observation array, flattened, with its shape (dm_control's
/// `observation_spec` entry).
#[derive(Debug, Clone, PartialEq)]
pub struct ObsArray {
    pub shape: Vec<usize>,
    pub data: Vec<f64>,
}

/// What an environment shows the agent after `reset` or `step`.
#[derive(Debug, Clone, Default)]
pub struct Observation {
    /// The observation dict, in the environment's own (dm_control) order.
    pub fields: Vec<(String, ObsArray)>,
    /// Pixels as HWC uint8 RGB, when the environment renders them.
    pub pixels: Option<Frame>,
}

/// A rendered frame: `height * width * 3` RGB bytes, row 0 at the top.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Frame {
    pub width: usize,
    pub height: usize,
    pub rgb: Vec<u8>,
}

/// dm_env's step types.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StepType {
    First,
    Mid,
    Last,
}

/// The result of `reset` (step type `First`, no reward) or `step`.
#[derive(Debug, Clone)]
pub struct TimeStep {
    pub step_type: StepType,
    /// Reward of the transition; `None` on the first step of an episode.
    pub reward: Option<f64>,
    /// 1.0 while the episode goes on; 0.0 when it ended in a terminal state.
    pub discount: f64,
    pub observation: Observation,
}

impl TimeStep {
    pub fn last(&self) -> bool {
        self.step_type == StepType::Last
    }
}

/// Bounds of a continuous action vector (dm_control's `BoundedArray`).
#[derive(Debug, Clone, PartialEq)]
pub struct ActionSpec {
    pub minimum: Vec<f64>,
    pub maximum: Vec<f64>,
}

impl ActionSpec {
    pub fn dim(&self) -> usize {
        self.minimum.len()
    }
}

/// The interface every environment implements. `Send` so that a vector of
/// environments can be stepped on threads.
pub trait Env: Send {
    /// The task's name, e.g. `"walker-walk"`.
    fn name(&self) -> &str;
    fn action_spec(&self) -> ActionSpec;
    /// Field names and shapes of the observation dict, in order.
    fn observation_fields(&self) -> Vec<(String, Vec<usize>)>;
    /// Starts a new episode.
    fn reset(&mut self) -> anyhow::Result<TimeStep>;
    /// Applies one action; errors on a wrong length or a non-finite value.
    fn step(&mut self, action: &[f64]) -> anyhow::Result<TimeStep>;
}
