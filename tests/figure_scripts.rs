//! The paper's figure scripts (`scripts/fig*.rhai`) end to end at tiny
//! sizes: each trains, writes its PNG and its table into the run folder,
//! and records the numbers the figure shows.

mod train;

use serde_json::Value;
use train::{metrics, repo, run_with, scratch, tiny_with};

#[test]
fn fig2_records_the_criterion_analysis_after_every_phase_and_draws_it() {
    let dir = scratch("fig2");
    let run = dir.join("run");
    let settings = tiny_with(&["bin=8", "samples=200"]);
    let _ = run_with(&repo().join("scripts/fig2_criterion.rhai"), &settings, &run).unwrap();
    let records = metrics(&run);
    let trains = records.iter().filter(|r| r["kind"] == "train").count();
    let analyses: Vec<_> = records
        .iter()
        .filter(|r| r["kind"] == "criterion")
        .collect();
    assert!(trains > 0);
    assert_eq!(analyses.len(), trains, "one analysis per training phase");
    for a in &analyses {
        // batch 4 x length 8 start states, in bins of 8: 4 bins.
        let crit = a["criterion"].as_array().unwrap();
        let mean = a["transformed_mean"].as_array().unwrap();
        assert_eq!(crit.len(), 32);
        assert_eq!(mean.len(), 32);
        let mean: Vec<f64> = mean.iter().map(|v| v.as_f64().unwrap()).collect();
        assert!(
            mean.windows(2).all(|w| w[0] <= w[1]),
            "sorted by the transformed mean"
        );
        // Normalised by exp U_max: the best criterion is exactly 1.
        let top = crit.iter().map(|v| v.as_f64().unwrap()).fold(0.0, f64::max);
        assert!((top - 1.0).abs() < 1e-9, "{top}");
        for key in ["r_std_criterion", "r_std_mean"] {
            if let Some(r) = a[key].as_f64() {
                assert!((-1.0..=1.0).contains(&r), "{key} = {r}");
            } else {
                assert_eq!(a[key], Value::Null, "{key}");
            }
        }
    }
    assert!(
        std::fs::metadata(run.join("fig2_criterion.png"))
            .unwrap()
            .len()
            > 1000
    );
    let table = std::fs::read_to_string(run.join("fig2_criterion.md")).unwrap();
    assert_eq!(
        table
            .lines()
            .filter(|l| l.starts_with("| ") && !l.starts_with("| env"))
            .count(),
        trains
    );
}

#[test]
fn fig2_refuses_an_unknown_preset() {
    let dir = scratch("fig2-preset");
    let e = run_with(
        &repo().join("scripts/fig2_criterion.rhai"),
        &tiny_with(&["preset=huge"]),
        &dir.join("run"),
    )
    .unwrap_err();
    assert!(e.contains("unknown preset 'huge'"), "{e}");
}
