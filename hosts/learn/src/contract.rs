//! The model contract (`hosts/learn/MODELS.md`): the input and output names, dtypes and shapes of
//! the actor (a DDIM noise predictor over action chunks) and the critic (Q of the first h actions
//! of a chunk), and the ONNX `metadata_props` that carry the sizes and the noise scheduler.
//!
//! A model is checked through its [`Signature`] (read from an ONNX file by
//! [`crate::onnx::signature_from_bytes`] or from a loaded ONNX Runtime session); anything that
//! does not match gives a [`ContractError`] naming the field, e.g. `metadata mulligan.act_dim`
//! or `input noisy_action`.

use std::collections::BTreeMap;
use std::fmt;

use crate::ddim::{BetaSchedule, DdimConfig};

/// Version of the contract written to and required in `mulligan.contract`.
pub const CONTRACT_VERSION: &str = "1";

/// Metadata keys of the contract.
pub mod keys {
    /// Contract version ([`super::CONTRACT_VERSION`]).
    pub const CONTRACT: &str = "mulligan.contract";
    /// `actor` or `critic`.
    pub const ROLE: &str = "mulligan.role";
    /// Observation size.
    pub const OBS_DIM: &str = "mulligan.obs_dim";
    /// Action size (per step).
    pub const ACT_DIM: &str = "mulligan.act_dim";
    /// Chunk length H predicted by the actor.
    pub const HORIZON: &str = "mulligan.horizon";
    /// Executed prefix h ≤ H, scored by the critic.
    pub const EXEC_HORIZON: &str = "mulligan.exec_horizon";
    /// `ddim` (the only scheduler).
    pub const SCHEDULER: &str = "mulligan.scheduler";
    /// `epsilon` (the only prediction type).
    pub const PREDICTION_TYPE: &str = "mulligan.prediction_type";
    /// Number of training timesteps T.
    pub const NUM_TRAIN_TIMESTEPS: &str = "mulligan.num_train_timesteps";
    /// `linear`, `scaled_linear` or `squaredcos_cap_v2`.
    pub const BETA_SCHEDULE: &str = "mulligan.beta_schedule";
    /// First β (linear schedules).
    pub const BETA_START: &str = "mulligan.beta_start";
    /// Last β (linear schedules).
    pub const BETA_END: &str = "mulligan.beta_end";
    /// `true` to clip the predicted clean sample.
    pub const CLIP_SAMPLE: &str = "mulligan.clip_sample";
    /// Clip range (the clean sample is clipped to `[-r, r]`).
    pub const CLIP_SAMPLE_RANGE: &str = "mulligan.clip_sample_range";
    /// `true`: ᾱ before the first step is 1; `false`: ᾱ_0.
    pub const SET_ALPHA_TO_ONE: &str = "mulligan.set_alpha_to_one";
    /// Offset added to the inference timesteps.
    pub const STEPS_OFFSET: &str = "mulligan.steps_offset";
    /// JSON array of `act_dim` numbers: the action that the normalized value −1 maps to.
    pub const ACTION_LOW: &str = "mulligan.action_low";
    /// JSON array of `act_dim` numbers: the action that the normalized value +1 maps to.
    pub const ACTION_HIGH: &str = "mulligan.action_high";
}

/// Tensor names of the contract.
pub mod names {
    /// Observation batch `[B, obs_dim]` f32 (actor and critic input).
    pub const OBS: &str = "obs";
    /// Noisy normalized chunk batch `[B, H, act_dim]` f32 (actor input).
    pub const NOISY_ACTION: &str = "noisy_action";
    /// Diffusion timestep `[B]` i64 (actor input).
    pub const TIMESTEP: &str = "timestep";
    /// Predicted noise `[B, H, act_dim]` f32 (actor output).
    pub const NOISE: &str = "noise";
    /// First h actions of each chunk, in action units, `[B, h, act_dim]` f32 (critic input).
    pub const ACTION: &str = "action";
    /// Q value `[B]` f32 (critic output).
    pub const Q: &str = "q";
}

/// A model does not match the contract: `field` names what (a metadata key, an input or output,
/// or a size shared by the actor and the critic).
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("model contract: `{field}`: {problem}")]
pub struct ContractError {
    /// The mismatching field, e.g. `metadata mulligan.act_dim` or `input noisy_action`.
    pub field: String,
    /// What is wrong, with the expected and the found value.
    pub problem: String,
}

impl ContractError {
    pub(crate) fn new(field: impl Into<String>, problem: impl Into<String>) -> Self {
        Self { field: field.into(), problem: problem.into() }
    }
}

/// Element type of a tensor, as far as the contract cares.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum ElemType {
    /// 32-bit float.
    F32,
    /// 64-bit signed integer.
    I64,
    /// Anything else (named as the runtime or the file names it).
    Other(String),
}

impl fmt::Display for ElemType {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::F32 => f.write_str("float32"),
            Self::I64 => f.write_str("int64"),
            Self::Other(s) => f.write_str(s),
        }
    }
}

/// One input or output of a model: name, element type and dimensions (`None` = dynamic).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TensorSig {
    /// Tensor name.
    pub name: String,
    /// Element type.
    pub elem: ElemType,
    /// Dimensions; `None` for a dynamic (symbolic or unknown) one. `None` for the whole shape if
    /// the model does not declare one.
    pub dims: Option<Vec<Option<i64>>>,
}

/// What a model declares: inputs, outputs and `metadata_props`.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Signature {
    /// Graph inputs (initializers excluded).
    pub inputs: Vec<TensorSig>,
    /// Graph outputs.
    pub outputs: Vec<TensorSig>,
    /// `metadata_props`.
    pub metadata: BTreeMap<String, String>,
}

/// The sizes shared by the actor and the critic.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Dims {
    /// Observation size.
    pub obs_dim: usize,
    /// Action size per step.
    pub act_dim: usize,
    /// Chunk length H.
    pub horizon: usize,
    /// Executed (and scored) prefix h, 1 ≤ h ≤ H.
    pub exec_horizon: usize,
}

/// The contract of an actor as read from its metadata.
#[derive(Clone, Debug, PartialEq)]
pub struct ActorSpec {
    /// Sizes.
    pub dims: Dims,
    /// The DDIM noise scheduler.
    pub scheduler: DdimConfig,
    /// Action for normalized −1, per action dimension.
    pub action_low: Vec<f32>,
    /// Action for normalized +1, per action dimension.
    pub action_high: Vec<f32>,
}

/// The contract of a critic as read from its metadata.
#[derive(Clone, Debug, PartialEq)]
pub struct CriticSpec {
    /// Sizes (the critic scores `exec_horizon` actions).
    pub dims: Dims,
}

/// The role of a model.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Role {
    /// The diffusion denoiser.
    Actor,
    /// Q(s, first h actions).
    Critic,
}

impl Role {
    /// `actor` or `critic`.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Actor => "actor",
            Self::Critic => "critic",
        }
    }
}

fn meta<'a>(sig: &'a Signature, key: &str) -> Result<&'a str, ContractError> {
    sig.metadata.get(key).map(String::as_str).ok_or_else(|| ContractError::new(format!("metadata {key}"), "missing"))
}

fn meta_parse<T: std::str::FromStr>(sig: &Signature, key: &str, what: &str) -> Result<T, ContractError> {
    let v = meta(sig, key)?;
    v.trim().parse().map_err(|_| ContractError::new(format!("metadata {key}"), format!("expected {what}, got {v:?}")))
}

fn meta_size(sig: &Signature, key: &str) -> Result<usize, ContractError> {
    let v: usize = meta_parse(sig, key, "a positive integer")?;
    if v == 0 || v > 1 << 20 {
        return Err(ContractError::new(format!("metadata {key}"), format!("must be in 1..=1048576, got {v}")));
    }
    Ok(v)
}

fn meta_bool(sig: &Signature, key: &str) -> Result<bool, ContractError> {
    match meta(sig, key)?.trim() {
        "true" | "True" | "1" => Ok(true),
        "false" | "False" | "0" => Ok(false),
        other => Err(ContractError::new(format!("metadata {key}"), format!("expected true or false, got {other:?}"))),
    }
}

fn meta_f64(sig: &Signature, key: &str) -> Result<f64, ContractError> {
    let v: f64 = meta_parse(sig, key, "a number")?;
    if !v.is_finite() {
        return Err(ContractError::new(format!("metadata {key}"), format!("must be finite, got {v}")));
    }
    Ok(v)
}

fn meta_floats(sig: &Signature, key: &str, len: usize) -> Result<Vec<f32>, ContractError> {
    let v = meta(sig, key)?;
    let field = || format!("metadata {key}");
    let xs: Vec<f64> = serde_json::from_str(v)
        .map_err(|e| ContractError::new(field(), format!("expected a JSON array of numbers: {e}")))?;
    if xs.len() != len {
        return Err(ContractError::new(field(), format!("has {} values, act_dim is {len}", xs.len())));
    }
    if let Some(i) = xs.iter().position(|x| !x.is_finite() || x.abs() > f64::from(f32::MAX)) {
        return Err(ContractError::new(field(), format!("value {i} is not a finite f32: {}", xs[i])));
    }
    Ok(xs.into_iter().map(|x| x as f32).collect())
}

fn dims(sig: &Signature) -> Result<Dims, ContractError> {
    let d = Dims {
        obs_dim: meta_size(sig, keys::OBS_DIM)?,
        act_dim: meta_size(sig, keys::ACT_DIM)?,
        horizon: meta_size(sig, keys::HORIZON)?,
        exec_horizon: meta_size(sig, keys::EXEC_HORIZON)?,
    };
    if d.exec_horizon > d.horizon {
        return Err(ContractError::new(
            format!("metadata {}", keys::EXEC_HORIZON),
            format!("h = {} exceeds the horizon H = {}", d.exec_horizon, d.horizon),
        ));
    }
    Ok(d)
}

fn header(sig: &Signature, role: Role) -> Result<(), ContractError> {
    let v = meta(sig, keys::CONTRACT)?;
    if v != CONTRACT_VERSION {
        return Err(ContractError::new(
            format!("metadata {}", keys::CONTRACT),
            format!("expected {CONTRACT_VERSION:?}, got {v:?}"),
        ));
    }
    let r = meta(sig, keys::ROLE)?;
    if r != role.as_str() {
        return Err(ContractError::new(
            format!("metadata {}", keys::ROLE),
            format!("expected {:?}, got {r:?}", role.as_str()),
        ));
    }
    Ok(())
}

/// Checks one declared tensor: present, of the element type, and with the static sizes
/// `want` (`None` = the batch dimension, which must be dynamic or 1+).
fn tensor(
    list: &[TensorSig],
    kind: &str,
    name: &str,
    elem: ElemType,
    want: &[Option<usize>],
) -> Result<(), ContractError> {
    let field = format!("{kind} {name}");
    let Some(t) = list.iter().find(|t| t.name == name) else {
        let have: Vec<&str> = list.iter().map(|t| t.name.as_str()).collect();
        return Err(ContractError::new(field, format!("missing (the model has {have:?})")));
    };
    if t.elem != elem {
        return Err(ContractError::new(field, format!("dtype is {}, expected {elem}", t.elem)));
    }
    let show = |w: &[Option<usize>]| {
        let parts: Vec<String> = w.iter().map(|d| d.map_or_else(|| "B".to_string(), |d| d.to_string())).collect();
        format!("[{}]", parts.join(", "))
    };
    if let Some(dims) = &t.dims {
        let found: Vec<String> = dims.iter().map(|d| d.map_or_else(|| "?".to_string(), |d| d.to_string())).collect();
        let mismatch =
            || ContractError::new(field.clone(), format!("shape is [{}], expected {}", found.join(", "), show(want)));
        if dims.len() != want.len() {
            return Err(mismatch());
        }
        for (d, w) in dims.iter().zip(want) {
            match (d, w) {
                (Some(d), Some(w)) if usize::try_from(*d).ok() != Some(*w) => return Err(mismatch()),
                // A batch dimension fixed in the graph would forbid batching N samples.
                (Some(_), None) => {
                    return Err(ContractError::new(
                        field,
                        format!("batch dimension is fixed ([{}]); it must be dynamic", found.join(", ")),
                    ));
                }
                _ => {}
            }
        }
    }
    Ok(())
}

fn no_extra_inputs(sig: &Signature, allowed: &[&str]) -> Result<(), ContractError> {
    match sig.inputs.iter().find(|t| !allowed.contains(&t.name.as_str())) {
        Some(t) => Err(ContractError::new(
            format!("input {}", t.name),
            format!("not part of the contract (inputs are {allowed:?})"),
        )),
        None => Ok(()),
    }
}

/// Checks an actor's signature against the contract and returns its spec.
pub fn check_actor(sig: &Signature) -> Result<ActorSpec, ContractError> {
    header(sig, Role::Actor)?;
    let d = dims(sig)?;
    let sched = meta(sig, keys::SCHEDULER)?;
    if sched != "ddim" {
        return Err(ContractError::new(
            format!("metadata {}", keys::SCHEDULER),
            format!("expected \"ddim\", got {sched:?}"),
        ));
    }
    let pred = meta(sig, keys::PREDICTION_TYPE)?;
    if pred != "epsilon" {
        return Err(ContractError::new(
            format!("metadata {}", keys::PREDICTION_TYPE),
            format!("expected \"epsilon\", got {pred:?}"),
        ));
    }
    let schedule_name = meta(sig, keys::BETA_SCHEDULE)?;
    let beta_schedule = BetaSchedule::parse(schedule_name).ok_or_else(|| {
        ContractError::new(
            format!("metadata {}", keys::BETA_SCHEDULE),
            format!("expected linear, scaled_linear or squaredcos_cap_v2, got {schedule_name:?}"),
        )
    })?;
    let scheduler = DdimConfig {
        num_train_timesteps: meta_size(sig, keys::NUM_TRAIN_TIMESTEPS)?,
        beta_schedule,
        beta_start: meta_f64(sig, keys::BETA_START)?,
        beta_end: meta_f64(sig, keys::BETA_END)?,
        clip_sample: meta_bool(sig, keys::CLIP_SAMPLE)?,
        clip_sample_range: meta_f64(sig, keys::CLIP_SAMPLE_RANGE)?,
        set_alpha_to_one: meta_bool(sig, keys::SET_ALPHA_TO_ONE)?,
        steps_offset: meta_parse(sig, keys::STEPS_OFFSET, "a non-negative integer")?,
    };
    scheduler.validate().map_err(|e| ContractError::new(format!("metadata mulligan.{}", e.field), e.problem))?;
    let action_low = meta_floats(sig, keys::ACTION_LOW, d.act_dim)?;
    let action_high = meta_floats(sig, keys::ACTION_HIGH, d.act_dim)?;
    if let Some(i) = action_low.iter().zip(&action_high).position(|(l, h)| l >= h) {
        return Err(ContractError::new(
            format!("metadata {}", keys::ACTION_HIGH),
            format!("value {i} ({}) is not above action_low ({})", action_high[i], action_low[i]),
        ));
    }
    no_extra_inputs(sig, &[names::OBS, names::NOISY_ACTION, names::TIMESTEP])?;
    tensor(&sig.inputs, "input", names::OBS, ElemType::F32, &[None, Some(d.obs_dim)])?;
    tensor(&sig.inputs, "input", names::NOISY_ACTION, ElemType::F32, &[None, Some(d.horizon), Some(d.act_dim)])?;
    tensor(&sig.inputs, "input", names::TIMESTEP, ElemType::I64, &[None])?;
    tensor(&sig.outputs, "output", names::NOISE, ElemType::F32, &[None, Some(d.horizon), Some(d.act_dim)])?;
    Ok(ActorSpec { dims: d, scheduler, action_low, action_high })
}

/// Checks a critic's signature against the contract and returns its spec.
pub fn check_critic(sig: &Signature) -> Result<CriticSpec, ContractError> {
    header(sig, Role::Critic)?;
    let d = dims(sig)?;
    no_extra_inputs(sig, &[names::OBS, names::ACTION])?;
    tensor(&sig.inputs, "input", names::OBS, ElemType::F32, &[None, Some(d.obs_dim)])?;
    tensor(&sig.inputs, "input", names::ACTION, ElemType::F32, &[None, Some(d.exec_horizon), Some(d.act_dim)])?;
    tensor(&sig.outputs, "output", names::Q, ElemType::F32, &[None])?;
    Ok(CriticSpec { dims: d })
}

/// Checks that an actor and a critic fit together: the same observation and action sizes and
/// the same executed prefix h.
pub fn check_pair(actor: &ActorSpec, critic: &CriticSpec) -> Result<(), ContractError> {
    let (a, c) = (actor.dims, critic.dims);
    for (key, x, y) in [
        (keys::OBS_DIM, a.obs_dim, c.obs_dim),
        (keys::ACT_DIM, a.act_dim, c.act_dim),
        (keys::EXEC_HORIZON, a.exec_horizon, c.exec_horizon),
    ] {
        if x != y {
            return Err(ContractError::new(format!("metadata {key}"), format!("actor has {x}, critic has {y}")));
        }
    }
    Ok(())
}

/// The metadata of an actor with `spec` (what [`check_actor`] reads back).
pub fn actor_metadata(spec: &ActorSpec) -> BTreeMap<String, String> {
    let s = &spec.scheduler;
    let mut m = dims_metadata(Role::Actor, &spec.dims);
    let floats =
        |xs: &[f32]| serde_json::to_string(&xs.iter().map(|&x| f64::from(x)).collect::<Vec<_>>()).unwrap_or_default();
    for (k, v) in [
        (keys::SCHEDULER, "ddim".to_string()),
        (keys::PREDICTION_TYPE, "epsilon".to_string()),
        (keys::NUM_TRAIN_TIMESTEPS, s.num_train_timesteps.to_string()),
        (keys::BETA_SCHEDULE, s.beta_schedule.as_str().to_string()),
        (keys::BETA_START, format!("{:?}", s.beta_start)),
        (keys::BETA_END, format!("{:?}", s.beta_end)),
        (keys::CLIP_SAMPLE, s.clip_sample.to_string()),
        (keys::CLIP_SAMPLE_RANGE, format!("{:?}", s.clip_sample_range)),
        (keys::SET_ALPHA_TO_ONE, s.set_alpha_to_one.to_string()),
        (keys::STEPS_OFFSET, s.steps_offset.to_string()),
        (keys::ACTION_LOW, floats(&spec.action_low)),
        (keys::ACTION_HIGH, floats(&spec.action_high)),
    ] {
        m.insert(k.to_string(), v);
    }
    m
}

/// The metadata of a critic with `spec`.
pub fn critic_metadata(spec: &CriticSpec) -> BTreeMap<String, String> {
    dims_metadata(Role::Critic, &spec.dims)
}

fn dims_metadata(role: Role, d: &Dims) -> BTreeMap<String, String> {
    [
        (keys::CONTRACT, CONTRACT_VERSION.to_string()),
        (keys::ROLE, role.as_str().to_string()),
        (keys::OBS_DIM, d.obs_dim.to_string()),
        (keys::ACT_DIM, d.act_dim.to_string()),
        (keys::HORIZON, d.horizon.to_string()),
        (keys::EXEC_HORIZON, d.exec_horizon.to_string()),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v))
    .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn actor_sig() -> Signature {
        let spec = ActorSpec {
            dims: Dims { obs_dim: 3, act_dim: 2, horizon: 4, exec_horizon: 2 },
            scheduler: DdimConfig::default(),
            action_low: vec![-1.0, -2.0],
            action_high: vec![1.0, 2.0],
        };
        let t = |name: &str, elem, dims: Vec<Option<i64>>| TensorSig { name: name.into(), elem, dims: Some(dims) };
        Signature {
            inputs: vec![
                t("obs", ElemType::F32, vec![None, Some(3)]),
                t("noisy_action", ElemType::F32, vec![None, Some(4), Some(2)]),
                t("timestep", ElemType::I64, vec![None]),
            ],
            outputs: vec![t("noise", ElemType::F32, vec![None, Some(4), Some(2)])],
            metadata: actor_metadata(&spec),
        }
    }

    #[test]
    fn actor_round_trip() {
        let spec = check_actor(&actor_sig()).unwrap();
        assert_eq!(spec.dims.horizon, 4);
        assert_eq!(spec.action_high, [1.0, 2.0]);
        assert_eq!(spec.scheduler, DdimConfig::default());
    }

    #[test]
    fn mismatches_name_the_field() {
        let field = |s: Signature| check_actor(&s).unwrap_err().field;
        let mut s = actor_sig();
        s.metadata.insert(keys::ACT_DIM.into(), "3".into());
        assert_eq!(field(s), "metadata mulligan.action_low");
        let mut s = actor_sig();
        s.metadata.remove(keys::BETA_SCHEDULE);
        assert_eq!(field(s), "metadata mulligan.beta_schedule");
        let mut s = actor_sig();
        s.metadata.insert(keys::HORIZON.into(), "5".into());
        assert_eq!(field(s), "input noisy_action");
        let mut s = actor_sig();
        s.inputs[2].elem = ElemType::F32;
        assert_eq!(field(s), "input timestep");
        let mut s = actor_sig();
        s.inputs[0].dims = Some(vec![Some(1), Some(3)]);
        assert_eq!(field(s), "input obs");
        let mut s = actor_sig();
        s.outputs[0].name = "eps".into();
        assert_eq!(field(s), "output noise");
        let mut s = actor_sig();
        s.metadata.insert(keys::ROLE.into(), "critic".into());
        assert_eq!(field(s), "metadata mulligan.role");
        let mut s = actor_sig();
        s.metadata.insert(keys::EXEC_HORIZON.into(), "9".into());
        assert_eq!(field(s), "metadata mulligan.exec_horizon");
        let mut s = actor_sig();
        s.metadata.insert(keys::NUM_TRAIN_TIMESTEPS.into(), "x".into());
        assert_eq!(field(s), "metadata mulligan.num_train_timesteps");
        let mut s = actor_sig();
        s.metadata.insert(keys::BETA_END.into(), "2.0".into());
        assert_eq!(field(s), "metadata mulligan.beta_end");
        let mut s = actor_sig();
        s.inputs.push(TensorSig { name: "extra".into(), elem: ElemType::F32, dims: None });
        assert_eq!(field(s), "input extra");
    }
}
