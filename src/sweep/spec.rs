//! What a sweep is: a script, fixed `--set` values, a grid of keys with
//! values, and seeds; expanded into one run per grid point and seed, each
//! with a readable folder name `<key=value,...>/seed-<n>`.

use anyhow::{bail, ensure, Context as _, Result};
use serde::{Deserialize, Serialize};
use std::collections::BTreeSet;

/// One grid dimension: `--grid key=v1,v2,...`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct GridAxis {
    pub key: String,
    pub values: Vec<String>,
}

/// The most runs one sweep may have: far above any real sweep, and a stop
/// before a typo like `--seeds 0..100000000` allocates gigabytes.
pub const MAX_RUNS: usize = 100_000;

/// The largest seed: libtorch and the scripts take seeds as signed 64-bit
/// ints, so a larger one would silently wrap onto another run's seed.
pub const MAX_SEED: u64 = i64::MAX as u64;

impl GridAxis {
    /// Parses `key=v1,v2,...` (values trimmed; an empty list is an error).
    pub fn parse(item: &str) -> Result<Self> {
        let (key, values) = item
            .split_once('=')
            .with_context(|| format!("--grid `{item}`: expected key=value1,value2,..."))?;
        let values: Vec<String> = values
            .split(',')
            .map(|v| v.trim().to_string())
            .filter(|v| !v.is_empty())
            .collect();
        Self::new(key.trim(), values).map_err(|e| anyhow::anyhow!("--grid `{item}`: {e:#}"))
    }

    /// The axis `key` with `values` as given (`sweep()` passes them one by
    /// one, so a value may hold a comma); the same checks as [`GridAxis::parse`].
    pub fn new(key: &str, values: Vec<String>) -> Result<Self> {
        check_key(key)?;
        ensure!(
            !values.is_empty(),
            "the grid of `{key}` is empty (give at least one value)"
        );
        ensure!(
            values.len() <= MAX_RUNS,
            "the grid of `{key}` has {} values, more than a sweep may run ({MAX_RUNS})",
            values.len()
        );
        let mut seen = BTreeSet::new();
        for v in &values {
            ensure!(
                seen.insert(v.as_str()),
                "the value `{v}` of `{key}` is given twice"
            );
        }
        Ok(GridAxis {
            key: key.to_string(),
            values,
        })
    }
}

/// Checks a settings key as `--set` does, and that it is not the seed.
fn check_key(key: &str) -> Result<()> {
    ensure!(
        !key.is_empty()
            && key
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '.' | '-')),
        "the key `{key}` must be letters, digits, `_`, `.` or `-`"
    );
    ensure!(
        key != "seed",
        "`seed` is not a grid key: give the seeds with --seeds (e.g. --seeds 0..5)"
    );
    Ok(())
}

/// Parses `--seeds`: a half-open range `A..B` (as Rust writes it), or a
/// comma-separated list `0,3,7`.
pub fn parse_seeds(text: &str) -> Result<Vec<u64>> {
    let text = text.trim();
    let seeds: Vec<u64> = if let Some((a, b)) = text.split_once("..") {
        let parse = |s: &str| {
            s.trim()
                .parse::<u64>()
                .with_context(|| format!("--seeds `{text}`: `{s}` is not a seed (0, 1, 2, ...)"))
        };
        let (a, b) = (parse(a)?, parse(b)?);
        ensure!(
            b.saturating_sub(a) <= MAX_RUNS as u64,
            "--seeds `{text}` names {} seeds, more than a sweep may run ({MAX_RUNS})",
            b - a
        );
        (a..b).collect()
    } else {
        text.split(',')
            .filter(|s| !s.trim().is_empty())
            .map(|s| {
                s.trim().parse::<u64>().with_context(|| {
                    format!("--seeds `{text}`: `{s}` is not a seed (0, 1, 2, ...)")
                })
            })
            .collect::<Result<_>>()?
    };
    ensure!(
        !seeds.is_empty(),
        "--seeds `{text}` is empty (a range A..B runs A to B-1, e.g. 0..5)"
    );
    ensure!(
        seeds.len() <= MAX_RUNS,
        "--seeds `{text}` names {} seeds, more than a sweep may run ({MAX_RUNS})",
        seeds.len()
    );
    if let Some(big) = seeds.iter().find(|s| **s > MAX_SEED) {
        bail!("--seeds `{text}`: seed {big} is larger than the largest seed ({MAX_SEED})");
    }
    let unique: BTreeSet<u64> = seeds.iter().copied().collect();
    ensure!(
        unique.len() == seeds.len(),
        "--seeds `{text}`: a seed is given twice"
    );
    Ok(seeds)
}

/// The sweep's definition (what makes two sweeps the same one).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Definition {
    /// The script, as an absolute path.
    pub script: String,
    /// Fixed `--set key=value` items, given to every run.
    pub set: Vec<String>,
    pub grid: Vec<GridAxis>,
    pub seeds: Vec<u64>,
}

/// One run of the sweep.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunSpec {
    /// Its folder, relative to the sweep folder.
    pub dir: String,
    /// The grid point: `(key, value)` in grid order.
    pub point: Vec<(String, String)>,
    pub seed: u64,
}

impl RunSpec {
    /// The `--set` items of this run: the fixed ones, then the grid point.
    pub fn settings(&self, def: &Definition) -> Vec<String> {
        def.set
            .iter()
            .cloned()
            .chain(self.point.iter().map(|(k, v)| format!("{k}={v}")))
            .collect()
    }
}

impl Definition {
    /// Checks the keys: each `--set` is `key=value`, no key twice, none both
    /// fixed and in the grid.
    pub fn validate(&self) -> Result<()> {
        let mut keys = BTreeSet::new();
        for item in &self.set {
            let (key, _) = item
                .split_once('=')
                .with_context(|| format!("--set `{item}`: expected key=value"))?;
            let key = key.trim();
            check_key(key).with_context(|| format!("--set `{item}`"))?;
            ensure!(
                keys.insert(key.to_string()),
                "--set: the key `{key}` is given twice"
            );
        }
        for axis in &self.grid {
            if keys.contains(&axis.key) {
                bail!(
                    "the key `{}` is given both by --set and by --grid; give it once",
                    axis.key
                );
            }
            ensure!(
                keys.insert(axis.key.clone()),
                "--grid: the key `{}` is given twice (list all its values in one --grid)",
                axis.key
            );
            ensure!(
                !axis.values.is_empty(),
                "--grid {}: the grid is empty",
                axis.key
            );
        }
        ensure!(!self.seeds.is_empty(), "--seeds: no seeds");
        Ok(())
    }

    /// Every grid point (the cartesian product of the axes, the first axis
    /// slowest); one empty point without axes.
    pub fn points(&self) -> Vec<Vec<(String, String)>> {
        let mut points = vec![Vec::new()];
        for axis in &self.grid {
            let mut next = Vec::with_capacity(points.len() * axis.values.len());
            for p in &points {
                for v in &axis.values {
                    let mut q = p.clone();
                    q.push((axis.key.clone(), v.clone()));
                    next.push(q);
                }
            }
            points = next;
        }
        points
    }

    /// Every run, grid point by grid point, seeds innermost; folder names
    /// must be distinct after making values safe for a file name.
    pub fn runs(&self) -> Result<Vec<RunSpec>> {
        self.validate()?;
        let count = self
            .grid
            .iter()
            .try_fold(self.seeds.len(), |n, axis| n.checked_mul(axis.values.len()))
            .filter(|n| *n <= MAX_RUNS);
        ensure!(
            count.is_some(),
            "the sweep would have more than {MAX_RUNS} runs (grid points times seeds); split it"
        );
        let mut runs = Vec::new();
        let mut names = BTreeSet::new();
        for point in self.points() {
            let group = point_dir(&point);
            for &seed in &self.seeds {
                let dir = if group.is_empty() {
                    format!("seed-{seed}")
                } else {
                    format!("{group}/seed-{seed}")
                };
                ensure!(
                    names.insert(dir.clone()),
                    "two runs would share the folder {dir}: grid values that differ only in characters a folder name cannot hold"
                );
                runs.push(RunSpec {
                    dir,
                    point: point.clone(),
                    seed,
                });
            }
        }
        Ok(runs)
    }

    /// The script's file name: all of its path that makes the sweep.
    pub fn script_name(&self) -> String {
        std::path::Path::new(&self.script)
            .file_name()
            .map_or_else(|| self.script.clone(), |n| n.to_string_lossy().into_owned())
    }

    /// A short stable id of the definition (CRC-32 of its JSON with the
    /// script reduced to its file name), recorded in every run folder of the
    /// sweep. The script's folder is left out so that the same sweep, rerun
    /// from another checkout or another copy of the binary, is still the
    /// same sweep (ids written before this hashed the full path).
    pub fn id(&self) -> String {
        let portable = Definition {
            script: self.script_name(),
            ..self.clone()
        };
        let json = serde_json::to_vec(&portable).unwrap_or_default();
        format!("{:08x}", crc32fast::hash(&json))
    }
}

/// `key=value,key2=value2` for a grid point, each character a folder name
/// should not hold (`/`, spaces, ...) replaced by `_`.
pub fn point_dir(point: &[(String, String)]) -> String {
    point
        .iter()
        .map(|(k, v)| format!("{k}={}", safe_name(v)))
        .collect::<Vec<_>>()
        .join(",")
}

fn safe_name(value: &str) -> String {
    value
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || matches!(c, '.' | '-' | '_' | '+') {
                c
            } else {
                '_'
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn def(grid: &[&str], seeds: &str) -> Definition {
        Definition {
            script: "/x/quick.rhai".into(),
            set: vec!["steps=400".into()],
            grid: grid.iter().map(|g| GridAxis::parse(g).unwrap()).collect(),
            seeds: parse_seeds(seeds).unwrap(),
        }
    }

    #[test]
    fn grid_expands_into_readable_run_folders() {
        let d = def(
            &["task=walker-walk,cheetah-run", "agent.branching=true,false"],
            "0..2",
        );
        let runs = d.runs().unwrap();
        assert_eq!(runs.len(), 8);
        let dirs: Vec<&str> = runs.iter().map(|r| r.dir.as_str()).collect();
        assert_eq!(
            &dirs[..3],
            [
                "task=walker-walk,agent.branching=true/seed-0",
                "task=walker-walk,agent.branching=true/seed-1",
                "task=walker-walk,agent.branching=false/seed-0",
            ]
        );
        assert_eq!(
            runs[7].settings(&d),
            ["steps=400", "task=cheetah-run", "agent.branching=false"]
        );
        assert_eq!(runs[7].seed, 1);
        // Seeds only: no grid folder.
        assert_eq!(def(&[], "3,5").runs().unwrap()[1].dir, "seed-5");
    }

    #[test]
    fn seeds_parse_as_ranges_or_lists() {
        assert_eq!(parse_seeds("0..5").unwrap(), [0, 1, 2, 3, 4]);
        assert_eq!(parse_seeds("7, 2").unwrap(), [7, 2]);
        for bad in ["3..3", "", "a..4", "1,1", "-1"] {
            assert!(parse_seeds(bad).is_err(), "{bad}");
        }
        let err = parse_seeds("5..2").unwrap_err().to_string();
        assert!(err.contains("empty"), "{err}");
        // Bounded before anything is allocated, and below 2^63.
        let err = parse_seeds("0..18446744073709551615")
            .unwrap_err()
            .to_string();
        assert!(err.contains("more than a sweep may run"), "{err}");
        let err = parse_seeds("9223372036854775808").unwrap_err().to_string();
        assert!(err.contains("largest seed"), "{err}");
        let comma = GridAxis::new("name", vec!["x,y".into(), "z".into()]).unwrap();
        assert_eq!(comma.values.len(), 2);
    }

    #[test]
    fn bad_grids_are_clear_errors() {
        let err = GridAxis::parse("task=").unwrap_err().to_string();
        assert!(err.contains("the grid of `task` is empty"), "{err}");
        assert!(GridAxis::parse("task").is_err());
        assert!(GridAxis::parse("a b=1").is_err());
        assert!(GridAxis::parse("task=a,a").is_err());
        let err = format!("{:#}", GridAxis::parse("seed=1,2").unwrap_err());
        assert!(err.contains("--seeds"), "{err}");
        let twice = Definition {
            grid: vec![GridAxis::parse("steps=1,2").unwrap()],
            ..def(&[], "0")
        };
        let err = twice.runs().unwrap_err().to_string();
        assert!(err.contains("both by --set and by --grid"), "{err}");
        let clash = def(&["name=a/b,a_b"], "0");
        assert!(clash
            .runs()
            .unwrap_err()
            .to_string()
            .contains("share the folder"));
    }

    #[test]
    fn the_id_follows_the_definition() {
        let a = def(&["task=a,b"], "0..2");
        assert_eq!(a.id(), def(&["task=a,b"], "0..2").id());
        assert_ne!(a.id(), def(&["task=a,c"], "0..2").id());
        assert_ne!(a.id(), def(&["task=a,b"], "0..3").id());
        // The same script in another folder is the same sweep; another script is not.
        let moved = Definition {
            script: "/elsewhere/checkout/scripts/quick.rhai".into(),
            ..a.clone()
        };
        assert_eq!(moved.script_name(), "quick.rhai");
        assert_eq!(a.id(), moved.id());
        let other = Definition {
            script: "/x/mini.rhai".into(),
            ..a.clone()
        };
        assert_ne!(a.id(), other.id());
    }
}
