//! Per-step seeding of libtorch's global generator.
//!
//! tch cannot save torch's RNG state, so every native step that samples
//! reseeds the generator from `(run seed, kind, step counter)` first. A
//! resumed run that restores the counters then draws exactly the numbers an
//! uninterrupted run would have drawn, without saving any RNG state.

use anyhow::{Context, Result};
use std::collections::HashMap;
use tch::Tensor;

/// A 64-bit FNV-1a hash of `kind`, mixed with `seed` and `counter` through
/// SplitMix64 so neighbouring counters give unrelated seeds.
pub fn step_seed(seed: u64, kind: &str, counter: u64) -> i64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in kind.bytes() {
        h ^= b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    let mut z = seed ^ h ^ counter.wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    // libtorch takes a signed seed; keep it non-negative.
    (z >> 1) as i64
}

/// Reseeds libtorch (CPU and CUDA) for step `counter` of `kind`.
pub fn seed_step(seed: u64, kind: &str, counter: u64) {
    tch::manual_seed(step_seed(seed, kind, counter));
}

/// Named step counters that travel with a model's checkpoint.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct StepCounters {
    /// The run seed the counters are combined with.
    pub seed: u64,
    counts: Vec<(&'static str, u64)>,
}

impl StepCounters {
    /// Counters for the given kinds, all at zero.
    pub fn new(seed: u64, kinds: &[&'static str]) -> Self {
        StepCounters {
            seed,
            counts: kinds.iter().map(|k| (*k, 0)).collect(),
        }
    }

    /// The current count of `kind` (0 for an unknown kind).
    pub fn get(&self, kind: &str) -> u64 {
        self.counts
            .iter()
            .find(|(k, _)| *k == kind)
            .map(|(_, c)| *c)
            .unwrap_or(0)
    }

    /// Reseeds libtorch for the next step of `kind` and advances its counter.
    pub fn seed_next(&mut self, kind: &'static str) {
        let seed = self.seed;
        let slot = match self.counts.iter_mut().find(|(k, _)| *k == kind) {
            Some((_, c)) => c,
            None => {
                self.counts.push((kind, 0));
                &mut self.counts.last_mut().expect("just pushed").1
            }
        };
        seed_step(seed, kind, *slot);
        *slot += 1;
    }

    /// The seed and counts as int64 scalar tensors named `prefix.seed`,
    /// `prefix.<kind>` (the seed's bits are stored as-is).
    pub fn state_tensors(&self, prefix: &str) -> Vec<(String, Tensor)> {
        let mut out = vec![(format!("{prefix}.seed"), Tensor::from(self.seed as i64))];
        for (k, c) in &self.counts {
            out.push((format!("{prefix}.{k}"), Tensor::from(*c as i64)));
        }
        out
    }

    /// Restores what [`StepCounters::state_tensors`] wrote.
    pub fn load_state(&mut self, tensors: &HashMap<String, Tensor>, prefix: &str) -> Result<()> {
        let read = |name: String| -> Result<u64> {
            let t = tensors
                .get(&name)
                .with_context(|| format!("step counter '{name}' is missing"))?;
            anyhow::ensure!(
                t.kind() == tch::Kind::Int64 && t.numel() == 1,
                "step counter '{name}' must be one int64, got {:?} of shape {:?}",
                t.kind(),
                t.size()
            );
            Ok(t.f_int64_value(&[])? as u64)
        };
        let seed = read(format!("{prefix}.seed"))?;
        let mut counts = self.counts.clone();
        for (k, c) in counts.iter_mut() {
            *c = read(format!("{prefix}.{k}"))?;
        }
        self.seed = seed;
        self.counts = counts;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seeds_differ_by_kind_and_counter_and_repeat_exactly() {
        let a = step_seed(7, "train", 0);
        assert_eq!(a, step_seed(7, "train", 0));
        assert_ne!(a, step_seed(7, "train", 1));
        assert_ne!(a, step_seed(7, "behavior", 0));
        assert_ne!(a, step_seed(8, "train", 0));
        assert!(a >= 0);
    }

    #[test]
    fn counters_round_trip_and_reseed() {
        let mut c = StepCounters::new(3, &["train", "act"]);
        c.seed_next("train");
        let x = Tensor::randn([4], (tch::Kind::Float, tch::Device::Cpu));
        c.seed_next("train");
        assert_eq!(c.get("train"), 2);
        let saved: HashMap<String, Tensor> = c.state_tensors("counter").into_iter().collect();
        let mut d = StepCounters::new(0, &["train", "act"]);
        d.load_state(&saved, "counter").unwrap();
        assert_eq!(c, d);
        // Replaying step 0 draws the same numbers.
        seed_step(3, "train", 0);
        let y = Tensor::randn([4], (tch::Kind::Float, tch::Device::Cpu));
        assert!(x.equal(&y));
        let missing: HashMap<String, Tensor> = HashMap::new();
        assert!(d.load_state(&missing, "counter").is_err());
    }

    #[test]
    fn a_counter_of_the_wrong_shape_or_kind_is_an_error() {
        let c = StepCounters::new(3, &["train"]);
        for bad in [
            Tensor::from_slice(&[1i64, 2]),
            Tensor::from_slice(&[1.5f32]),
            Tensor::zeros([0], (tch::Kind::Int64, tch::Device::Cpu)),
        ] {
            let mut saved: HashMap<String, Tensor> =
                c.state_tensors("counter").into_iter().collect();
            saved.insert("counter.train".into(), bad);
            let mut d = StepCounters::new(0, &["train"]);
            let err = format!("{:#}", d.load_state(&saved, "counter").unwrap_err());
            assert!(
                err.contains("step counter 'counter.train' must be one int64"),
                "{err}"
            );
            assert_eq!(d, StepCounters::new(0, &["train"]), "left unchanged");
        }
    }
}
