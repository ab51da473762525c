//! A thin safe wrapper over mujoco-rs's `MjModel`/`MjData`, shaped like
//! dm_control's `mujoco.Physics`: named accessors for the quantities the
//! suite's tasks read, named model edits, dm_control's stepping rule and
//! full-state get/set for parity tests.

use std::path::Path;

use anyhow::{anyhow, bail, Context, Result};
use mujoco_rs::mujoco_c::{mjtDisableBit, mjtIntegrator, mjtWarning};
use mujoco_rs::prelude::*;
use mujoco_rs::wrappers::MjVfs;

/// The MuJoCo object kinds that tasks look up by name.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ObjKind {
    Body,
    Joint,
    Geom,
    Site,
    Sensor,
    Actuator,
    Camera,
    Material,
}

impl ObjKind {
    fn raw(self) -> MjtObjBase {
        match self {
            ObjKind::Body => MjtObjBase::mjOBJ_BODY,
            ObjKind::Joint => MjtObjBase::mjOBJ_JOINT,
            ObjKind::Geom => MjtObjBase::mjOBJ_GEOM,
            ObjKind::Site => MjtObjBase::mjOBJ_SITE,
            ObjKind::Sensor => MjtObjBase::mjOBJ_SENSOR,
            ObjKind::Actuator => MjtObjBase::mjOBJ_ACTUATOR,
            ObjKind::Camera => MjtObjBase::mjOBJ_CAMERA,
            ObjKind::Material => MjtObjBase::mjOBJ_MATERIAL,
        }
    }

    fn label(self) -> &'static str {
        match self {
            ObjKind::Body => "body",
            ObjKind::Joint => "joint",
            ObjKind::Geom => "geom",
            ObjKind::Site => "site",
            ObjKind::Sensor => "sensor",
            ObjKind::Actuator => "actuator",
            ObjKind::Camera => "camera",
            ObjKind::Material => "material",
        }
    }
}

/// The simulation state dm_control's `Physics.get_state` returns (qpos,
/// qvel, act), plus time and the solver warm start, which together make a
/// replay from a recorded state exact.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PhysicsState {
    pub time: f64,
    pub qpos: Vec<f64>,
    pub qvel: Vec<f64>,
    pub act: Vec<f64>,
    pub qacc_warmstart: Vec<f64>,
}

/// A loaded MuJoCo model and its simulation data.
pub struct Physics {
    data: MjData<Box<MjModel>>,
}

/// Model fields that tasks edit by name at reset (dm_control's
/// `physics.named.model.<field>[name]`), and that parity fixtures record.
pub const EDITABLE_MODEL_FIELDS: &[&str] = &[
    "geom_size",
    "geom_pos",
    "geom_quat",
    "geom_rgba",
    "site_size",
    "site_pos",
    "site_rgba",
    "dof_damping",
    "body_pos",
    "body_quat",
    "body_mass",
    "mat_rgba",
    "light_pos",
];

impl Physics {
    /// Loads an MJCF file; `<include file="./common/...">` resolves
    /// relative to the file's folder, as MuJoCo's XML loader does.
    pub fn from_xml_file(path: &Path) -> Result<Self> {
        let model = MjModel::from_xml(path)
            .map_err(|e| anyhow!("{e}"))
            .with_context(|| format!("loading the MuJoCo model {}", path.display()))?;
        Ok(Self::from_model(model))
    }

    /// Loads MJCF text (e.g. a model edited in memory) whose includes and
    /// assets live under `asset_dir`: every file of `asset_dir/common` is
    /// placed in a virtual file system under `./common/`.
    pub fn from_xml_string(xml: &str, asset_dir: &Path) -> Result<Self> {
        let mut vfs = MjVfs::new();
        let common = asset_dir.join("common");
        let entries = std::fs::read_dir(&common)
            .with_context(|| format!("reading the model assets in {}", common.display()))?;
        for entry in entries {
            let path = entry?.path();
            if path.is_file() {
                let name = path
                    .file_name()
                    .and_then(|n| n.to_str())
                    .unwrap_or_default();
                let bytes = std::fs::read(&path)
                    .with_context(|| format!("reading asset {}", path.display()))?;
                vfs.add_from_buffer(format!("common/{name}"), &bytes)
                    .map_err(|e| anyhow!("{e}"))
                    .with_context(|| format!("adding asset {} to the VFS", path.display()))?;
            }
        }
        vfs.add_from_buffer("model.xml", xml.as_bytes())
            .map_err(|e| anyhow!("{e}"))
            .context("adding the model XML to the VFS")?;
        let model = MjModel::from_xml_vfs("model.xml", &vfs)
            .map_err(|e| anyhow!("{e}"))
            .context("compiling an in-memory MuJoCo model")?;
        Ok(Self::from_model(model))
    }

    /// Wraps an already compiled model (e.g. one built from an edited
    /// `MjSpec`, as quadruped does).
    pub fn from_model(model: MjModel) -> Self {
        Physics {
            data: MjData::new(Box::new(model)),
        }
    }

    /// The compiled model.
    pub fn model(&self) -> &MjModel {
        self.data.model()
    }

    /// Mutable model, for value edits that the named setters do not cover.
    ///
    /// # Safety
    /// Change values only: sizes, addresses and index tables must stay as
    /// compiled, since the data's buffers were sized from them.
    pub unsafe fn model_mut(&mut self) -> &mut MjModel {
        // SAFETY: forwarded to the caller (see above).
        unsafe { self.data.model_mut() }
    }

    /// The model for the value edits made in this file (never sizes).
    fn model_values_mut(&mut self) -> &mut MjModel {
        // SAFETY: every caller in this file writes plain values (sizes,
        // positions, colours, flags), never counts or addresses.
        unsafe { self.data.model_mut() }
    }

    /// The simulation data.
    pub fn data(&self) -> &MjData<Box<MjModel>> {
        &self.data
    }

    /// Mutable simulation data.
    pub fn data_mut(&mut self) -> &mut MjData<Box<MjModel>> {
        &mut self.data
    }

    /// The id of a named object, or an error naming what was missing.
    pub fn id(&self, kind: ObjKind, name: &str) -> Result<usize> {
        self.model()
            .name_to_id(kind.raw(), name)
            .ok_or_else(|| anyhow!("the model has no {} named {name:?}", kind.label()))
    }

    /// The name of an object by id (empty when unnamed).
    pub fn name(&self, kind: ObjKind, id: usize) -> String {
        self.model()
            .id_to_name(kind.raw(), id)
            .unwrap_or_default()
            .to_string()
    }

    /// Physics timestep in seconds.
    pub fn timestep(&self) -> f64 {
        self.model().opt().timestep
    }

    /// Simulation time in seconds.
    pub fn time(&self) -> f64 {
        self.data.time()
    }

    // ----- whole arrays -----

    pub fn qpos(&self) -> &[f64] {
        self.data.qpos()
    }
    pub fn qpos_mut(&mut self) -> &mut [f64] {
        self.data.qpos_mut()
    }
    pub fn qvel(&self) -> &[f64] {
        self.data.qvel()
    }
    pub fn qvel_mut(&mut self) -> &mut [f64] {
        self.data.qvel_mut()
    }
    pub fn act(&self) -> &[f64] {
        self.data.act()
    }
    pub fn ctrl(&self) -> &[f64] {
        self.data.ctrl()
    }
    pub fn sensordata(&self) -> &[f64] {
        self.data.sensordata()
    }

    /// Number of actuators (the action dimension).
    pub fn nu(&self) -> usize {
        self.model().ffi().nu as usize
    }

    /// Control bounds per actuator: `ctrlrange` when limited, else
    /// (-inf, inf), as dm_control's `mujoco.action_spec`.
    pub fn action_bounds(&self) -> (Vec<f64>, Vec<f64>) {
        let model = self.model();
        let limited = model.actuator_ctrllimited();
        let range = model.actuator_ctrlrange();
        let mut lo = Vec::with_capacity(self.nu());
        let mut hi = Vec::with_capacity(self.nu());
        for i in 0..self.nu() {
            if limited[i] {
                lo.push(range[i][0]);
                hi.push(range[i][1]);
            } else {
                lo.push(f64::NEG_INFINITY);
                hi.push(f64::INFINITY);
            }
        }
        (lo, hi)
    }

    /// Writes the control vector unchanged (dm_control's `set_control` is
    /// `np.copyto(data.ctrl, action)`; MuJoCo itself clamps limited
    /// actuators to `ctrlrange` inside the step, without touching `ctrl`).
    pub fn set_control(&mut self, control: &[f64]) -> Result<()> {
        let nu = self.nu();
        if control.len() != nu {
            bail!(
                "control has {} values, the model has {nu} actuators",
                control.len()
            );
        }
        self.data.ctrl_mut().copy_from_slice(control);
        Ok(())
    }

    // ----- named kinematics -----

    /// Cartesian position of a body frame (`data.xpos[name]`).
    pub fn body_xpos(&self, body: usize) -> [f64; 3] {
        self.data.xpos()[body]
    }
    /// Orientation of a body frame, row-major 3x3 (`data.xmat[name]`).
    pub fn body_xmat(&self, body: usize) -> [f64; 9] {
        self.data.xmat()[body]
    }
    pub fn geom_xpos(&self, geom: usize) -> [f64; 3] {
        self.data.geom_xpos()[geom]
    }
    pub fn geom_xmat(&self, geom: usize) -> [f64; 9] {
        self.data.geom_xmat()[geom]
    }
    pub fn site_xpos(&self, site: usize) -> [f64; 3] {
        self.data.site_xpos()[site]
    }
    pub fn site_xmat(&self, site: usize) -> [f64; 9] {
        self.data.site_xmat()[site]
    }
    /// Centre of mass of the subtree rooted at a body.
    pub fn subtree_com(&self, body: usize) -> [f64; 3] {
        self.data.subtree_com()[body]
    }
    /// Spatial velocity (rot:lin) of a body's centre of mass.
    pub fn cvel(&self, body: usize) -> [f64; 6] {
        self.data.cvel()[body]
    }

    /// The readings of one sensor (`data.sensordata[name]`).
    pub fn sensor(&self, sensor: usize) -> &[f64] {
        let model = self.model();
        let adr = model.sensor_adr()[sensor] as usize;
        let dim = model.sensor_dim()[sensor] as usize;
        &self.data.sensordata()[adr..adr + dim]
    }

    /// The readings of one sensor by name.
    pub fn sensor_by_name(&self, name: &str) -> Result<&[f64]> {
        let id = self.id(ObjKind::Sensor, name)?;
        Ok(self.sensor(id))
    }

    /// The qpos slice of one joint (7 for free, 4 for ball, else 1).
    pub fn joint_qpos_range(&self, joint: usize) -> std::ops::Range<usize> {
        let model = self.model();
        let start = model.jnt_qposadr()[joint] as usize;
        let len = match model.jnt_type()[joint] {
            MjtJoint::mjJNT_FREE => 7,
            MjtJoint::mjJNT_BALL => 4,
            _ => 1,
        };
        start..start + len
    }

    /// The qvel slice of one joint (6 for free, 3 for ball, else 1).
    pub fn joint_qvel_range(&self, joint: usize) -> std::ops::Range<usize> {
        let model = self.model();
        let start = model.jnt_dofadr()[joint] as usize;
        let len = match model.jnt_type()[joint] {
            MjtJoint::mjJNT_FREE => 6,
            MjtJoint::mjJNT_BALL => 3,
            _ => 1,
        };
        start..start + len
    }

    pub fn joint_qpos(&self, joint: usize) -> &[f64] {
        let r = self.joint_qpos_range(joint);
        &self.qpos()[r]
    }
    pub fn joint_qvel(&self, joint: usize) -> &[f64] {
        let r = self.joint_qvel_range(joint);
        &self.qvel()[r]
    }
    pub fn set_joint_qpos(&mut self, joint: usize, values: &[f64]) {
        let r = self.joint_qpos_range(joint);
        self.qpos_mut()[r].copy_from_slice(values);
    }
    pub fn set_joint_qvel(&mut self, joint: usize, values: &[f64]) {
        let r = self.joint_qvel_range(joint);
        self.qvel_mut()[r].copy_from_slice(values);
    }

    // ----- named model edits -----

    /// Reads one row of an editable model field (see
    /// [`EDITABLE_MODEL_FIELDS`]) for the object `name`.
    pub fn model_field(&self, field: &str, name: &str) -> Result<Vec<f64>> {
        let m = self.model();
        Ok(match field {
            "geom_size" => m.geom_size()[self.id(ObjKind::Geom, name)?].to_vec(),
            "geom_pos" => m.geom_pos()[self.id(ObjKind::Geom, name)?].to_vec(),
            "geom_quat" => m.geom_quat()[self.id(ObjKind::Geom, name)?].to_vec(),
            "geom_rgba" => widen(&m.geom_rgba()[self.id(ObjKind::Geom, name)?]),
            "site_size" => m.site_size()[self.id(ObjKind::Site, name)?].to_vec(),
            "site_pos" => m.site_pos()[self.id(ObjKind::Site, name)?].to_vec(),
            "site_rgba" => widen(&m.site_rgba()[self.id(ObjKind::Site, name)?]),
            "dof_damping" => {
                let dofs = self.joint_qvel_range(self.id(ObjKind::Joint, name)?);
                m.dof_damping()[dofs].to_vec()
            }
            "body_pos" => m.body_pos()[self.id(ObjKind::Body, name)?].to_vec(),
            "body_quat" => m.body_quat()[self.id(ObjKind::Body, name)?].to_vec(),
            "body_mass" => vec![m.body_mass()[self.id(ObjKind::Body, name)?]],
            "mat_rgba" => widen(&m.mat_rgba()[self.id(ObjKind::Material, name)?]),
            "light_pos" => {
                let id = self.light_id(name)?;
                m.light_pos()[id].to_vec()
            }
            other => bail!(
                "model field {other:?} is not editable; editable: {}",
                EDITABLE_MODEL_FIELDS.join(", ")
            ),
        })
    }

    /// Overwrites one row of an editable model field for object `name`.
    pub fn set_model_field(&mut self, field: &str, name: &str, values: &[f64]) -> Result<()> {
        let expected = self.model_field(field, name)?.len();
        if values.len() != expected {
            bail!(
                "model field {field}[{name:?}] has {expected} values, got {}",
                values.len()
            );
        }
        fn put<const N: usize>(row: &mut [f64; N], v: &[f64]) {
            row.copy_from_slice(v);
        }
        fn put32<const N: usize>(row: &mut [f32; N], v: &[f64]) {
            for (r, x) in row.iter_mut().zip(v) {
                *r = *x as f32;
            }
        }
        let geom = || self.id(ObjKind::Geom, name);
        let site = || self.id(ObjKind::Site, name);
        let body = || self.id(ObjKind::Body, name);
        match field {
            "geom_size" => {
                let id = geom()?;
                put(&mut self.model_values_mut().geom_size_mut()[id], values)
            }
            "geom_pos" => {
                let id = geom()?;
                put(&mut self.model_values_mut().geom_pos_mut()[id], values)
            }
            "geom_quat" => {
                let id = geom()?;
                put(&mut self.model_values_mut().geom_quat_mut()[id], values)
            }
            "geom_rgba" => {
                let id = geom()?;
                put32(&mut self.model_values_mut().geom_rgba_mut()[id], values)
            }
            "site_size" => {
                let id = site()?;
                put(&mut self.model_values_mut().site_size_mut()[id], values)
            }
            "site_pos" => {
                let id = site()?;
                put(&mut self.model_values_mut().site_pos_mut()[id], values)
            }
            "site_rgba" => {
                let id = site()?;
                put32(&mut self.model_values_mut().site_rgba_mut()[id], values)
            }
            "dof_damping" => {
                let dofs = self.joint_qvel_range(self.id(ObjKind::Joint, name)?);
                self.model_values_mut().dof_damping_mut()[dofs].copy_from_slice(values)
            }
            "body_pos" => {
                let id = body()?;
                put(&mut self.model_values_mut().body_pos_mut()[id], values)
            }
            "body_quat" => {
                let id = body()?;
                put(&mut self.model_values_mut().body_quat_mut()[id], values)
            }
            "body_mass" => {
                let id = body()?;
                self.model_values_mut().body_mass_mut()[id] = values[0]
            }
            "mat_rgba" => {
                let id = self.id(ObjKind::Material, name)?;
                put32(&mut self.model_values_mut().mat_rgba_mut()[id], values)
            }
            "light_pos" => {
                let id = self.light_id(name)?;
                put(&mut self.model_values_mut().light_pos_mut()[id], values)
            }
            _ => unreachable!("model_field above rejected unknown fields"),
        }
        Ok(())
    }

    fn light_id(&self, name: &str) -> Result<usize> {
        self.model()
            .name_to_id(MjtObjBase::mjOBJ_LIGHT, name)
            .ok_or_else(|| anyhow!("the model has no light named {name:?}"))
    }

    // ----- simulation -----

    /// Runs `mj_forward` with actuation disabled, as dm_control's
    /// `Physics.after_reset` does (no meaningful controls yet).
    pub fn after_reset(&mut self) -> Result<()> {
        let bit = mjtDisableBit::mjDSBL_ACTUATION as i32;
        let old = self.model().opt().disableflags;
        self.model_values_mut().opt_mut().disableflags = old | bit;
        let result = self.checked(|data| data.forward());
        self.model_values_mut().opt_mut().disableflags = old;
        result
    }

    /// `mj_resetData` followed by [`Physics::after_reset`] (dm_control's
    /// `Physics.reset`).
    pub fn reset(&mut self) -> Result<()> {
        self.data.reset();
        self.after_reset()
    }

    /// `mj_forward` with the current controls.
    pub fn forward(&mut self) -> Result<()> {
        self.checked(|data| data.forward())
    }

    /// Advances `n_sub_steps` physics steps the way dm_control's legacy
    /// step does: finish the pending step with `mj_step2`, take the rest
    /// with `mj_step`, then `mj_step1` so position- and velocity-dependent
    /// quantities (observations) are up to date. RK4 uses plain `mj_step`.
    pub fn step(&mut self, n_sub_steps: usize) -> Result<()> {
        let rk4 = self.model().opt().integrator == mjtIntegrator::mjINT_RK4 as i32;
        self.checked(|data| {
            if rk4 {
                for _ in 0..n_sub_steps {
                    data.step();
                }
            } else {
                data.step2();
                for _ in 1..n_sub_steps {
                    data.step();
                }
            }
            data.step1();
        })
    }

    /// Runs `f` on the data and fails, like dm_control's
    /// `check_invalid_state`, when MuJoCo raised a new warning (e.g. an
    /// unstable simulation).
    fn checked(&mut self, f: impl FnOnce(&mut MjData<Box<MjModel>>)) -> Result<()> {
        // A fixed array: this runs every control step, so no allocation.
        let mut before = [0i32; WARNING_NAMES.len()];
        for (b, w) in before.iter_mut().zip(self.data.warning()) {
            *b = w.number;
        }
        f(&mut self.data);
        for (i, (w, b)) in self.data.warning().iter().zip(&before).enumerate() {
            if w.number > *b {
                bail!(
                    "physics became invalid: MuJoCo warning {} ({}) at time {:.4}",
                    i,
                    WARNING_NAMES[i],
                    self.data.time()
                );
            }
        }
        Ok(())
    }

    /// Copies out the full simulation state.
    pub fn state(&self) -> PhysicsState {
        PhysicsState {
            time: self.data.time(),
            qpos: self.qpos().to_vec(),
            qvel: self.qvel().to_vec(),
            act: self.act().to_vec(),
            qacc_warmstart: self.data.qacc_warmstart().to_vec(),
        }
    }

    /// Overwrites the simulation state (sizes checked); call
    /// [`Physics::after_reset`] afterwards to recompute derived quantities.
    pub fn set_state(&mut self, state: &PhysicsState) -> Result<()> {
        let sizes = [
            ("qpos", state.qpos.len(), self.qpos().len()),
            ("qvel", state.qvel.len(), self.qvel().len()),
            ("act", state.act.len(), self.act().len()),
            (
                "qacc_warmstart",
                state.qacc_warmstart.len(),
                self.qvel().len(),
            ),
        ];
        for (what, got, want) in sizes {
            if got != want {
                bail!("state {what} has {got} values, the model expects {want}");
            }
        }
        self.data.set_time(state.time);
        self.data.qpos_mut().copy_from_slice(&state.qpos);
        self.data.qvel_mut().copy_from_slice(&state.qvel);
        self.data.act_mut().copy_from_slice(&state.act);
        self.data
            .qacc_warmstart_mut()
            .copy_from_slice(&state.qacc_warmstart);
        Ok(())
    }
}

fn widen<const N: usize>(row: &[f32; N]) -> Vec<f64> {
    row.iter().map(|&x| x as f64).collect()
}

/// MuJoCo 3.17's `mjtWarning` names, in order, for error messages.
const WARNING_NAMES: [&str; mjtWarning::mjNWARNING as usize] = [
    "inertia",
    "contactfull",
    "cnstrfull",
    "badqpos",
    "badqvel",
    "badqacc",
    "badctrl",
];

#[cfg(test)]
mod tests {
    use super::*;

    fn walker() -> Physics {
        let dir = super::super::suite_dir().unwrap();
        Physics::from_xml_file(&dir.join("walker.xml")).unwrap()
    }

    #[test]
    fn every_warning_kind_is_checked_and_named() {
        // `checked` compares one counter per name in WARNING_NAMES.
        assert_eq!(walker().data().warning().len(), WARNING_NAMES.len());
        assert_eq!(
            WARNING_NAMES[mjtWarning::mjWARN_BADQACC as usize],
            "badqacc"
        );
        assert_eq!(
            WARNING_NAMES[mjtWarning::mjWARN_BADCTRL as usize],
            "badctrl"
        );
    }

    #[test]
    fn an_unstable_simulation_is_an_error_naming_its_warning() {
        let mut p = walker();
        p.reset().unwrap();
        let mut state = p.state();
        state.qpos[0] = f64::NAN;
        p.set_state(&state).unwrap();
        // mj_step1 at the end of the step finds the bad position (index 3;
        // the names once carried a stale "vgeomfull" there).
        let err = p.step(1).unwrap_err().to_string();
        assert!(err.contains("warning 3 (badqpos)"), "{err}");
    }

    #[test]
    fn named_lookups_and_errors() {
        let p = walker();
        assert!(p.id(ObjKind::Body, "torso").is_ok());
        let err = p.id(ObjKind::Body, "nope").unwrap_err().to_string();
        assert!(err.contains("body") && err.contains("nope"), "{err}");
        assert_eq!(p.nu(), 6);
    }

    #[test]
    fn state_round_trip_reproduces_steps() {
        let mut a = walker();
        a.reset().unwrap();
        a.set_control(&[0.3, -0.2, 0.5, 0.1, -0.4, 0.9]).unwrap();
        a.step(4).unwrap();
        let saved = a.state();
        let mut b = walker();
        b.set_state(&saved).unwrap();
        b.after_reset().unwrap();
        for p in [&mut a, &mut b] {
            p.set_control(&[0.1; 6]).unwrap();
            p.step(10).unwrap();
        }
        assert_eq!(a.state(), b.state());
        assert!(a.set_control(&[0.0; 5]).is_err());
    }

    #[test]
    fn model_edit_round_trip() {
        let mut p = walker();
        p.set_model_field("geom_size", "torso", &[0.1, 0.2, 0.0])
            .unwrap();
        assert_eq!(
            p.model_field("geom_size", "torso").unwrap(),
            vec![0.1, 0.2, 0.0]
        );
        assert!(p.set_model_field("geom_size", "torso", &[1.0]).is_err());
        assert!(p.model_field("nonsense", "torso").is_err());
    }

    #[test]
    fn in_memory_xml_resolves_common_assets() {
        let dir = super::super::suite_dir().unwrap();
        let xml = std::fs::read_to_string(dir.join("cheetah.xml")).unwrap();
        let p = Physics::from_xml_string(&xml, &dir).unwrap();
        assert_eq!(p.nu(), 6);
    }
}
