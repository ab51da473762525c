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

use super::args::{check_keys, err, ApiResult};
use super::tensor::{from_dynamic, Tensor};
use crate::behavior::distributions::Normal;
use crate::behavior::utility::{self, LogUtility, Utility};
use rhai::plugin::*;
use rhai::{CustomType, Dynamic, FnPtr, Map, NativeCallContext, TypeBuilder};

/// A likelihood model `p(O=1|U) ∝ u(U)` as scripts hold it: a built-in
/// transform or a script function giving `log u(U)`.
#[derive(Clone)]
pub enum UtilityHandle {
    /// One of [`Utility`].
    Builtin(Utility),
    /// A script function of a Tensor of returns, giving `log u` elementwise.
    Script {
        /// The function (a closure keeps its captured values).
        f: FnPtr,
        /// What `name` reports.
        name: String,
    },
}

impl CustomType for UtilityHandle {
    fn build(mut builder: TypeBuilder<Self>) {
        builder.with_name("Utility").with_comments(&[
            "/// A likelihood model p(O=1|U) ∝ u(U) used in J_U = E[log u(U_hat)] (eq. 9): a built-in",
            "/// transform or a script function returning log u(U) for a Tensor of returns.",
        ]);
    }
}

impl UtilityHandle {
    /// The transform's name (`exp`, `logistic(k=1, c=0)`, `script:<fn>`).
    pub fn name(&self) -> String {
        match self {
            UtilityHandle::Builtin(u) => u.name(),
            UtilityHandle::Script { name, .. } => name.clone(),
        }
    }

    /// A [`LogUtility`] that evaluates this transform; a script function is
    /// called through `ctx`.
    pub fn bind<'c>(&'c self, ctx: &'c NativeCallContext<'c>) -> BoundUtility<'c> {
        BoundUtility { handle: self, ctx }
    }
}

/// A [`UtilityHandle`] with the call context a script function needs.
pub struct BoundUtility<'c> {
    handle: &'c UtilityHandle,
    ctx: &'c NativeCallContext<'c>,
}

impl LogUtility for BoundUtility<'_> {
    fn log_utility(&self, returns: &tch::Tensor) -> anyhow::Result<tch::Tensor> {
        match self.handle {
            UtilityHandle::Builtin(u) => Ok(u.log_u(returns)),
            UtilityHandle::Script { f, name } => {
                let out: Dynamic = f
                    .call_within_context(self.ctx, (Tensor(returns.shallow_clone()),))
                    .map_err(|e| {
                        anyhow::anyhow!("utility {name}: {}", super::testing::bare_message(&e))
                    })?;
                let type_name = out.type_name().to_string();
                let t = out.try_cast::<Tensor>().ok_or_else(|| {
                    anyhow::anyhow!("utility {name} must return a Tensor (log u of its argument), got {type_name}")
                })?;
                if t.0.size() != returns.size() {
                    anyhow::bail!(
                        "utility {name} returned shape {:?} for returns of shape {:?}; it must act elementwise",
                        t.0.size(),
                        returns.size()
                    );
                }
                Ok(t.0.to_kind(returns.kind()))
            }
        }
    }

    fn name(&self) -> String {
        self.handle.name()
    }
}

fn number(map: &Map, key: &str, default: Option<f64>, what: &str) -> ApiResult<f64> {
    match map.get(key) {
        None => default.ok_or_else(|| err(format!("{what}: the option `{key}` is required"))),
        Some(v) => v
            .as_float()
            .or_else(|_| v.as_int().map(|i| i as f64))
            .map_err(|t| err(format!("{what}: `{key}` must be a number, got {t}"))),
    }
}

/// Parses a built-in by name and options (the script's `utility(name, opts)`).
pub fn builtin(name: &str, opts: &Map) -> ApiResult<Utility> {
    let what = format!("utility(\"{name}\")");
    let u = match name {
        "exp" if opts.contains_key("temperature") => {
            check_keys(opts, &what, &["temperature"])?;
            Utility::ExpTemperature { temperature: number(opts, "temperature", None, &what)? }
        }
        "exp" => {
            check_keys(opts, &what, &[])?;
            Utility::Exp
        }
        "logistic" => {
            check_keys(opts, &what, &["k", "c"])?;
            Utility::Logistic { k: number(opts, "k", Some(1.0), &what)?, c: number(opts, "c", Some(0.0), &what)? }
        }
        "softplus" => {
            check_keys(opts, &what, &["k", "c"])?;
            Utility::Softplus { k: number(opts, "k", Some(1.0), &what)?, c: number(opts, "c", Some(0.0), &what)? }
        }
        other => {
            return Err(err(format!(
                "unknown utility `{other}` (built-ins: exp, logistic, softplus; or pass a function |u| ... returning log u)"
            )))
        }
    };
    u.validate().map_err(|e| err(format!("{e:#}")))?;
    Ok(u)
}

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
