//! Likelihood models (utility transforms) and risk functionals for scripts.
//!
//! ```rhai
//! let u = utility("logistic", #{k: 1.0, c: 0.0});   // a built-in likelihood
//! let v = utility(|x| x / 2.0);                      // a script likelihood: log u(U)
//! let c = criterion(#{mean: 1.0, std: 0.5}, u);      // log E_p[u(U)] (eq. 18)
//! let r = entropic_risk(#{mean: 1.0, std: 0.5}, -1.0);
//! ```
//!
//! A script likelihood is a Rhai function of one Tensor that returns
//! `log u(U)` as a Tensor of the same shape. It runs once on the whole batch
//! of returns with the autograd graph attached, so the policy's gradient
//! flows through it exactly as through a built-in.

use super::args::{err, ApiResult};
use super::handles::{builtin, UtilityHandle};
use super::tensor::{from_dynamic, Tensor};
use crate::behavior::distributions::Normal;
use crate::behavior::utility::{self, LogUtility};
use rhai::plugin::*;
use rhai::{Dynamic, FnPtr, Map, NativeCallContext};

/// A Normal return distribution from a script map `#{mean, std}` (numbers or Tensors).
pub fn normal_arg(dist: &Map, what: &str) -> ApiResult<Normal> {
    let get = |key: &str| -> ApiResult<tch::Tensor> {
        let v = dist.get(key).ok_or_else(|| {
            err(format!(
                "{what}: the distribution map needs `{key}` (a number or Tensor)"
            ))
        })?;
        let t = match v.as_float() {
            Ok(x) => tch::Tensor::from(x),
            Err(_) => from_dynamic(v)?,
        };
        Ok(t.to_kind(tch::Kind::Double))
    };
    let (mean, std) = (get("mean")?, get("std")?);
    if std.numel() > 0 && std.min().double_value(&[]) < 0.0 {
        return Err(err(format!("{what}: `std` must be non-negative")));
    }
    let shape = mean
        .f_broadcast_to(std.size())
        .map(|m| m.size())
        .or_else(|_| std.f_broadcast_to(mean.size()).map(|s| s.size()))
        .map_err(|_| {
            err(format!(
                "{what}: mean {:?} and std {:?} do not broadcast",
                mean.size(),
                std.size()
            ))
        })?;
    Ok(Normal::new(
        mean.broadcast_to(shape.as_slice()),
        std.to_device(mean.device()).broadcast_to(shape.as_slice()),
    ))
}

fn scalar_or_tensor(t: tch::Tensor) -> Dynamic {
    if t.dim() == 0 {
        Dynamic::from_float(t.double_value(&[]))
    } else {
        Dynamic::from(Tensor(t.to_kind(tch::Kind::Float)))
    }
}

#[export_module]
pub mod utility_module {
    use super::*;
    use rhai::{FLOAT, INT};

    /// A built-in **likelihood model** `p(O=1|U) ∝ u(U)` by name (used in
    /// `J_U = E[log u(U_hat)]`, eq. 9; not a risk functional):
    /// - `"exp"`: `u = exp(U)`, the paper's eq. 8, `J_U = E[U]` (risk neutral under the Jensen bound);
    /// - `"logistic"`: `u = sigmoid(k (U - c))` with `k = 1, c = 0` (risk averse: concave `log u`);
    /// - `"softplus"`: `u = softplus(k (U - c)) / k` with `k = 1, c = 0` (exp-like below `c`, log utility above).
    #[rhai_fn(name = "utility", return_raw)]
    pub fn utility_named(name: &str) -> ApiResult<UtilityHandle> {
        builtin(name, &Map::new()).map(UtilityHandle::Builtin)
    }
    /// A built-in **likelihood model** with options (a likelihood, not a risk functional):
    /// `utility("exp", #{temperature})` is `u = exp(U / temperature)`;
    /// `utility("logistic", #{k, c})` is `u = sigmoid(k (U - c))`, a bounded likelihood whose
    /// concave log makes the agent avoid risk; `utility("softplus", #{k, c})` is
    /// `u = softplus(k (U - c)) / k`: the paper's exp at temperature `1/k` far below `c`,
    /// the log (Kelly) utility `log(U - c)` far above it.
    #[rhai_fn(name = "utility", return_raw)]
    pub fn utility_with(name: &str, opts: Map) -> ApiResult<UtilityHandle> {
        builtin(name, &opts).map(UtilityHandle::Builtin)
    }
    /// A script-defined **likelihood model**: `f` takes a Tensor of returns `U` and returns
    /// `log u(U)` as a Tensor of the same shape (e.g. `utility(|u| u / 2.0)` imitates
    /// `utility("exp", #{temperature: 2.0})`). It runs natively on the whole batch with
    /// autograd, so it shapes the policy gradient like a built-in. `u` must be positive and
    /// increasing for the bound of eq. 9 to hold.
    #[rhai_fn(name = "utility")]
    pub fn utility_script(f: FnPtr) -> UtilityHandle {
        let name = format!("script:{}", f.fn_name());
        UtilityHandle::Script { f, name }
    }
    /// A script-defined likelihood model (see `utility(f)`) with a name for logs.
    #[rhai_fn(name = "utility")]
    pub fn utility_script_named(f: FnPtr, name: &str) -> UtilityHandle {
        UtilityHandle::Script {
            f,
            name: name.to_string(),
        }
    }
    /// The transform's name, e.g. `exp`, `logistic(k=1, c=0)`, `script:anon$...`.
    #[rhai_fn(get = "name", pure)]
    pub fn name(u: &mut UtilityHandle) -> String {
        u.name()
    }
    /// What the transform is: always `"likelihood"` (a model p(O=1|U) used inside J_U).
    /// `criterion` and `entropic_risk` are the risk functionals.
    #[rhai_fn(get = "role", pure)]
    pub fn role(_u: &mut UtilityHandle) -> String {
        "likelihood".to_string()
    }
    /// `log u(U)` of a Tensor of returns, elementwise, with autograd.
    #[rhai_fn(name = "log_u", return_raw)]
    pub fn log_u(
        context: NativeCallContext,
        u: &mut UtilityHandle,
        returns: Tensor,
    ) -> ApiResult<Tensor> {
        let handle = u.clone();
        handle
            .bind(&context)
            .log_utility(&returns.0)
            .map(Tensor)
            .map_err(|e| err(format!("{e:#}")))
    }
    /// The exact optimality criterion `log E_p[u(U)]` (eq. 18, Fig. 2) — a **risk functional**
    /// of the return distribution `dist = #{mean, std}` (numbers or Tensors, a Normal) under the
    /// likelihood `u`. Closed form for `exp` (`mu + sigma^2/2`) and exp with temperature T
    /// (`mu/T + sigma^2/(2T^2)`); a Monte Carlo estimate with 10000 draws otherwise. Returns a
    /// number for scalar inputs, else a Tensor.
    #[rhai_fn(name = "criterion", return_raw)]
    pub fn criterion(
        context: NativeCallContext,
        dist: Map,
        u: UtilityHandle,
    ) -> ApiResult<Dynamic> {
        criterion_samples(context, dist, u, 10_000)
    }
    /// `criterion(dist, u)` with `samples` Monte Carlo draws where no closed form exists
    /// (a risk functional: `log E_p[u(U)]`, eq. 18).
    #[rhai_fn(name = "criterion", return_raw)]
    pub fn criterion_samples(
        context: NativeCallContext,
        dist: Map,
        u: UtilityHandle,
        samples: INT,
    ) -> ApiResult<Dynamic> {
        let normal = normal_arg(&dist, "criterion")?;
        let out = match &u {
            UtilityHandle::Builtin(b) => utility::exact_criterion(&normal, b, samples),
            UtilityHandle::Script { .. } => {
                utility::criterion_monte_carlo(&normal, &u.bind(&context), samples)
            }
        }
        .map_err(|e| err(format!("{e:#}")))?;
        Ok(scalar_or_tensor(out))
    }
    /// The criterion analysis of Fig. 2 (App. C.1) on return distributions `dist = #{mean, std}`
    /// (Tensors of the points of a batch): `E_p[exp U]` from `opts.samples` (1000) draws per
    /// point against the transformed mean `exp E_p[U]`, both normalised by `exp U_max`, sorted by
    /// the transformed mean, and the correlation of the std with each in bins of `opts.bin` (100)
    /// points of that order. `opts.seed` (0) seeds the draws. Returns plain arrays:
    /// `#{transformed_mean, criterion, std, r_std_criterion, r_std_mean}` (the last two per bin).
    #[rhai_fn(name = "criterion_analysis", return_raw)]
    pub fn criterion_analysis(dist: Map, opts: Map) -> ApiResult<Map> {
        for k in opts.keys() {
            if !["samples", "bin", "seed"].contains(&k.as_str()) {
                return Err(err(format!(
                    "criterion_analysis: unknown option `{k}` (valid: samples, bin, seed)"
                )));
            }
        }
        let int = |k: &str, d: INT| -> ApiResult<INT> {
            match opts.get(k) {
                None => Ok(d),
                Some(v) => v
                    .as_int()
                    .map_err(|_| err(format!("criterion_analysis: `{k}` must be an integer"))),
            }
        };
        let (samples, bin, seed) = (int("samples", 1000)?, int("bin", 100)?, int("seed", 0)?);
        if bin < 3 {
            return Err(err(format!(
                "criterion_analysis: `bin` must be at least 3, got {bin}"
            )));
        }
        let normal = normal_arg(&dist, "criterion_analysis")?;
        tch::manual_seed(seed);
        let a = crate::behavior::criterion_analysis::analyse(
            &normal.mean,
            &normal.std,
            samples,
            bin as usize,
        )
        .map_err(|e| err(format!("{e:#}")))?;
        let arr =
            |v: Vec<f64>| Dynamic::from_array(v.into_iter().map(Dynamic::from_float).collect());
        let mut out = Map::new();
        out.insert("transformed_mean".into(), arr(a.transformed_mean));
        out.insert("criterion".into(), arr(a.criterion));
        out.insert("std".into(), arr(a.std));
        out.insert("r_std_criterion".into(), arr(a.r_std_criterion));
        out.insert("r_std_mean".into(), arr(a.r_std_mean));
        Ok(out)
    }
    /// The entropic risk `(1/beta) log E_p[exp(beta U)]` of `dist = #{mean, std}` (a Normal):
    /// a **risk functional**, closed form `mu + beta sigma^2 / 2`. `beta > 0` seeks risk,
    /// `beta < 0` avoids it, `beta = 0` is the mean.
    #[rhai_fn(name = "entropic_risk", return_raw)]
    pub fn entropic_risk(dist: Map, beta: FLOAT) -> ApiResult<Dynamic> {
        let normal = normal_arg(&dist, "entropic_risk")?;
        utility::entropic_risk(&normal, beta)
            .map(scalar_or_tensor)
            .map_err(|e| err(format!("{e:#}")))
    }
    /// The entropic risk (a **risk functional**) estimated from return samples stacked along
    /// dimension 0 of `samples`, for distributions without a closed form.
    #[rhai_fn(name = "entropic_risk", return_raw)]
    pub fn entropic_risk_samples(samples: Tensor, beta: FLOAT) -> ApiResult<Dynamic> {
        let s = samples.0.to_kind(tch::Kind::Double);
        utility::entropic_risk_from_samples(&s, beta)
            .map(scalar_or_tensor)
            .map_err(|e| err(format!("{e:#}")))
    }
}

/// Registers `utility(...)`, `criterion`, `entropic_risk` and the `Utility` type.
pub fn register(engine: &mut rhai::Engine) {
    engine.build_type::<UtilityHandle>();
    engine.register_global_module(rhai::exported_module!(utility_module).into());
}
