//! The run folders a sweep folder lists: what `report/` reads of a sweep's
//! manifest (`sweep.json`, which `sweep::manifest` writes and checks in
//! full). It sits here, below both, so that the report never imports the
//! sweep layer; the manifest's file name and format are defined here once.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};

use crate::durable::{self, Versioned};

/// The manifest's file name in a sweep folder.
pub const SWEEP_MANIFEST: &str = "sweep.json";
/// The manifest's format, which `sweep::manifest::Manifest` writes.
pub const SWEEP_FORMAT: u32 = 1;

/// A sweep manifest's runs, read for their folders only.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SweepListing {
    runs: Vec<ListedRun>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
struct ListedRun {
    /// Relative to the sweep folder.
    dir: String,
}

impl Versioned for SweepListing {
    const FORMAT: u32 = SWEEP_FORMAT;
    const WHAT: &'static str = "sweep manifest";
}

impl SweepListing {
    /// The listing of sweep folder `dir`; `None` when it has no manifest.
    /// Every run folder must be a plain relative path (one beneath `dir`).
    pub fn load(dir: &Path) -> Result<Option<Self>> {
        let path = dir.join(SWEEP_MANIFEST);
        let Some(listing) = durable::read_json_if_present::<SweepListing>(&path)? else {
            return Ok(None);
        };
        for run in &listing.runs {
            crate::beneath::check_plain("runs[].dir", &run.dir)
                .with_context(|| format!("{} (edited by hand?)", path.display()))?;
        }
        Ok(Some(listing))
    }

    /// The run folders, under the sweep folder `dir`, in the manifest's order.
    pub fn run_dirs(&self, dir: &Path) -> Vec<PathBuf> {
        self.runs.iter().map(|r| dir.join(&r.dir)).collect()
    }
}
