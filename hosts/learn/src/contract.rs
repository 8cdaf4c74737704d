//! The model contract (`hosts/learn/MODELS.md`): the input and output names, dtypes and shapes of
//! the actor (a DDIM noise predictor over action chunks) and the critic (Q of the first h actions
//! of a chunk), and the ONNX `metadata_props` that carry the sizes and the noise scheduler.
//!
//! Contract 2 adds what a policy sees besides the low-dimensional `obs`: one `image.<camera>`
//! input per camera (uint8 `[B, 3, H, W]`, named with its size and crop/resize rule in
//! `mulligan.cameras`), which observation values `obs` holds (`mulligan.obs_layout`), and whether
//! the images come once per call or once per sample (`mulligan.image_batch`). A model without
//! them is written as contract 1, and contract 1 models load as before.
//!
//! A model is checked through its [`Signature`] (read from an ONNX file by
//! [`crate::onnx::signature_from_bytes`] or from a loaded ONNX Runtime session); anything that
//! does not match gives a [`ContractError`] naming the field, e.g. `metadata mulligan.act_dim`
//! or `input noisy_action`.

use std::collections::BTreeMap;
use std::fmt;

use crate::ddim::{BetaSchedule, DdimConfig};

use mulligan_payload::resample::Fit;

/// The newest version of the contract, written to `mulligan.contract` by models that need it.
pub const CONTRACT_VERSION: &str = "2";

/// The versions read (`mulligan.contract`); a model needing nothing of version 2 is written as 1.
pub const CONTRACT_VERSIONS: [&str; 2] = ["1", "2"];

/// The most cameras a model may take.
pub const MAX_CAMERAS: usize = 8;

/// The largest image side a model may take.
pub const MAX_IMAGE_SIDE: u32 = 1024;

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
    /// Contract 2: JSON array of the cameras the model takes,
    /// `[{"name": "agentview", "width": 84, "height": 84, "resize": "exact"}]`.
    pub const CAMERAS: &str = "mulligan.cameras";
    /// Contract 2: JSON array of the `obs_dim` observation names `obs` holds, in order (the
    /// robot's observation layout by name); absent: the robot's whole observation.
    pub const OBS_LAYOUT: &str = "mulligan.obs_layout";
    /// Contract 2: `per_sample` (the image inputs have the batch B, each frame repeated) or
    /// `shared` (their batch is 1 and the graph broadcasts their features over B).
    pub const IMAGE_BATCH: &str = "mulligan.image_batch";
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
    /// Prefix of a camera's image input, `image.<camera>`, uint8 `[B, 3, H, W]` (contract 2).
    pub const IMAGE_PREFIX: &str = "image.";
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
    /// 8-bit unsigned integer (image inputs).
    U8,
    /// Anything else (named as the runtime or the file names it).
    Other(String),
}

impl fmt::Display for ElemType {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::F32 => f.write_str("float32"),
            Self::I64 => f.write_str("int64"),
            Self::U8 => f.write_str("uint8"),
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

/// One camera a model takes (contract 2): its frames become the input `image.<name>`, uint8
/// `[B, 3, height, width]`, by the rule `fit`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct CameraInput {
    /// The camera's name (the robot's camera of that name).
    pub name: String,
    /// Image width the model takes.
    pub width: u32,
    /// Image height the model takes.
    pub height: u32,
    /// How a frame of another size becomes this one.
    pub fit: Fit,
}

impl CameraInput {
    /// Its input's name, `image.<name>`.
    pub fn input_name(&self) -> String {
        format!("{}{}", names::IMAGE_PREFIX, self.name)
    }
}

/// How image inputs are batched (`mulligan.image_batch`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum ImageBatch {
    /// Batch B like the other inputs, each frame repeated B times.
    #[default]
    PerSample,
    /// Batch 1: the graph broadcasts the image features over the B samples, so a best-of-N call
    /// encodes the images once rather than N times.
    Shared,
}

impl ImageBatch {
    /// Its name in the metadata.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::PerSample => "per_sample",
            Self::Shared => "shared",
        }
    }
}

/// What a model sees besides its sizes (contract 2; the default is contract 1's: the robot's
/// whole observation as `obs`, no cameras).
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Sensors {
    /// The cameras, in metadata order.
    pub cameras: Vec<CameraInput>,
    /// The observation names `obs` holds, in order; `None`: the robot's whole observation.
    pub obs_layout: Option<Vec<String>>,
    /// How the image inputs are batched.
    pub image_batch: ImageBatch,
}

impl Sensors {
    /// Whether the model needs contract 2 to say what it sees.
    pub fn needs_contract_2(&self) -> bool {
        *self != Self::default()
    }
}

/// The contract of an actor as read from its metadata.
#[derive(Clone, Debug, PartialEq)]
pub struct ActorSpec {
    /// Sizes.
    pub dims: Dims,
    /// Cameras and observation layout.
    pub sensors: Sensors,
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
    /// Cameras and observation layout.
    pub sensors: Sensors,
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

fn dims(sig: &Signature, version: &str) -> Result<Dims, ContractError> {
    // Contract 2: a policy that sees only images may take no low-dimensional observation.
    let obs_dim = match (version, meta(sig, keys::OBS_DIM)?.trim()) {
        ("2", "0") => 0,
        _ => meta_size(sig, keys::OBS_DIM)?,
    };
    let d = Dims {
        obs_dim,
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

/// Checks the version and the role; returns the version.
fn header(sig: &Signature, role: Role) -> Result<&str, ContractError> {
    let v = meta(sig, keys::CONTRACT)?;
    if !CONTRACT_VERSIONS.contains(&v) {
        return Err(ContractError::new(
            format!("metadata {}", keys::CONTRACT),
            format!("expected one of {CONTRACT_VERSIONS:?}, got {v:?}"),
        ));
    }
    let r = meta(sig, keys::ROLE)?;
    if r != role.as_str() {
        return Err(ContractError::new(
            format!("metadata {}", keys::ROLE),
            format!("expected {:?}, got {r:?}", role.as_str()),
        ));
    }
    Ok(v)
}

/// A camera name: 1 to 64 ASCII letters, digits, `_` or `-` (it is part of an input name and of
/// the robot's topic).
fn camera_name_ok(name: &str) -> bool {
    (1..=64).contains(&name.len()) && name.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-')
}

/// The contract-2 keys (`mulligan.cameras`, `mulligan.obs_layout`, `mulligan.image_batch`):
/// absent in contract 1, optional in 2.
fn sensors(sig: &Signature, version: &str, d: &Dims) -> Result<Sensors, ContractError> {
    let present: Vec<&str> = [keys::CAMERAS, keys::OBS_LAYOUT, keys::IMAGE_BATCH]
        .into_iter()
        .filter(|k| sig.metadata.contains_key(*k))
        .collect();
    if version == "1" {
        return match present.first() {
            Some(k) => Err(ContractError::new(
                format!("metadata {k}"),
                "is a contract 2 key; set mulligan.contract to \"2\"".to_string(),
            )),
            None => Ok(Sensors::default()),
        };
    }
    let mut out = Sensors::default();
    if let Some(text) = sig.metadata.get(keys::CAMERAS) {
        let field = |i: Option<usize>, k: &str| match i {
            Some(i) => format!("metadata {}[{i}].{k}", keys::CAMERAS),
            None => format!("metadata {}", keys::CAMERAS),
        };
        let list: Vec<serde_json::Value> = serde_json::from_str(text)
            .map_err(|e| ContractError::new(field(None, ""), format!("expected a JSON array of cameras: {e}")))?;
        if list.len() > MAX_CAMERAS {
            return Err(ContractError::new(field(None, ""), format!("{} cameras, at most {MAX_CAMERAS}", list.len())));
        }
        for (i, c) in list.iter().enumerate() {
            let Some(obj) = c.as_object() else {
                return Err(ContractError::new(field(None, ""), format!("camera {i} is not an object: {c}")));
            };
            if let Some(k) = obj.keys().find(|k| !["name", "width", "height", "resize"].contains(&k.as_str())) {
                return Err(ContractError::new(
                    field(Some(i), k),
                    "unknown key (a camera has name, width, height, resize)".to_string(),
                ));
            }
            let name = obj.get("name").and_then(|v| v.as_str()).unwrap_or_default();
            if !camera_name_ok(name) {
                return Err(ContractError::new(
                    field(Some(i), "name"),
                    format!("expected 1 to 64 letters, digits, _ or -, got {:?}", obj.get("name")),
                ));
            }
            if out.cameras.iter().any(|x| x.name == name) {
                return Err(ContractError::new(field(Some(i), "name"), format!("camera {name:?} is named twice")));
            }
            let side = |k: &str| -> Result<u32, ContractError> {
                obj.get(k)
                    .and_then(serde_json::Value::as_u64)
                    .filter(|v| (1..=u64::from(MAX_IMAGE_SIDE)).contains(v))
                    .map(|v| v as u32)
                    .ok_or_else(|| {
                        ContractError::new(
                            field(Some(i), k),
                            format!("expected an integer in 1..={MAX_IMAGE_SIDE}, got {:?}", obj.get(k)),
                        )
                    })
            };
            let (width, height) = (side("width")?, side("height")?);
            let rule = obj.get("resize").and_then(|v| v.as_str()).unwrap_or_default();
            let fit = Fit::parse(rule).ok_or_else(|| {
                ContractError::new(
                    field(Some(i), "resize"),
                    format!("expected \"exact\", \"center_crop\" or \"resize\", got {:?}", obj.get("resize")),
                )
            })?;
            out.cameras.push(CameraInput { name: name.to_string(), width, height, fit });
        }
    }
    if let Some(text) = sig.metadata.get(keys::OBS_LAYOUT) {
        let field = || format!("metadata {}", keys::OBS_LAYOUT);
        let names: Vec<String> = serde_json::from_str(text)
            .map_err(|e| ContractError::new(field(), format!("expected a JSON array of names: {e}")))?;
        if names.len() != d.obs_dim {
            return Err(ContractError::new(field(), format!("has {} names, obs_dim is {}", names.len(), d.obs_dim)));
        }
        for (i, n) in names.iter().enumerate() {
            if n.is_empty() || names[..i].contains(n) {
                return Err(ContractError::new(field(), format!("name {i} ({n:?}) is empty or repeated")));
            }
        }
        out.obs_layout = Some(names);
    }
    if let Some(v) = sig.metadata.get(keys::IMAGE_BATCH) {
        out.image_batch = match v.as_str() {
            "per_sample" => ImageBatch::PerSample,
            "shared" => ImageBatch::Shared,
            other => {
                return Err(ContractError::new(
                    format!("metadata {}", keys::IMAGE_BATCH),
                    format!("expected \"per_sample\" or \"shared\", got {other:?}"),
                ));
            }
        };
    }
    if d.obs_dim == 0 && out.cameras.is_empty() {
        return Err(ContractError::new(
            format!("metadata {}", keys::OBS_DIM),
            "is 0 but the model takes no camera: it would see nothing".to_string(),
        ));
    }
    Ok(out)
}

/// The inputs a model's sensors give it: `obs` (unless `obs_dim` is 0) and one image per camera.
fn check_sensor_inputs(sig: &Signature, d: &Dims, s: &Sensors, allowed: &mut Vec<String>) -> Result<(), ContractError> {
    if d.obs_dim > 0 {
        allowed.push(names::OBS.to_string());
        tensor(&sig.inputs, "input", names::OBS, ElemType::F32, &[None, Some(d.obs_dim)])?;
    }
    let batch = match s.image_batch {
        ImageBatch::PerSample => None,
        ImageBatch::Shared => Some(1),
    };
    for c in &s.cameras {
        let name = c.input_name();
        let want = [batch, Some(3), Some(c.height as usize), Some(c.width as usize)];
        tensor(&sig.inputs, "input", &name, ElemType::U8, &want)?;
        allowed.push(name);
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

fn no_extra_inputs(sig: &Signature, allowed: &[String]) -> Result<(), ContractError> {
    match sig.inputs.iter().find(|t| !allowed.contains(&t.name)) {
        Some(t) => Err(ContractError::new(
            format!("input {}", t.name),
            format!("not part of the contract (inputs are {allowed:?})"),
        )),
        None => Ok(()),
    }
}

/// Checks an actor's signature against the contract and returns its spec.
pub fn check_actor(sig: &Signature) -> Result<ActorSpec, ContractError> {
    let version = header(sig, Role::Actor)?;
    let d = dims(sig, version)?;
    let sensors = sensors(sig, version, &d)?;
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
    let mut allowed = vec![names::NOISY_ACTION.to_string(), names::TIMESTEP.to_string()];
    check_sensor_inputs(sig, &d, &sensors, &mut allowed)?;
    no_extra_inputs(sig, &allowed)?;
    tensor(&sig.inputs, "input", names::NOISY_ACTION, ElemType::F32, &[None, Some(d.horizon), Some(d.act_dim)])?;
    tensor(&sig.inputs, "input", names::TIMESTEP, ElemType::I64, &[None])?;
    tensor(&sig.outputs, "output", names::NOISE, ElemType::F32, &[None, Some(d.horizon), Some(d.act_dim)])?;
    Ok(ActorSpec { dims: d, sensors, scheduler, action_low, action_high })
}

/// Checks a critic's signature against the contract and returns its spec.
pub fn check_critic(sig: &Signature) -> Result<CriticSpec, ContractError> {
    let version = header(sig, Role::Critic)?;
    let d = dims(sig, version)?;
    let sensors = sensors(sig, version, &d)?;
    let mut allowed = vec![names::ACTION.to_string()];
    check_sensor_inputs(sig, &d, &sensors, &mut allowed)?;
    no_extra_inputs(sig, &allowed)?;
    tensor(&sig.inputs, "input", names::ACTION, ElemType::F32, &[None, Some(d.exec_horizon), Some(d.act_dim)])?;
    tensor(&sig.outputs, "output", names::Q, ElemType::F32, &[None])?;
    Ok(CriticSpec { dims: d, sensors })
}

/// Checks that an actor and a critic fit together: the same action size and executed prefix h,
/// and the same observation (size and layout; their cameras may differ).
pub fn check_pair(actor: &ActorSpec, critic: &CriticSpec) -> Result<(), ContractError> {
    let (a, c) = (actor.dims, critic.dims);
    if actor.sensors.obs_layout != critic.sensors.obs_layout {
        return Err(ContractError::new(
            format!("metadata {}", keys::OBS_LAYOUT),
            format!("actor has {:?}, critic has {:?}", actor.sensors.obs_layout, critic.sensors.obs_layout),
        ));
    }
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
    let mut m = dims_metadata(Role::Actor, &spec.dims, &spec.sensors);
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
    dims_metadata(Role::Critic, &spec.dims, &spec.sensors)
}

fn dims_metadata(role: Role, d: &Dims, s: &Sensors) -> BTreeMap<String, String> {
    let version = if s.needs_contract_2() { CONTRACT_VERSION } else { "1" };
    let mut m: BTreeMap<String, String> = [
        (keys::CONTRACT, version.to_string()),
        (keys::ROLE, role.as_str().to_string()),
        (keys::OBS_DIM, d.obs_dim.to_string()),
        (keys::ACT_DIM, d.act_dim.to_string()),
        (keys::HORIZON, d.horizon.to_string()),
        (keys::EXEC_HORIZON, d.exec_horizon.to_string()),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v))
    .collect();
    if !s.cameras.is_empty() {
        let cams: Vec<serde_json::Value> = s
            .cameras
            .iter()
            .map(
                |c| serde_json::json!({"name": c.name, "width": c.width, "height": c.height, "resize": c.fit.as_str()}),
            )
            .collect();
        m.insert(keys::CAMERAS.to_string(), serde_json::Value::Array(cams).to_string());
    }
    if let Some(layout) = &s.obs_layout {
        m.insert(keys::OBS_LAYOUT.to_string(), serde_json::to_string(layout).unwrap_or_default());
    }
    if s.image_batch != ImageBatch::default() {
        m.insert(keys::IMAGE_BATCH.to_string(), s.image_batch.as_str().to_string());
    }
    m
}

#[cfg(test)]
mod tests {
    use super::*;

    fn actor_sig() -> Signature {
        let spec = ActorSpec {
            dims: Dims { obs_dim: 3, act_dim: 2, horizon: 4, exec_horizon: 2 },
            sensors: Sensors::default(),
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

    fn camera_actor_sig() -> Signature {
        let spec = ActorSpec {
            dims: Dims { obs_dim: 2, act_dim: 2, horizon: 4, exec_horizon: 2 },
            sensors: Sensors {
                cameras: vec![
                    CameraInput { name: "agentview".into(), width: 8, height: 6, fit: Fit::Resize },
                    CameraInput { name: "eye_in_hand".into(), width: 4, height: 4, fit: Fit::CenterCrop },
                ],
                obs_layout: Some(vec!["ee_x".into(), "gripper".into()]),
                image_batch: ImageBatch::PerSample,
            },
            scheduler: DdimConfig::default(),
            action_low: vec![-1.0, -2.0],
            action_high: vec![1.0, 2.0],
        };
        let t = |name: &str, elem, dims: Vec<Option<i64>>| TensorSig { name: name.into(), elem, dims: Some(dims) };
        Signature {
            inputs: vec![
                t("obs", ElemType::F32, vec![None, Some(2)]),
                t("image.agentview", ElemType::U8, vec![None, Some(3), Some(6), Some(8)]),
                t("image.eye_in_hand", ElemType::U8, vec![None, Some(3), Some(4), Some(4)]),
                t("noisy_action", ElemType::F32, vec![None, Some(4), Some(2)]),
                t("timestep", ElemType::I64, vec![None]),
            ],
            outputs: vec![t("noise", ElemType::F32, vec![None, Some(4), Some(2)])],
            metadata: actor_metadata(&spec),
        }
    }

    #[test]
    fn contract_2_round_trips_and_contract_1_is_still_written_without_sensors() {
        let sig = camera_actor_sig();
        assert_eq!(sig.metadata[keys::CONTRACT], "2");
        let spec = check_actor(&sig).unwrap();
        assert_eq!(spec.sensors.cameras[1].fit, Fit::CenterCrop);
        assert_eq!(spec.sensors.obs_layout.as_deref(), Some(&["ee_x".to_string(), "gripper".to_string()][..]));
        assert_eq!(actor_sig().metadata[keys::CONTRACT], "1");
        assert!(!actor_sig().metadata.contains_key(keys::CAMERAS));
    }

    #[test]
    fn contract_2_mismatches_name_the_field() {
        let field = |s: Signature| check_actor(&s).unwrap_err().field;
        let set = |k: &str, v: &str| {
            let mut s = camera_actor_sig();
            s.metadata.insert(k.into(), v.into());
            s
        };
        assert_eq!(field(set(keys::CONTRACT, "1")), "metadata mulligan.cameras");
        assert_eq!(field(set(keys::CONTRACT, "3")), "metadata mulligan.contract");
        let cams = |json: &str| field(set(keys::CAMERAS, json));
        assert_eq!(cams("{}"), "metadata mulligan.cameras");
        assert_eq!(
            cams(r#"[{"name":"agentview","width":8,"height":6,"resize":"stretch"}]"#),
            "metadata mulligan.cameras[0].resize"
        );
        assert_eq!(
            cams(r#"[{"name":"a b","width":8,"height":6,"resize":"exact"}]"#),
            "metadata mulligan.cameras[0].name"
        );
        assert_eq!(
            cams(r#"[{"name":"agentview","width":0,"height":6,"resize":"exact"}]"#),
            "metadata mulligan.cameras[0].width"
        );
        assert_eq!(
            cams(r#"[{"name":"agentview","width":8,"height":6,"resize":"exact","fps":5}]"#),
            "metadata mulligan.cameras[0].fps"
        );
        let twice = r#"[{"name":"agentview","width":8,"height":6,"resize":"exact"},{"name":"agentview","width":8,"height":6,"resize":"exact"}]"#;
        assert_eq!(cams(twice), "metadata mulligan.cameras[1].name");
        // A camera the metadata names with another size than the input has.
        assert_eq!(
            cams(
                r#"[{"name":"agentview","width":8,"height":7,"resize":"exact"},{"name":"eye_in_hand","width":4,"height":4,"resize":"exact"}]"#
            ),
            "input image.agentview"
        );
        // An image input the metadata does not name.
        assert_eq!(cams(r#"[{"name":"agentview","width":8,"height":6,"resize":"exact"}]"#), "input image.eye_in_hand");
        let mut s = camera_actor_sig();
        s.inputs[1].elem = ElemType::F32;
        assert_eq!(field(s), "input image.agentview");
        assert_eq!(field(set(keys::OBS_LAYOUT, r#"["ee_x"]"#)), "metadata mulligan.obs_layout");
        assert_eq!(field(set(keys::OBS_LAYOUT, r#"["ee_x","ee_x"]"#)), "metadata mulligan.obs_layout");
        assert_eq!(field(set(keys::IMAGE_BATCH, "once")), "metadata mulligan.image_batch");
        // Shared images: a batch of exactly 1 (or a dynamic one) is allowed, another is not.
        let mut s = set(keys::IMAGE_BATCH, "shared");
        s.inputs[1].dims = Some(vec![Some(1), Some(3), Some(6), Some(8)]);
        s.inputs[2].dims = Some(vec![Some(1), Some(3), Some(4), Some(4)]);
        assert!(check_actor(&s).is_ok());
        s.inputs[2].dims = Some(vec![Some(2), Some(3), Some(4), Some(4)]);
        assert_eq!(field(s), "input image.eye_in_hand");
    }

    #[test]
    fn an_images_only_model_takes_no_obs_and_one_seeing_nothing_is_refused() {
        let mut s = camera_actor_sig();
        s.metadata.insert(keys::OBS_DIM.into(), "0".into());
        s.metadata.insert(keys::OBS_LAYOUT.into(), "[]".into());
        s.inputs.remove(0);
        assert_eq!(check_actor(&s).unwrap().dims.obs_dim, 0);
        let mut blind = s.clone();
        blind.metadata.remove(keys::CAMERAS);
        blind.inputs.retain(|t| !t.name.starts_with("image."));
        assert_eq!(check_actor(&blind).unwrap_err().field, "metadata mulligan.obs_dim");
        let mut old = actor_sig();
        old.metadata.insert(keys::OBS_DIM.into(), "0".into());
        assert_eq!(check_actor(&old).unwrap_err().field, "metadata mulligan.obs_dim");
    }
}
