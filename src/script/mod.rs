//! The script API: Rhai registrations only, no learning logic.
//!
//! Each layer's API lives in its own file and exposes `register(engine)`;
//! [`register_all`] is the one list of them that the runtime calls.
pub mod agent_api;
pub mod args;
pub mod bandit_api;
pub mod context;
pub mod docs;
pub mod env_api;
pub mod handles;
pub mod permissions;
pub mod plot_api;
pub mod progress;
pub mod replay_api;
pub mod run_api;
pub mod sizes;
pub mod steps;
pub mod sweep_api;
pub mod system_api;
pub mod task_api;
pub mod tensor;
pub mod testing;
pub mod train_config;
pub mod utility_api;
pub mod world_model_api;

/// Registers every layer's script API. Add one line per layer here.
pub fn register_all(engine: &mut rhai::Engine) {
    tensor::register(engine);
    testing::register(engine);
    progress::register(engine);
    replay_api::register(engine);
    run_api::register(engine);
    plot_api::register(engine);
    system_api::register(engine);
    env_api::register(engine);
    task_api::register(engine);
    utility_api::register(engine);
    world_model_api::register(engine);
    agent_api::register(engine);
    bandit_api::register(engine);
    sweep_api::register(engine);
}
