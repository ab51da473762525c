//! The environment script API's registrations: every function is documented
//! (`drive doc` is built from them) and the contract's names exist. The env
//! script fixtures (`tests/scripts/env/*.rhai`) run in the shared harness,
//! `tests/script_fixtures.rs`.

/// Every environment function scripts can call has a `///` doc comment
/// (`drive doc` is built from them), and the contract's names exist.
#[test]
fn every_env_function_is_documented() {
    let mut engine = rhai::Engine::new_raw();
    drive::script::env_api::register(&mut engine);
    // The bandit's environment handle sits with its experiment, and the
    // task table (`tasks`, `task_kappa`) in its own file.
    drive::script::bandit_api::register(&mut engine);
    drive::script::task_api::register(&mut engine);
    let fns = drive::script::docs::functions(&engine);
    assert!(fns.len() > 30, "only {} functions registered", fns.len());
    for f in &fns {
        assert!(
            f.doc_comments
                .iter()
                .any(|c| !c.trim_start_matches('/').trim().is_empty()),
            "{} has no doc comment",
            f.signature
        );
    }
    let names: Vec<&str> = fns.iter().map(|f| f.name.as_str()).collect();
    for want in [
        "env",
        "reset",
        "step",
        "obs_map",
        "get$action_dim",
        "get$obs_shape",
        "get$obs_spec",
        "render",
        "save_frame",
        "get$name",
        "tasks",
        "envs",
        "bandit",
        "pull",
        "get$arms",
        "true_means",
        "true_stds",
        "adjusted_regret",
    ] {
        assert!(names.contains(&want), "{want} is not registered");
    }
}
