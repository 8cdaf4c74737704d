//! ONNX files without ONNX Runtime (`onnx-protobuf`): the [`Signature`] of a model file (so an
//! external trainer's output is checked against the contract before it is loaded), and the export
//! of the built-in [`ActorNet`] / [`CriticNet`] to the contract as opset-17 graphs of standard
//! operators (`Gemm`, `Sigmoid`, `Mul`, `Concat`, `Sin`, `Cos`, `Gather`, `Slice`, `Tanh`, `Exp`, …) that
//! compute exactly the candle forward passes. A network that sees cameras takes each as
//! `image.<camera>` once per call (`mulligan.image_batch = shared`): its encoder (`Cast`, `Conv`,
//! `Relu`, `Softmax`, `MatMul`) runs on the one frame and its features are `Expand`ed over the
//! batch, so best-of-N encodes the images once per call rather than N times.

use std::collections::BTreeMap;

use onnx_protobuf::attribute_proto::AttributeType;
use onnx_protobuf::tensor_shape_proto::{Dimension, dimension};
use onnx_protobuf::{
    AttributeProto, GraphProto, Message, ModelProto, NodeProto, OperatorSetIdProto, StringStringEntryProto,
    TensorProto, TensorShapeProto, TypeProto, ValueInfoProto, type_proto,
};

use crate::contract::{self, ActorSpec, CriticSpec, ElemType, ImageBatch, Sensors, Signature, TensorSig, names};
use crate::nn::{ActorNet, CriticNet, ENCODER_CHANNELS, Encoder, LOG_SCALE_MAX, Mlp, Standardize};

/// ONNX data type codes used here.
const FLOAT: i32 = 1;
const UINT8: i32 = 2;
const INT64: i32 = 7;
/// Opset of the exported graphs.
pub const OPSET: i64 = 17;

/// Errors reading or writing ONNX files.
#[derive(Debug, thiserror::Error)]
pub enum OnnxError {
    /// Not a valid ONNX protobuf.
    #[error("{what}: not an ONNX model: {message}")]
    Parse {
        /// The file.
        what: String,
        /// The decoder's message.
        message: String,
    },
    /// The model has no graph.
    #[error("{0}: the model has no graph")]
    NoGraph(String),
    /// Reading weights from the network failed.
    #[error("export: {0}")]
    Tensor(#[from] candle_core::Error),
    /// Serializing failed.
    #[error("export: {0}")]
    Write(String),
}

fn elem_of(code: i32) -> ElemType {
    match code {
        FLOAT => ElemType::F32,
        INT64 => ElemType::I64,
        UINT8 => ElemType::U8,
        other => ElemType::Other(format!("onnx type {other}")),
    }
}

fn sig_of(v: &ValueInfoProto) -> TensorSig {
    let (elem, dims) = match &v.type_.value {
        Some(type_proto::Value::TensorType(t)) => {
            let dims = t.shape.as_ref().map(|s| {
                s.dim
                    .iter()
                    .map(|d| match d.value {
                        Some(dimension::Value::DimValue(n)) if n > 0 => Some(n),
                        _ => None,
                    })
                    .collect()
            });
            (elem_of(t.elem_type), dims)
        }
        _ => (ElemType::Other("not a tensor".into()), None),
    };
    TensorSig { name: v.name.clone(), elem, dims }
}

/// The signature of the ONNX model in `bytes` (`what` names it in errors).
pub fn signature_from_bytes(bytes: &[u8], what: &str) -> Result<Signature, OnnxError> {
    let model = ModelProto::parse_from_bytes(bytes)
        .map_err(|e| OnnxError::Parse { what: what.to_string(), message: e.to_string() })?;
    let graph = model.graph.as_ref().ok_or_else(|| OnnxError::NoGraph(what.to_string()))?;
    let inits: std::collections::BTreeSet<&str> = graph.initializer.iter().map(|t| t.name.as_str()).collect();
    Ok(Signature {
        inputs: graph.input.iter().filter(|v| !inits.contains(v.name.as_str())).map(sig_of).collect(),
        outputs: graph.output.iter().map(sig_of).collect(),
        metadata: model.metadata_props.iter().map(|e| (e.key.clone(), e.value.clone())).collect(),
    })
}

/// A small graph builder.
#[derive(Default)]
struct Builder {
    nodes: Vec<NodeProto>,
    inits: Vec<TensorProto>,
    count: usize,
}

fn attr_int(name: &str, v: i64) -> AttributeProto {
    AttributeProto { name: name.into(), type_: AttributeType::INT.into(), i: v, ..Default::default() }
}

fn attr_ints(name: &str, v: &[i64]) -> AttributeProto {
    AttributeProto { name: name.into(), type_: AttributeType::INTS.into(), ints: v.to_vec(), ..Default::default() }
}

impl Builder {
    fn fresh(&mut self, hint: &str) -> String {
        self.count += 1;
        format!("{hint}_{}", self.count)
    }

    fn f32s(&mut self, hint: &str, dims: &[i64], data: &[f32]) -> String {
        let name = self.fresh(hint);
        self.inits.push(TensorProto {
            name: name.clone(),
            dims: dims.to_vec(),
            data_type: FLOAT,
            raw_data: data.iter().flat_map(|v| v.to_le_bytes()).collect(),
            ..Default::default()
        });
        name
    }

    fn i64s(&mut self, hint: &str, data: &[i64]) -> String {
        let name = self.fresh(hint);
        self.inits.push(TensorProto {
            name: name.clone(),
            dims: vec![data.len() as i64],
            data_type: INT64,
            raw_data: data.iter().flat_map(|v| v.to_le_bytes()).collect(),
            ..Default::default()
        });
        name
    }

    fn op_to(&mut self, op: &str, inputs: &[&str], attrs: Vec<AttributeProto>, output: String) -> String {
        self.nodes.push(NodeProto {
            op_type: op.into(),
            name: format!("{op}_{}", self.nodes.len()),
            input: inputs.iter().map(|s| s.to_string()).collect(),
            output: vec![output.clone()],
            attribute: attrs,
            ..Default::default()
        });
        output
    }

    fn op(&mut self, op: &str, inputs: &[&str], attrs: Vec<AttributeProto>) -> String {
        let out = self.fresh(&op.to_lowercase());
        self.op_to(op, inputs, attrs, out)
    }

    fn standardize(&mut self, x: &str, s: &Standardize) -> String {
        let n = s.mean.len() as i64;
        let m = self.f32s("mean", &[1, n], &s.mean);
        let k = self.f32s("inv_std", &[1, n], &s.inv_std);
        let c = self.op("Sub", &[x, &m], vec![]);
        self.op("Mul", &[&c, &k], vec![])
    }

    /// A camera's [`Encoder`] on the uint8 image input `x` → `[n, 64]`.
    fn encoder(&mut self, x: &str, enc: &Encoder) -> Result<String, OnnxError> {
        let f = self.op("Cast", &[x], vec![attr_int("to", i64::from(FLOAT))]);
        let k = self.f32s("inv255", &[], &[1.0 / 255.0]);
        let mut h = self.op("Mul", &[&f, &k], vec![]);
        for (i, c) in enc.convs.iter().enumerate() {
            let (out, inp, kh, kw) = c.w.as_tensor().dims4()?;
            let w = self.f32s(
                "conv_w",
                &[out as i64, inp as i64, kh as i64, kw as i64],
                &c.w.as_tensor().flatten_all()?.to_vec1::<f32>()?,
            );
            let b = self.f32s("conv_b", &[out as i64], &c.b.as_tensor().to_vec1::<f32>()?);
            let s = c.stride as i64;
            let attrs = vec![
                attr_ints("kernel_shape", &[3, 3]),
                attr_ints("strides", &[s, s]),
                attr_ints("pads", &[1, 1, 1, 1]),
            ];
            h = self.op("Conv", &[&h, &w, &b], attrs);
            if i + 1 < enc.convs.len() {
                h = self.op("Relu", &[&h], vec![]);
            }
        }
        let (mh, mw) = enc.map_size();
        let kp = ENCODER_CHANNELS[2] as i64;
        let maps = self.i64s("maps", &[-1, kp, (mh * mw) as i64]);
        let flat = self.op("Reshape", &[&h, &maps], vec![]);
        let attention = self.op("Softmax", &[&flat], vec![attr_int("axis", -1)]);
        let pos = self.f32s("positions", &[(mh * mw) as i64, 2], &enc.positions);
        let points = self.op("MatMul", &[&attention, &pos], vec![]);
        let rows = self.i64s("features", &[-1, 2 * kp]);
        Ok(self.op("Reshape", &[&points, &rows], vec![]))
    }

    /// The networks' state: the standardized `obs`, then each camera's features (encoded once
    /// from its shared frame and expanded to the batch of `obs`).
    fn state(&mut self, norm: &Standardize, encoders: &[Encoder]) -> Result<String, OnnxError> {
        let on = self.standardize(names::OBS, norm);
        if encoders.is_empty() {
            return Ok(on);
        }
        let shape = self.op("Shape", &[names::OBS], vec![]);
        let zero = self.i64s("zero", &[0]);
        let batch = self.op("Gather", &[&shape, &zero], vec![attr_int("axis", 0)]);
        let mut parts = vec![on];
        for e in encoders {
            let feat = self.encoder(&e.camera.input_name(), e)?;
            let width = self.i64s("width", &[e.features() as i64]);
            let to = self.op("Concat", &[&batch, &width], vec![attr_int("axis", 0)]);
            parts.push(self.op("Expand", &[&feat, &to], vec![]));
        }
        let refs: Vec<&str> = parts.iter().map(String::as_str).collect();
        Ok(self.op("Concat", &refs, vec![attr_int("axis", 1)]))
    }

    fn mlp(&mut self, x: &str, mlp: &Mlp) -> Result<String, OnnxError> {
        let mut h = x.to_string();
        for (i, l) in mlp.layers.iter().enumerate() {
            let (inp, out) = l.w.as_tensor().dims2()?;
            let w = self.f32s("w", &[inp as i64, out as i64], &l.w.as_tensor().flatten_all()?.to_vec1::<f32>()?);
            let b = self.f32s("b", &[out as i64], &l.b.as_tensor().to_vec1::<f32>()?);
            h = self.op("Gemm", &[&h, &w, &b], vec![]);
            if i + 1 < mlp.layers.len() {
                let s = self.op("Sigmoid", &[&h], vec![]);
                h = self.op("Mul", &[&h, &s], vec![]);
            }
        }
        Ok(h)
    }
}

fn value_info(name: &str, elem: i32, dims: &[Option<i64>]) -> ValueInfoProto {
    let dim = dims
        .iter()
        .map(|d| Dimension {
            value: Some(match d {
                Some(n) => dimension::Value::DimValue(*n),
                None => dimension::Value::DimParam("batch".into()),
            }),
            ..Default::default()
        })
        .collect();
    let tensor = type_proto::Tensor {
        elem_type: elem,
        shape: protobuf::MessageField::some(TensorShapeProto { dim, ..Default::default() }),
        ..Default::default()
    };
    ValueInfoProto {
        name: name.into(),
        type_: protobuf::MessageField::some(TypeProto {
            value: Some(type_proto::Value::TensorType(tensor)),
            ..Default::default()
        }),
        ..Default::default()
    }
}

/// The model's inputs besides its action or noisy action: `obs`, and one uint8 image per camera
/// of `sensors` (batch 1: shared), which must be the cameras of `encoders`.
fn sensor_inputs(o: i64, sensors: &Sensors, encoders: &[Encoder]) -> Result<Vec<ValueInfoProto>, OnnxError> {
    let cameras: Vec<&contract::CameraInput> = encoders.iter().map(|e| &e.camera).collect();
    if sensors.cameras.iter().collect::<Vec<_>>() != cameras {
        return Err(OnnxError::Write("the spec's cameras are not the network's".into()));
    }
    if !cameras.is_empty() && sensors.image_batch != ImageBatch::Shared {
        return Err(OnnxError::Write("the built-in networks take their images shared (mulligan.image_batch)".into()));
    }
    let mut inputs = vec![value_info(names::OBS, FLOAT, &[None, Some(o)])];
    for c in cameras {
        let dims = [Some(1), Some(3), Some(i64::from(c.height)), Some(i64::from(c.width))];
        inputs.push(value_info(&c.input_name(), UINT8, &dims));
    }
    Ok(inputs)
}

fn model(
    b: Builder,
    graph_name: &str,
    inputs: Vec<ValueInfoProto>,
    outputs: Vec<ValueInfoProto>,
    metadata: BTreeMap<String, String>,
) -> Result<Vec<u8>, OnnxError> {
    let graph = GraphProto {
        name: graph_name.into(),
        node: b.nodes,
        initializer: b.inits,
        input: inputs,
        output: outputs,
        ..Default::default()
    };
    let m = ModelProto {
        ir_version: 8,
        opset_import: vec![OperatorSetIdProto { domain: String::new(), version: OPSET, ..Default::default() }],
        producer_name: "mulligan-learn".into(),
        producer_version: env!("CARGO_PKG_VERSION").into(),
        graph: protobuf::MessageField::some(graph),
        metadata_props: metadata
            .into_iter()
            .map(|(key, value)| StringStringEntryProto { key, value, ..Default::default() })
            .collect(),
        ..Default::default()
    };
    m.write_to_bytes().map_err(|e| OnnxError::Write(e.to_string()))
}

/// The actor as an ONNX model in the contract.
pub fn export_actor(net: &ActorNet, spec: &ActorSpec) -> Result<Vec<u8>, OnnxError> {
    let d = spec.dims;
    let (o, h, a) = (d.obs_dim as i64, d.horizon as i64, d.act_dim as i64);
    if net.sqrt_alpha.len() != spec.scheduler.num_train_timesteps {
        return Err(OnnxError::Write(format!(
            "the actor was built for {} timesteps, its spec names {}",
            net.sqrt_alpha.len(),
            spec.scheduler.num_train_timesteps
        )));
    }
    let mut inputs = sensor_inputs(o, &spec.sensors, &net.encoders)?;
    let mut b = Builder::default();
    let on = b.state(&net.obs_norm, &net.encoders)?;
    let xf = b.op("Flatten", &[names::NOISY_ACTION], vec![attr_int("axis", 1)]);
    let tf = b.op("Cast", &[names::TIMESTEP], vec![attr_int("to", i64::from(FLOAT))]);
    let col = b.i64s("col", &[-1, 1]);
    let t2 = b.op("Reshape", &[&tf, &col], vec![]);
    let freqs = b.f32s("freqs", &[1, net.freqs.len() as i64], &net.freqs);
    let arg = b.op("Mul", &[&t2, &freqs], vec![]);
    let s = b.op("Sin", &[&arg], vec![]);
    let c = b.op("Cos", &[&arg], vec![]);
    let hcat = b.op("Concat", &[&on, &xf, &s, &c], vec![attr_int("axis", 1)]);
    let x0 = b.mlp(&hcat, &net.mlp)?;
    // ε = (x_t − √ᾱ_t x̂_0) / √(1 − ᾱ_t), the coefficients gathered by timestep.
    let n = net.sqrt_alpha.len() as i64;
    let sa_table = b.f32s("sqrt_alpha", &[n], &net.sqrt_alpha);
    let inv_table = b.f32s("inv_sqrt_one_minus_alpha", &[n], &net.inv_sqrt_one_minus_alpha);
    let sa = b.op("Gather", &[&sa_table, names::TIMESTEP], vec![attr_int("axis", 0)]);
    let inv = b.op("Gather", &[&inv_table, names::TIMESTEP], vec![attr_int("axis", 0)]);
    let sa2 = b.op("Reshape", &[&sa, &col], vec![]);
    let inv2 = b.op("Reshape", &[&inv, &col], vec![]);
    let scaled = b.op("Mul", &[&x0, &sa2], vec![]);
    let diff = b.op("Sub", &[&xf, &scaled], vec![]);
    let y = b.op("Mul", &[&diff, &inv2], vec![]);
    let shape = b.i64s("chunk_shape", &[-1, h, a]);
    b.op_to("Reshape", &[&y, &shape], vec![], names::NOISE.into());
    inputs.push(value_info(names::NOISY_ACTION, FLOAT, &[None, Some(h), Some(a)]));
    inputs.push(value_info(names::TIMESTEP, INT64, &[None]));
    model(
        b,
        "mulligan_actor",
        inputs,
        vec![value_info(names::NOISE, FLOAT, &[None, Some(h), Some(a)])],
        contract::actor_metadata(spec),
    )
}

/// The critic's Q as an ONNX model in the contract.
pub fn export_critic(net: &CriticNet, spec: &CriticSpec) -> Result<Vec<u8>, OnnxError> {
    let d = spec.dims;
    let (o, h, a) = (d.obs_dim as i64, d.exec_horizon as i64, d.act_dim as i64);
    let ha = h * a;
    let mut inputs = sensor_inputs(o, &spec.sensors, &net.encoders)?;
    let mut b = Builder::default();
    let on = b.state(&net.obs_norm, &net.encoders)?;
    let af = b.op("Flatten", &[names::ACTION], vec![attr_int("axis", 1)]);
    let an = b.standardize(&af, &net.act_norm);
    let s = b.mlp(&on, &net.rescale)?;
    let (z, m, e, ax) = (b.i64s("start", &[0]), b.i64s("mid", &[ha]), b.i64s("end", &[2 * ha]), b.i64s("axis", &[1]));
    let mu = b.op("Slice", &[&s, &z, &m, &ax], vec![]);
    let lraw = b.op("Slice", &[&s, &m, &e, &ax], vec![]);
    let lt = b.op("Tanh", &[&lraw], vec![]);
    let k = b.f32s("log_scale_max", &[], &[LOG_SCALE_MAX]);
    let l = b.op("Mul", &[&lt, &k], vec![]);
    let nl = b.op("Neg", &[&l], vec![]);
    let scale = b.op("Exp", &[&nl], vec![]);
    let centered = b.op("Sub", &[&an, &mu], vec![]);
    let at = b.op("Mul", &[&centered, &scale], vec![]);
    let cat = b.op("Concat", &[&on, &at], vec![attr_int("axis", 1)]);
    let q = b.mlp(&cat, &net.q)?;
    let flat = b.i64s("flat", &[-1]);
    b.op_to("Reshape", &[&q, &flat], vec![], names::Q.into());
    inputs.push(value_info(names::ACTION, FLOAT, &[None, Some(h), Some(a)]));
    model(b, "mulligan_critic", inputs, vec![value_info(names::Q, FLOAT, &[None])], contract::critic_metadata(spec))
}

/// Replaces (or adds) metadata entries of an ONNX model; used by tests to build models that break
/// the contract in one field, and by exporters that add their own keys.
pub fn with_metadata(bytes: &[u8], set: &[(&str, Option<&str>)]) -> Result<Vec<u8>, OnnxError> {
    let mut m = ModelProto::parse_from_bytes(bytes)
        .map_err(|e| OnnxError::Parse { what: "model".into(), message: e.to_string() })?;
    for (k, v) in set {
        m.metadata_props.retain(|e| e.key != *k);
        if let Some(v) = v {
            m.metadata_props.push(StringStringEntryProto {
                key: k.to_string(),
                value: v.to_string(),
                ..Default::default()
            });
        }
    }
    m.write_to_bytes().map_err(|e| OnnxError::Write(e.to_string()))
}
