//! The handle types scripts hold, one per native object, shared by the API
//! files that take them as arguments (an agent's step takes a world model,
//! the bandit's learner a utility, a checkpoint a replay buffer). Copies of a
//! handle are the same object.

use std::cell::RefCell;
use std::rc::Rc;

use rhai::{CustomType, Dynamic, FnPtr, Map, NativeCallContext, TypeBuilder};

use super::args::{bare_message, err, settings_from_map, ApiResult};
use super::tensor::Tensor;
use crate::behavior::utility::{LogUtility, Utility};
use crate::behavior::Latent;
use crate::replay::ReplayBuffer;
use crate::world_model::WorldModel;

// ---- the world model and its latent states ------------------------------------

/// Dreamer's RSSM world model (eq. 16) with its encoder, decoder, Normal reward head and Adam,
/// made by `world_model(cfg)`.
#[derive(Clone, CustomType)]
#[rhai_type(name = "WorldModel")]
pub struct WorldModelHandle {
    /// The model.
    #[rhai_type(skip)]
    pub model: Rc<RefCell<WorldModel>>,
    /// The posterior states of the latest `train_step`.
    #[rhai_type(skip)]
    pub last_posterior: Rc<RefCell<Option<Latent>>>,
}

/// Latent states x = (h, s) of the world model: the deterministic belief h and the
/// stochastic state s, one row per state. Start states of behavior learning, or the
/// filtered state of acting environments.
#[derive(Clone, CustomType)]
#[rhai_type(name = "Latent")]
pub struct LatentHandle(#[rhai_type(skip)] pub Latent);

impl WorldModelHandle {
    /// Borrows the model, or a script error when it is in use (a script
    /// function called from inside one of its own steps).
    pub fn borrow(&self) -> ApiResult<std::cell::Ref<'_, WorldModel>> {
        self.model
            .try_borrow()
            .map_err(|_| err("the world model is busy (used from inside one of its own steps)"))
    }

    /// Borrows the model mutably (see [`WorldModelHandle::borrow`]).
    pub fn borrow_mut(&self) -> ApiResult<std::cell::RefMut<'_, WorldModel>> {
        self.model
            .try_borrow_mut()
            .map_err(|_| err("the world model is busy (used from inside one of its own steps)"))
    }
}

// ---- likelihood models ---------------------------------------------------------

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

// Written out: rhai's `#[derive(CustomType)]` does not take enums yet.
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
                    .map_err(|e| anyhow::anyhow!("utility {name}: {}", bare_message(&e)))?;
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

/// The options of the built-in utilities `logistic` and `softplus`:
/// `u(U) = f(k (U - c))`.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
struct ShapeOptions {
    /// Slope k (1).
    k: f64,
    /// Centre c (0).
    c: f64,
}

impl Default for ShapeOptions {
    fn default() -> Self {
        ShapeOptions { k: 1.0, c: 0.0 }
    }
}

/// The options of the built-in `exp`: `exp(U / temperature)` when given.
#[derive(Debug, Clone, Default, serde::Serialize, serde::Deserialize)]
struct ExpOptions {
    /// A temperature; `()`: the paper's `exp(U)`.
    temperature: Option<f64>,
}

/// Parses a built-in by name and options (the script's `utility(name, opts)`).
pub fn builtin(name: &str, opts: &Map) -> ApiResult<Utility> {
    let what = format!("utility(\"{name}\")");
    let shape = || settings_from_map(opts, &what, &ShapeOptions::default(), &[]);
    let u = match name {
        "exp" => match settings_from_map(opts, &what, &ExpOptions::default(), &[])?.temperature {
            Some(temperature) => Utility::ExpTemperature { temperature },
            None => Utility::Exp,
        },
        "logistic" => {
            let ShapeOptions { k, c } = shape()?;
            Utility::Logistic { k, c }
        }
        "softplus" => {
            let ShapeOptions { k, c } = shape()?;
            Utility::Softplus { k, c }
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

// ---- replay ----------------------------------------------------------------------

/// A replay batch, `B` windows of `L` steps, batch-major: the replay's own
/// [`crate::replay::Batch`], which `rb.sample` returns and `wm.train_step`,
/// `wm.evaluate`, `wm.observe` and `wm.open_loop` take as it is (no copy).
/// Its tensors read as `batch.obs`, `.action`, `.reward`, `.discount`,
/// `.first` and `.proprio`; `batch(#{..})` builds one from tensors.
#[derive(Clone, CustomType)]
#[rhai_type(name = "Batch")]
pub struct BatchHandle(#[rhai_type(skip)] pub crate::replay::Batch);

/// A FIFO replay buffer of whole episodes (pixels stored once as uint8), made by `replay(opts)`.
#[derive(Clone, CustomType)]
#[rhai_type(name = "Replay")]
pub struct Replay(#[rhai_type(skip)] pub Rc<RefCell<ReplayBuffer>>);

impl Replay {
    /// Wraps a native buffer.
    pub fn new(rb: ReplayBuffer) -> Self {
        Replay(Rc::new(RefCell::new(rb)))
    }
}
