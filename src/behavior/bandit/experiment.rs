//! The experiment of Fig. 3: many seeds of a bandit learner on the paper's
//! bandit, with the curves the figure shows.

use std::time::Instant;

use anyhow::{bail, ensure, Context, Result};

use super::{DriveBandit, DriveBanditConfig, EpsilonGreedy};
use crate::behavior::utility::LogUtility;
use crate::env::bandit::Bandit;

/// Which learner an experiment runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Method {
    /// DRIVE's objective (this module's [`DriveBandit`]).
    Drive,
    /// Epsilon-greedy over sample means.
    Greedy,
}

impl Method {
    /// Parses `"drive"` or `"greedy"`.
    pub fn parse(name: &str) -> Result<Self> {
        match name {
            "drive" => Ok(Method::Drive),
            "greedy" => Ok(Method::Greedy),
            other => bail!(
                "bandit experiment: unknown method {other:?}; valid methods: \"drive\", \"greedy\""
            ),
        }
    }

    pub fn name(&self) -> &'static str {
        match self {
            Method::Drive => "drive",
            Method::Greedy => "greedy",
        }
    }
}

/// Settings of one experiment.
#[derive(Debug, Clone)]
pub struct ExperimentConfig {
    pub method: Method,
    /// Number of independent runs; run `i` uses seed `first_seed + i` for
    /// both the bandit's rewards and the learner's own randomness.
    pub seeds: usize,
    pub first_seed: u64,
    /// Pulls per run.
    pub steps: usize,
    /// Exploration rate of the greedy baseline.
    pub epsilon: f64,
    /// Settings of the DRIVE learner.
    pub drive: DriveBanditConfig,
}

impl Default for ExperimentConfig {
    /// The paper's setting: 50 seeds x 1000 steps, epsilon 0.1.
    fn default() -> Self {
        ExperimentConfig {
            method: Method::Drive,
            seeds: 50,
            first_seed: 0,
            steps: 1000,
            epsilon: 0.1,
            drive: DriveBanditConfig::default(),
        }
    }
}

/// Curves (one value per step, averaged over seeds) and final figures.
#[derive(Debug, Clone)]
pub struct ExperimentResult {
    pub method: Method,
    pub seeds: usize,
    pub steps: usize,
    /// The arm (0-based) that is optimal under eq. 28.
    pub optimal_arm: usize,
    /// Adjusted regret (eq. 28) of the arm pulled at step t.
    pub regret: Vec<f64>,
    /// `rho(t) / t`: the average adjusted regret per step so far (Fig. 3).
    pub average_regret: Vec<f64>,
    /// Fraction of seeds that pulled the optimal arm at step t.
    pub optimal_action: Vec<f64>,
    /// `visitation[a][t]`: fraction of the pulls up to step t that went to arm a.
    pub visitation: Vec<Vec<f64>>,
    /// `pick_rate[a][t]`: fraction of seeds that pulled arm a at step t.
    pub pick_rate: Vec<Vec<f64>>,
    /// Every pulled arm, `arms[seed][t]`.
    pub arms: Vec<Vec<usize>>,
    /// Wall-clock seconds the runs took.
    pub seconds: f64,
}

impl ExperimentResult {
    /// `rho(T) / T` at the end.
    pub fn final_average_regret(&self) -> f64 {
        self.average_regret.last().copied().unwrap_or(0.0)
    }

    /// Mean over the last `window` steps of a per-step curve.
    pub fn tail_mean(curve: &[f64], window: usize) -> f64 {
        let w = window.clamp(1, curve.len().max(1));
        curve[curve.len().saturating_sub(w)..].iter().sum::<f64>() / w as f64
    }
}

/// Runs the experiment. `utility` is `log u` of DRIVE's `J_U` (ignored by greedy).
pub fn run(cfg: &ExperimentConfig, utility: &dyn LogUtility) -> Result<ExperimentResult> {
    ensure!(
        cfg.seeds >= 1,
        "bandit experiment: seeds must be >= 1, got {}",
        cfg.seeds
    );
    ensure!(
        cfg.steps >= 1,
        "bandit experiment: steps must be >= 1, got {}",
        cfg.steps
    );
    let start = Instant::now();
    let seeds: Vec<u64> = (0..cfg.seeds as u64).map(|i| cfg.first_seed + i).collect();
    let mut envs: Vec<Bandit> = seeds.iter().map(|&s| Bandit::paper(s)).collect();
    let num_arms = envs[0].num_arms();
    let regrets = envs[0].adjusted_regrets();
    let optimal_arm = envs[0].optimal_arm();

    let mut learner = match cfg.method {
        Method::Drive => Learner::Drive(Box::new(DriveBandit::new(
            num_arms,
            &seeds,
            cfg.drive.clone(),
        )?)),
        Method::Greedy => Learner::Greedy(EpsilonGreedy::new(num_arms, &seeds, cfg.epsilon)?),
    };
    let mut arms = vec![Vec::with_capacity(cfg.steps); cfg.seeds];
    for step in 0..cfg.steps {
        let chosen = learner.act()?;
        let rewards = chosen
            .iter()
            .zip(envs.iter_mut())
            .map(|(&a, env)| env.pull(a))
            .collect::<Result<Vec<f64>>>()?;
        learner
            .learn(&chosen, &rewards, utility)
            .with_context(|| format!("bandit experiment, step {step}"))?;
        for (run, &a) in chosen.iter().enumerate() {
            arms[run].push(a);
        }
    }
    Ok(curves(
        cfg,
        arms,
        &regrets,
        optimal_arm,
        num_arms,
        start.elapsed().as_secs_f64(),
    ))
}

enum Learner {
    Drive(Box<DriveBandit>),
    Greedy(EpsilonGreedy),
}

impl Learner {
    fn act(&mut self) -> Result<Vec<usize>> {
        match self {
            Learner::Drive(d) => d.act(),
            Learner::Greedy(g) => Ok(g.act()),
        }
    }

    fn learn(&mut self, arms: &[usize], rewards: &[f64], utility: &dyn LogUtility) -> Result<()> {
        match self {
            Learner::Drive(d) => {
                d.observe(arms, rewards)?;
                d.update(utility)?;
            }
            Learner::Greedy(g) => g.observe(arms, rewards),
        }
        Ok(())
    }
}

fn curves(
    cfg: &ExperimentConfig,
    arms: Vec<Vec<usize>>,
    regrets: &[f64],
    optimal_arm: usize,
    num_arms: usize,
    seconds: f64,
) -> ExperimentResult {
    let (runs, steps) = (cfg.seeds as f64, cfg.steps);
    let mut regret = vec![0.0; steps];
    let mut pick_rate = vec![vec![0.0; steps]; num_arms];
    for run in &arms {
        for (t, &a) in run.iter().enumerate() {
            regret[t] += regrets[a] / runs;
            pick_rate[a][t] += 1.0 / runs;
        }
    }
    // Averages over seeds commute with running means over steps.
    let running_mean = |xs: &[f64]| -> Vec<f64> {
        let mut sum = 0.0;
        xs.iter()
            .enumerate()
            .map(|(t, x)| {
                sum += x;
                sum / (t + 1) as f64
            })
            .collect()
    };
    let average_regret = running_mean(&regret); // rho(t) / t, eq. 28
    let visitation = pick_rate.iter().map(|p| running_mean(p)).collect();
    ExperimentResult {
        method: cfg.method,
        seeds: cfg.seeds,
        steps,
        optimal_arm,
        regret,
        average_regret,
        optimal_action: pick_rate[optimal_arm].clone(),
        visitation,
        pick_rate,
        arms,
        seconds,
    }
}
