//! A small sequential CNN, three ways from one description: trained in candle, exported to ONNX,
//! and (onboard) run by tract from that ONNX file. The ONNX graph is built from tract's own
//! generated protobuf types and encoded with prost, so no ONNX serialisation is written by hand.

use std::collections::BTreeMap;

use anyhow::{ensure, Context};
use candle_core::{DType, Device, Tensor, Var};
use prost::Message;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tract_onnx::pb;

/// One layer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Layer {
    /// Square convolution: output channels, kernel, stride, zero padding.
    Conv {
        out: usize,
        kernel: usize,
        stride: usize,
        pad: usize,
    },
    Relu,
    /// 2x2 max pooling, stride 2.
    MaxPool2,
    /// `[n, c, h, w]` to `[n, c * h * w]`.
    Flatten,
    /// Fully connected: output features.
    Dense {
        out: usize,
    },
}

/// A network: input shape `(channels, height, width)` and layers.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CnnSpec {
    pub input: (usize, usize, usize),
    pub layers: Vec<Layer>,
}

/// Weight and bias shapes of each parameterised layer.
type ParamShapes = Vec<(Vec<usize>, Vec<usize>)>;

/// Shape flowing through the network.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Shape {
    Image(usize, usize, usize),
    Flat(usize),
}

impl CnnSpec {
    /// Shapes of the weight and bias of every parameterised layer, in order, and the output shape.
    fn walk(&self) -> anyhow::Result<(ParamShapes, Shape)> {
        let mut shape = Shape::Image(self.input.0, self.input.1, self.input.2);
        let mut params = Vec::new();
        for l in &self.layers {
            shape = match (*l, shape) {
                (Layer::Conv { out, kernel, stride, pad }, Shape::Image(c, h, w)) => {
                    ensure!(
                        stride > 0 && h + 2 * pad >= kernel && w + 2 * pad >= kernel,
                        "conv {l:?} on {c}x{h}x{w}"
                    );
                    params.push((vec![out, c, kernel, kernel], vec![out]));
                    Shape::Image(
                        out,
                        (h + 2 * pad - kernel) / stride + 1,
                        (w + 2 * pad - kernel) / stride + 1,
                    )
                }
                (Layer::Relu, s) => s,
                (Layer::MaxPool2, Shape::Image(c, h, w)) => Shape::Image(c, h / 2, w / 2),
                (Layer::Flatten, Shape::Image(c, h, w)) => Shape::Flat(c * h * w),
                (Layer::Dense { out }, Shape::Flat(n)) => {
                    params.push((vec![out, n], vec![out]));
                    Shape::Flat(out)
                }
                (l, s) => anyhow::bail!("layer {l:?} cannot follow shape {s:?}"),
            };
        }
        Ok((params, shape))
    }

    /// Output shape without the batch dimension.
    pub fn output_shape(&self) -> anyhow::Result<Vec<usize>> {
        Ok(match self.walk()?.1 {
            Shape::Image(c, h, w) => vec![c, h, w],
            Shape::Flat(n) => vec![n],
        })
    }

    /// Number of parameters.
    pub fn parameter_count(&self) -> anyhow::Result<usize> {
        Ok(self
            .walk()?
            .0
            .iter()
            .map(|(w, b)| w.iter().product::<usize>() + b.iter().product::<usize>())
            .sum())
    }

    /// One line describing the layers (for metadata).
    pub fn describe(&self) -> String {
        let (c, h, w) = self.input;
        let layers: Vec<String> = self
            .layers
            .iter()
            .map(|l| match l {
                Layer::Conv { out, kernel, stride, pad } => {
                    format!("conv{kernel}x{kernel}/{stride} p{pad} {out}")
                }
                Layer::Relu => "relu".into(),
                Layer::MaxPool2 => "maxpool2".into(),
                Layer::Flatten => "flatten".into(),
                Layer::Dense { out } => format!("dense {out}"),
            })
            .collect();
        format!("input {c}x{h}x{w}: {}", layers.join(", "))
    }

    /// He-uniform weights and zero biases, seeded; `[w0, b0, w1, b1, ...]` as candle variables.
    pub fn init(&self, seed: u64, dev: &Device) -> anyhow::Result<Vec<Var>> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut vars = Vec::new();
        for (w, b) in self.walk()?.0 {
            let fan_in: usize = w[1..].iter().product();
            let bound = (6.0 / fan_in as f32).sqrt();
            let n: usize = w.iter().product();
            let data: Vec<f32> = (0..n).map(|_| rng.random_range(-bound..bound)).collect();
            vars.push(Var::from_tensor(&Tensor::from_vec(data, w.as_slice(), dev)?)?);
            vars.push(Var::zeros(b.as_slice(), DType::F32, dev)?);
        }
        Ok(vars)
    }

    /// The forward pass on `x` `[n, c, h, w]` with parameters `p` (as from [`CnnSpec::init`]).
    pub fn forward(&self, p: &[Tensor], x: &Tensor) -> candle_core::Result<Tensor> {
        let mut x = x.clone();
        let mut k = 0;
        for l in &self.layers {
            x = match *l {
                Layer::Conv { stride, pad, .. } => {
                    let (w, b) = (&p[k], &p[k + 1]);
                    k += 2;
                    let y = x.conv2d(w, pad, stride, 1, 1)?;
                    y.broadcast_add(&b.reshape((1, b.dim(0)?, 1, 1))?)?
                }
                Layer::Relu => x.relu()?,
                Layer::MaxPool2 => x.max_pool2d(2)?,
                Layer::Flatten => x.flatten_from(1)?,
                Layer::Dense { .. } => {
                    let (w, b) = (&p[k], &p[k + 1]);
                    k += 2;
                    x.matmul(&w.t()?)?.broadcast_add(b)?
                }
            };
        }
        Ok(x)
    }

    /// The ONNX model (opset 13) of this network with weights `p`, input `input`, output `output`,
    /// and `metadata` as the model's metadata properties.
    pub fn to_onnx(&self, p: &[Tensor], metadata: &BTreeMap<String, String>) -> anyhow::Result<Vec<u8>> {
        let (params, out_shape) = self.walk()?;
        ensure!(p.len() == 2 * params.len(), "{} tensors for {} parameterised layers", p.len(), params.len());
        let value_info = |name: &str, dims: &[usize]| pb::ValueInfoProto {
            name: name.into(),
            r#type: Some(pb::TypeProto {
                value: Some(pb::type_proto::Value::TensorType(pb::type_proto::Tensor {
                    elem_type: pb::tensor_proto::DataType::Float as i32,
                    shape: Some(pb::TensorShapeProto {
                        dim: dims
                            .iter()
                            .map(|&d| pb::tensor_shape_proto::Dimension {
                                value: Some(pb::tensor_shape_proto::dimension::Value::DimValue(d as i64)),
                                ..Default::default()
                            })
                            .collect(),
                    }),
                })),
                ..Default::default()
            }),
            ..Default::default()
        };
        let ints = |name: &str, v: &[i64]| pb::AttributeProto {
            name: name.into(),
            r#type: pb::attribute_proto::AttributeType::Ints as i32,
            ints: v.to_vec(),
            ..Default::default()
        };
        let int = |name: &str, v: i64| pb::AttributeProto {
            name: name.into(),
            r#type: pb::attribute_proto::AttributeType::Int as i32,
            i: v,
            ..Default::default()
        };
        let mut nodes = Vec::new();
        let mut initializers = Vec::new();
        let mut cur = "input".to_string();
        let mut k = 0;
        for (i, l) in self.layers.iter().enumerate() {
            let out = if i + 1 == self.layers.len() { "output".to_string() } else { format!("t{i}") };
            let mut node =
                pb::NodeProto { output: vec![out.clone()], name: format!("n{i}"), ..Default::default() };
            let mut weights = |node: &mut pb::NodeProto| -> anyhow::Result<()> {
                for (j, suffix) in ["w", "b"].into_iter().enumerate() {
                    let t = &p[k + j];
                    let name = format!("p{}_{suffix}", k / 2);
                    initializers.push(pb::TensorProto {
                        name: name.clone(),
                        dims: t.dims().iter().map(|&d| d as i64).collect(),
                        data_type: pb::tensor_proto::DataType::Float as i32,
                        float_data: t.flatten_all()?.to_vec1::<f32>()?,
                        ..Default::default()
                    });
                    node.input.push(name);
                }
                k += 2;
                Ok(())
            };
            node.input.push(cur.clone());
            match *l {
                Layer::Conv { kernel, stride, pad, .. } => {
                    node.op_type = "Conv".into();
                    weights(&mut node)?;
                    let (kk, s, pd) = (kernel as i64, stride as i64, pad as i64);
                    node.attribute = vec![
                        ints("kernel_shape", &[kk, kk]),
                        ints("strides", &[s, s]),
                        ints("pads", &[pd, pd, pd, pd]),
                    ];
                }
                Layer::Relu => node.op_type = "Relu".into(),
                Layer::MaxPool2 => {
                    node.op_type = "MaxPool".into();
                    node.attribute = vec![ints("kernel_shape", &[2, 2]), ints("strides", &[2, 2])];
                }
                Layer::Flatten => {
                    node.op_type = "Flatten".into();
                    node.attribute = vec![int("axis", 1)];
                }
                Layer::Dense { .. } => {
                    node.op_type = "Gemm".into();
                    weights(&mut node)?;
                    node.attribute = vec![int("transB", 1)];
                }
            }
            nodes.push(node);
            cur = out;
        }
        let (c, h, w) = self.input;
        let out_dims: Vec<usize> = match out_shape {
            Shape::Image(c, h, w) => vec![1, c, h, w],
            Shape::Flat(n) => vec![1, n],
        };
        let model = pb::ModelProto {
            ir_version: 8,
            opset_import: vec![pb::OperatorSetIdProto { domain: String::new(), version: 13 }],
            producer_name: "sang".into(),
            producer_version: env!("CARGO_PKG_VERSION").into(),
            graph: Some(pb::GraphProto {
                name: "sang".into(),
                node: nodes,
                initializer: initializers,
                input: vec![value_info("input", &[1, c, h, w])],
                output: vec![value_info("output", &out_dims)],
                ..Default::default()
            }),
            metadata_props: metadata
                .iter()
                .map(|(k, v)| pb::StringStringEntryProto { key: k.clone(), value: v.clone() })
                .collect(),
            ..Default::default()
        };
        Ok(model.encode_to_vec())
    }
}

/// Copies `vars` out as plain tensors (detached).
pub fn tensors_of(vars: &[Var]) -> Vec<Tensor> {
    vars.iter().map(|v| v.as_tensor().clone()).collect()
}

/// Parameters back from an exported model's initializers (for resuming and tests).
pub fn onnx_initializers(bytes: &[u8], dev: &Device) -> anyhow::Result<Vec<Tensor>> {
    let model = pb::ModelProto::decode(bytes).context("decoding ONNX")?;
    let graph = model.graph.context("ONNX model without a graph")?;
    let mut inits = graph.initializer;
    inits.sort_by_key(|t| {
        let (layer, kind) = t.name.trim_start_matches('p').split_once('_').unwrap_or(("0", "w"));
        (layer.parse::<usize>().unwrap_or(usize::MAX), kind != "w")
    });
    inits
        .into_iter()
        .map(|t| {
            let dims: Vec<usize> = t.dims.iter().map(|&d| d as usize).collect();
            Ok(Tensor::from_vec(t.float_data, dims.as_slice(), dev)?)
        })
        .collect()
}
