//! The DeepMind Control Suite on MuJoCo, natively: dm_control 1.0.50's
//! task definitions ported one domain per file, loading the suite's own
//! MJCF models (never copied into this repository).
//!
//! - [`DmcTask`] is dm_control's `base.Task` (episode initialisation,
//!   observation, reward, termination, action handling).
//! - [`DmcEnv`] is `control.Environment` (control timestep, time limit,
//!   discount, auto-reset after the last step) plus the wrappers the
//!   Dreamer family uses: pixels, a flat proprioceptive vector, action
//!   repeat.
//! - [`make`] builds a task by name; [`tasks`] lists the names.
//! - [`sparsity`] classifies each task's reward as sparse or dense (Table 2's kappa).

pub mod ball_in_cup;
pub mod cartpole;
pub mod cheetah;
pub mod finger;
pub mod pendulum;
pub mod physics;
pub mod quadruped;
pub mod randomizers;
pub mod reacher;
pub mod render;
pub mod rewards;
pub mod sparsity;
pub mod walker;

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use rand::SeedableRng;

use self::physics::Physics;
pub use self::render::RenderQuality;
use self::render::Renderer;
use super::{ActionSpec, Env, ObsArray, Observation, StepType, TimeStep};

/// The random generator of a task (dm_control's `task.random`).
pub type TaskRng = rand::rngs::StdRng;

/// Where the suite's XML models are: `$DRIVE_DMC_SUITE` if set, else the
/// folder laid out by `tools/setup.sh` (`.deps/dmc_suite`, a link to the
/// installed `dm_control/suite`).
pub fn suite_dir() -> Result<PathBuf> {
    let (dir, origin) = match std::env::var_os("DRIVE_DMC_SUITE") {
        Some(d) => (PathBuf::from(d), "$DRIVE_DMC_SUITE"),
        None => (
            PathBuf::from(env!("DRIVE_DMC_SUITE_DEFAULT")),
            "the default .deps/dmc_suite",
        ),
    };
    if !dir.join("common").is_dir() || !dir.join("walker.xml").is_file() {
        bail!(
            "the DeepMind Control Suite models were not found in {} ({origin}): expected \
             walker.xml and common/ there. Run `bash tools/setup.sh` (installs dm-control==1.0.50), \
             or point DRIVE_DMC_SUITE at an installed dm_control/suite folder.",
            dir.display()
        );
    }
    Ok(dir)
}

/// Loads one suite model file (e.g. `"walker.xml"`) from [`suite_dir`].
pub fn load_model(dir: &Path, file: &str) -> Result<Physics> {
    let path = dir.join(file);
    if !path.is_file() {
        bail!("suite model {} is missing", path.display());
    }
    Physics::from_xml_file(&path)
}

/// dm_control's `base.Task`: what a task adds on top of its physics.
pub trait DmcTask: Send {
    /// Sets the episode's initial state. Runs inside dm_control's
    /// `reset_context`: after `mj_resetData` and before the
    /// actuation-free `mj_forward` that [`DmcEnv`] runs afterwards.
    fn initialize_episode(&mut self, physics: &mut Physics, rng: &mut TaskRng) -> Result<()>;

    /// The observation dict, in dm_control's order.
    fn get_observation(&self, physics: &Physics) -> Vec<(String, ObsArray)>;

    /// The reward of the current state.
    fn get_reward(&self, physics: &Physics) -> f64;

    /// `Some(discount)` to end the episode early, `None` to go on.
    fn get_termination(&self, _physics: &Physics) -> Option<f64> {
        None
    }

    /// Applies an action; dm_control writes it to `data.ctrl` unclipped.
    fn before_step(&mut self, action: &[f64], physics: &mut Physics) -> Result<()> {
        physics.set_control(action)
    }

    /// Runs after the physics step (dm_control: reward colouring, off by
    /// default in the suite).
    fn after_step(&mut self, _physics: &mut Physics) -> Result<()> {
        Ok(())
    }

    /// Action bounds (dm_control's `mujoco.action_spec`: actuator
    /// `ctrlrange`, infinite when not limited).
    fn action_spec(&self, physics: &Physics) -> ActionSpec {
        let (minimum, maximum) = physics.action_bounds();
        ActionSpec { minimum, maximum }
    }
}

/// How a domain turns control steps into physics steps (dm_control's
/// `control_timestep` or `n_sub_steps` argument).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Timing {
    /// Control timestep in seconds; must be a multiple of the physics one.
    ControlTimestep(f64),
    /// Physics steps per control step.
    SubSteps(usize),
}

/// Everything a task constructor returns.
pub struct TaskParts {
    pub physics: Physics,
    pub task: Box<dyn DmcTask>,
    /// Episode length in seconds (dm_control's `time_limit`).
    pub time_limit: f64,
    pub timing: Timing,
    /// The camera pixels come from (0; quadruped uses 2 as Dreamer does).
    pub pixel_camera: i64,
}

/// One registered task: its name and constructor (loads from a suite dir).
pub struct TaskDef {
    pub name: &'static str,
    pub build: fn(&Path) -> Result<TaskParts>,
}

/// All tasks, in registry order (grouped by domain).
fn registry() -> Vec<TaskDef> {
    let mut all = Vec::new();
    all.extend(walker::tasks());
    all.extend(cheetah::tasks());
    all.extend(cartpole::tasks());
    all.extend(pendulum::tasks());
    all.extend(reacher::tasks());
    all.extend(finger::tasks());
    all.extend(ball_in_cup::tasks());
    all.extend(quadruped::tasks());
    all
}

/// Names of all available tasks, `"domain-task"`.
pub fn tasks() -> Vec<&'static str> {
    registry().iter().map(|t| t.name).collect()
}

/// Builds a task's parts by name; an unknown name lists the valid ones.
pub fn build_task(name: &str) -> Result<TaskParts> {
    let registry = registry();
    let Some(def) = registry.iter().find(|t| t.name == name) else {
        bail!(
            "unknown task {name:?}; available tasks: {}",
            registry
                .iter()
                .map(|t| t.name)
                .collect::<Vec<_>>()
                .join(", ")
        );
    };
    let dir = suite_dir()?;
    (def.build)(&dir).with_context(|| format!("building task {name}"))
}

/// What the agent sees.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ObsMode {
    /// The observation dict as dm_control gives it.
    Dict,
    /// The dict flattened into one field `"observations"` in dm_control
    /// order (dm_control's `flat_observation=True`).
    Proprio,
    /// RGB pixels of `size` x `size` from the task's pixel camera, in
    /// [`Observation::pixels`]; `fields` still holds the dict.
    Pixels,
}

/// Options of [`make`]; `Default` is the paper's setting (64x64 pixels,
/// action repeat 2, seed 0).
#[derive(Debug, Clone, PartialEq)]
pub struct DmcOptions {
    pub obs: ObsMode,
    /// Pixel observation width and height.
    pub size: usize,
    /// Camera for pixel observations; `None` takes the task's default.
    pub camera: Option<i64>,
    /// Control steps per agent step (rewards summed; stops at episode end).
    pub action_repeat: usize,
    /// Seed of the task's random generator (initial states, targets).
    pub seed: u64,
    /// How frames are drawn: dm_control's pixels (`Exact`) or the faster
    /// `Fast` (no shadows, no multisampling; see [`RenderQuality`]).
    pub render: RenderQuality,
}

impl Default for DmcOptions {
    fn default() -> Self {
        DmcOptions {
            obs: ObsMode::Pixels,
            size: 64,
            camera: None,
            action_repeat: 2,
            seed: 0,
            render: RenderQuality::Exact,
        }
    }
}

/// Builds a task by name with the given options.
pub fn make(name: &str, options: DmcOptions) -> Result<DmcEnv> {
    let parts = build_task(name)?;
    DmcEnv::new(name, parts, options)
}

/// dm_control's `control.Environment` for one suite task, with the pixel,
/// proprioceptive and action-repeat wrappers built in.
pub struct DmcEnv {
    name: String,
    physics: Physics,
    task: Box<dyn DmcTask>,
    rng: TaskRng,
    options: DmcOptions,
    camera: i64,
    n_sub_steps: usize,
    step_limit: f64,
    step_count: u64,
    reset_next_step: bool,
    /// Renderers by size (pixel observations and video frames often
    /// differ in size; a GL context is costly to rebuild).
    renderers: Vec<Renderer>,
    action_spec: ActionSpec,
}

/// Renderer sizes an environment keeps at once.
const MAX_RENDERERS: usize = 4;

/// dm_control's `compute_n_steps`: physics steps per control step.
pub fn compute_n_steps(control_timestep: f64, physics_timestep: f64) -> Result<usize> {
    if control_timestep < physics_timestep {
        bail!("control timestep {control_timestep} is smaller than the physics timestep {physics_timestep}");
    }
    let ratio = control_timestep / physics_timestep;
    if (ratio - ratio.round()).abs() > 1e-8 {
        bail!("control timestep {control_timestep} is not a multiple of the physics timestep {physics_timestep}");
    }
    Ok(ratio.round() as usize)
}

impl DmcEnv {
    /// Wraps constructed task parts.
    pub fn new(name: &str, parts: TaskParts, options: DmcOptions) -> Result<Self> {
        if options.action_repeat == 0 {
            bail!("{name}: action_repeat must be at least 1");
        }
        if options.obs == ObsMode::Pixels && options.size == 0 {
            bail!("{name}: pixel size must be at least 1");
        }
        let n_sub_steps = match parts.timing {
            Timing::SubSteps(n) => n,
            Timing::ControlTimestep(dt) => compute_n_steps(dt, parts.physics.timestep())?,
        };
        // Same float expression as dm_control (steps are compared to it).
        let step_limit = parts.time_limit / (parts.physics.timestep() * n_sub_steps as f64);
        let action_spec = parts.task.action_spec(&parts.physics);
        let camera = options.camera.unwrap_or(parts.pixel_camera);
        Ok(DmcEnv {
            name: name.to_string(),
            rng: TaskRng::seed_from_u64(options.seed),
            physics: parts.physics,
            task: parts.task,
            options,
            camera,
            n_sub_steps,
            step_limit,
            step_count: 0,
            reset_next_step: true,
            renderers: Vec::new(),
            action_spec,
        })
    }

    pub fn physics(&self) -> &Physics {
        &self.physics
    }
    /// Mutable physics, e.g. to load a recorded state in parity tests.
    pub fn physics_mut(&mut self) -> &mut Physics {
        &mut self.physics
    }
    pub fn options(&self) -> &DmcOptions {
        &self.options
    }
    /// Physics steps per control step.
    pub fn n_sub_steps(&self) -> usize {
        self.n_sub_steps
    }
    /// Seconds per control step (dm_control's `control_timestep()`).
    pub fn control_timestep(&self) -> f64 {
        self.physics.timestep() * self.n_sub_steps as f64
    }
    /// Control steps per episode.
    pub fn step_limit(&self) -> f64 {
        self.step_limit
    }

    /// Reseeds the task's random generator (the next reset uses it).
    pub fn seed(&mut self, seed: u64) {
        self.options.seed = seed;
        self.rng = TaskRng::seed_from_u64(seed);
    }

    /// Renders the current state at any size from any camera (-1 = free).
    pub fn render(&mut self, width: usize, height: usize, camera: i64) -> Result<super::Frame> {
        // A renderer made on another thread cannot be used here (its GL
        // context is bound there); drop those and make new ones.
        self.renderers.retain(|r| r.usable_here());
        let index = match self
            .renderers
            .iter()
            .position(|r| r.size() == (width, height))
        {
            Some(i) => i,
            None => {
                if self.renderers.len() >= MAX_RENDERERS {
                    self.renderers.remove(0);
                }
                self.renderers.push(Renderer::new(
                    &mut self.physics,
                    width,
                    height,
                    self.options.render,
                )?);
                self.renderers.len() - 1
            }
        };
        self.renderers[index]
            .render(&mut self.physics, camera)
            .with_context(|| format!("{}: rendering camera {camera}", self.name))
    }

    /// Renders the pixel-observation view and writes it as PNG.
    pub fn save_frame(&mut self, path: &Path) -> Result<()> {
        let size = self.options.size.max(1);
        let frame = self.render(size, size, self.camera)?;
        frame.save_png(path)
    }

    /// The observation in the configured mode.
    fn observe(&mut self) -> Result<Observation> {
        let dict = self.task.get_observation(&self.physics);
        let fields = match self.options.obs {
            ObsMode::Proprio => vec![("observations".to_string(), flatten(&dict))],
            _ => dict,
        };
        let pixels = if self.options.obs == ObsMode::Pixels {
            let size = self.options.size;
            Some(self.render(size, size, self.camera)?)
        } else {
            None
        };
        Ok(Observation { fields, pixels })
    }

    /// dm_control's `Environment.reset`: reset the physics, let the task
    /// initialise the episode, recompute derived quantities.
    fn reset_physics(&mut self) -> Result<()> {
        self.reset_next_step = false;
        self.step_count = 0;
        // dm_control ignores a PhysicsError raised by the reset itself.
        let _ = self.physics.reset();
        self.task
            .initialize_episode(&mut self.physics, &mut self.rng)
            .with_context(|| format!("{}: initialising an episode", self.name))?;
        self.physics.after_reset()
    }

    /// One control step, as dm_control's `Environment.step` (after the
    /// action checks). Returns (reward, discount, last).
    fn control_step(&mut self, action: &[f64]) -> Result<(f64, f64, bool)> {
        self.task.before_step(action, &mut self.physics)?;
        self.physics
            .step(self.n_sub_steps)
            .with_context(|| format!("{}: physics step", self.name))?;
        self.task.after_step(&mut self.physics)?;
        let reward = self.task.get_reward(&self.physics);
        self.step_count += 1;
        let termination = if self.step_count as f64 >= self.step_limit {
            Some(1.0)
        } else {
            self.task.get_termination(&self.physics)
        };
        match termination {
            Some(discount) => {
                self.reset_next_step = true;
                Ok((reward, discount, true))
            }
            None => Ok((reward, 1.0, false)),
        }
    }

    fn check_action(&self, action: &[f64]) -> Result<()> {
        let want = self.action_spec.dim();
        if action.len() != want {
            bail!(
                "{}: action has {} values, expected {want} (action_dim)",
                self.name,
                action.len()
            );
        }
        if let Some(i) = action.iter().position(|a| !a.is_finite()) {
            bail!(
                "{}: action[{i}] = {} is not finite; actions must be real numbers",
                self.name,
                action[i]
            );
        }
        Ok(())
    }

    /// A dm_control-style first time step of a fresh episode.
    fn first(&mut self) -> Result<TimeStep> {
        self.reset_physics()?;
        Ok(TimeStep {
            step_type: StepType::First,
            reward: None,
            discount: 1.0,
            observation: self.observe()?,
        })
    }

    /// Resets to a recorded physics state instead of a random one (for
    /// parity tests and replays): runs the task's episode initialisation
    /// (deterministic model changes such as target sizes), then writes the
    /// recorded model fields (`(field, object name, values)`, e.g. a target
    /// position drawn at reset) and state, and recomputes derived
    /// quantities.
    pub fn reset_to_state(
        &mut self,
        state: &physics::PhysicsState,
        model_fields: &[(String, String, Vec<f64>)],
    ) -> Result<TimeStep> {
        self.reset_physics()?;
        for (field, name, values) in model_fields {
            self.physics.set_model_field(field, name, values)?;
        }
        self.physics.set_state(state)?;
        self.physics.after_reset()?;
        Ok(TimeStep {
            step_type: StepType::First,
            reward: None,
            discount: 1.0,
            observation: self.observe()?,
        })
    }

    /// The camera pixel observations come from.
    pub fn pixel_camera(&self) -> i64 {
        self.camera
    }
}

/// dm_control's `flatten_observation`: every field raveled and
/// concatenated in dict order.
pub fn flatten(dict: &[(String, ObsArray)]) -> ObsArray {
    let data: Vec<f64> = dict
        .iter()
        .flat_map(|(_, a)| a.data.iter().copied())
        .collect();
    ObsArray {
        shape: vec![data.len()],
        data,
    }
}

/// An observation field from a slice and its shape.
pub fn obs(name: &str, shape: &[usize], data: Vec<f64>) -> (String, ObsArray) {
    debug_assert_eq!(shape.iter().product::<usize>(), data.len(), "{name}");
    (
        name.to_string(),
        ObsArray {
            shape: shape.to_vec(),
            data,
        },
    )
}

/// A scalar observation field (shape `[]`, as numpy's 0-d arrays).
pub fn obs_scalar(name: &str, value: f64) -> (String, ObsArray) {
    obs(name, &[], vec![value])
}

impl Env for DmcEnv {
    fn name(&self) -> &str {
        &self.name
    }

    fn action_spec(&self) -> ActionSpec {
        self.action_spec.clone()
    }

    fn observation_fields(&self) -> Vec<(String, Vec<usize>)> {
        let dict = self.task.get_observation(&self.physics);
        let mut fields: Vec<(String, Vec<usize>)> = match self.options.obs {
            ObsMode::Proprio => vec![("observations".to_string(), flatten(&dict).shape)],
            _ => dict.into_iter().map(|(k, a)| (k, a.shape)).collect(),
        };
        if self.options.obs == ObsMode::Pixels {
            let s = self.options.size;
            fields.push(("pixels".to_string(), vec![s, s, 3]));
        }
        fields
    }

    fn reset(&mut self) -> Result<TimeStep> {
        self.first()
    }

    /// Takes `action_repeat` control steps with the same action (summing
    /// rewards, stopping at the episode's end). After the last step of an
    /// episode the next call starts a new one, as dm_control does.
    fn step(&mut self, action: &[f64]) -> Result<TimeStep> {
        self.check_action(action)?;
        if self.reset_next_step {
            return self.first();
        }
        let mut reward = 0.0;
        let mut discount = 1.0;
        let mut last = false;
        for _ in 0..self.options.action_repeat {
            let (r, d, l) = self.control_step(action)?;
            reward += r;
            discount = d;
            last = l;
            if last {
                break;
            }
        }
        Ok(TimeStep {
            step_type: if last { StepType::Last } else { StepType::Mid },
            reward: Some(reward),
            discount,
            observation: self.observe()?,
        })
    }
}
