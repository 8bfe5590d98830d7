//! GROWL weights: fixed-size per-member arrays, read from (and written to) safetensors with metadata.
//!
//! File layout: for member `m` (0-based) the tensors `members.{m}.{suffix}` of [`TENSORS`], all F32,
//! weights in PyTorch's `Linear` convention `[out, in]`. The inputs of `sage*.weight` are
//! `[self ‖ neighbour mean]`, those of `pred1.weight` are `[h_i ‖ h_j ‖ e_ij]`. The metadata keys
//! written by [`GrowlModel::to_safetensors_bytes`] describe the architecture; the reader checks every one
//! it depends on and keeps the rest (training data, commit, ...) for reports.

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use safetensors::{Dtype, SafeTensors};

use super::{
    Aggregator, GraphSpec, GrowlError, Orientation, EDGE_FEATURES, EMBED, FORMAT, HIDDEN, MAX_MEMBERS,
    NODE_FEATURES, SCALE_RULE, SCALE_RULE_SPACING,
};

const PRED_IN: usize = 2 * EMBED + EDGE_FEATURES;

/// Tensor suffixes and shapes of one member, in file order.
pub const TENSORS: [(&str, &[usize]); 8] = [
    ("sage1.weight", &[EMBED, 2 * NODE_FEATURES]),
    ("sage1.bias", &[EMBED]),
    ("sage2.weight", &[EMBED, 2 * EMBED]),
    ("sage2.bias", &[EMBED]),
    ("pred1.weight", &[HIDDEN, PRED_IN]),
    ("pred1.bias", &[HIDDEN]),
    ("pred2.weight", &[1, HIDDEN]),
    ("pred2.bias", &[1]),
];

/// The full tensor names of member `m`, in [`TENSORS`] order.
pub fn tensor_names(member: usize) -> [String; 8] {
    TENSORS.map(|(s, _)| format!("members.{member}.{s}"))
}

/// The shape of a tensor suffix, or None for an unknown one.
pub fn tensor_shape(suffix: &str) -> Option<&'static [usize]> {
    TENSORS.iter().find(|(s, _)| *s == suffix).map(|(_, shape)| *shape)
}

/// One member's weights (a GraphSAGE encoder and a link predictor), `[out][in]` as in the file.
#[derive(Debug, Clone, PartialEq)]
pub struct MemberWeights {
    pub sage1_w: [[f32; 2 * NODE_FEATURES]; EMBED],
    pub sage1_b: [f32; EMBED],
    pub sage2_w: [[f32; 2 * EMBED]; EMBED],
    pub sage2_b: [f32; EMBED],
    pub pred1_w: [[f32; PRED_IN]; HIDDEN],
    pub pred1_b: [f32; HIDDEN],
    pub pred2_w: [f32; HIDDEN],
    pub pred2_b: f32,
}

impl Default for MemberWeights {
    fn default() -> Self {
        Self {
            sage1_w: [[0.0; 2 * NODE_FEATURES]; EMBED],
            sage1_b: [0.0; EMBED],
            sage2_w: [[0.0; 2 * EMBED]; EMBED],
            sage2_b: [0.0; EMBED],
            pred1_w: [[0.0; PRED_IN]; HIDDEN],
            pred1_b: [0.0; HIDDEN],
            pred2_w: [0.0; HIDDEN],
            pred2_b: 0.0,
        }
    }
}

impl MemberWeights {
    /// The values of tensor `suffix`, row-major (None for an unknown suffix).
    pub fn tensor(&self, suffix: &str) -> Option<Vec<f32>> {
        Some(match suffix {
            "sage1.weight" => self.sage1_w.iter().flatten().copied().collect(),
            "sage1.bias" => self.sage1_b.to_vec(),
            "sage2.weight" => self.sage2_w.iter().flatten().copied().collect(),
            "sage2.bias" => self.sage2_b.to_vec(),
            "pred1.weight" => self.pred1_w.iter().flatten().copied().collect(),
            "pred1.bias" => self.pred1_b.to_vec(),
            "pred2.weight" => self.pred2_w.to_vec(),
            "pred2.bias" => vec![self.pred2_b],
            _ => return None,
        })
    }

    /// Sets tensor `suffix` from row-major values; fails on an unknown suffix or a wrong length.
    pub fn set_tensor(&mut self, suffix: &str, values: &[f32]) -> Result<(), GrowlError> {
        let shape = tensor_shape(suffix).ok_or_else(|| GrowlError::MissingTensor(suffix.to_owned()))?;
        if values.len() != shape.iter().product::<usize>() {
            return Err(GrowlError::WrongShape {
                name: suffix.to_owned(),
                got: vec![values.len()],
                expected: shape.to_vec(),
            });
        }
        fn fill_rows<const C: usize>(rows: &mut [[f32; C]], v: &[f32]) {
            for (row, chunk) in rows.iter_mut().zip(v.chunks_exact(C)) {
                row.copy_from_slice(chunk);
            }
        }
        match suffix {
            "sage1.weight" => fill_rows(&mut self.sage1_w, values),
            "sage1.bias" => self.sage1_b.copy_from_slice(values),
            "sage2.weight" => fill_rows(&mut self.sage2_w, values),
            "sage2.bias" => self.sage2_b.copy_from_slice(values),
            "pred1.weight" => fill_rows(&mut self.pred1_w, values),
            "pred1.bias" => self.pred1_b.copy_from_slice(values),
            "pred2.weight" => self.pred2_w.copy_from_slice(values),
            _ => self.pred2_b = values[0],
        }
        Ok(())
    }

    fn all_finite(&self) -> Option<&'static str> {
        TENSORS
            .iter()
            .map(|(s, _)| *s)
            .find(|s| self.tensor(s).is_some_and(|v| v.iter().any(|x| !x.is_finite())))
    }
}

/// A GROWL model: 1 (GROWL) to [`MAX_MEMBERS`] (iGROWL: 5) members and how frames become graphs.
#[derive(Debug, Clone, PartialEq)]
pub struct GrowlModel {
    members: Vec<MemberWeights>,
    spec: GraphSpec,
    metadata: BTreeMap<String, String>,
}

impl GrowlModel {
    /// A model from weights in memory. `metadata` is kept for reports; the architecture keys are
    /// (re)written from `members` and `spec` when saving.
    pub fn new(
        members: Vec<MemberWeights>,
        spec: GraphSpec,
        metadata: BTreeMap<String, String>,
    ) -> Result<Self, GrowlError> {
        if members.is_empty() || members.len() > MAX_MEMBERS {
            return Err(GrowlError::BadMetadata {
                key: "members",
                value: members.len().to_string(),
                reason: format!("a model has 1 to {MAX_MEMBERS} members"),
            });
        }
        for (m, w) in members.iter().enumerate() {
            if let Some(s) = w.all_finite() {
                return Err(GrowlError::NonFiniteWeight { name: format!("members.{m}.{s}") });
            }
        }
        check_spec(&spec)?;
        Ok(Self { members, spec, metadata })
    }

    pub fn members(&self) -> &[MemberWeights] {
        &self.members
    }

    pub fn spec(&self) -> &GraphSpec {
        &self.spec
    }

    /// All metadata: what the file carried, plus the architecture keys.
    pub fn metadata(&self) -> BTreeMap<String, String> {
        let mut m = self.metadata.clone();
        m.extend(self.architecture_metadata());
        m
    }

    fn architecture_metadata(&self) -> Vec<(String, String)> {
        let s = &self.spec;
        let mut v = vec![
            ("format", FORMAT.to_owned()),
            ("members", self.members.len().to_string()),
            ("node_features", format!("{NODE_FEATURES}: x', y', cos theta, sin theta")),
            ("edge_features", format!("{EDGE_FEATURES}: distance/scale, distance m, effort angle rad")),
            ("embed", EMBED.to_string()),
            ("predictor_hidden", HIDDEN.to_string()),
            (
                "layers",
                format!("sage {}->{EMBED}->{EMBED} relu; mlp {PRED_IN}->{HIDDEN} relu ->1", NODE_FEATURES),
            ),
            ("aggregator", s.aggregator.name().to_owned()),
            ("message_passing", "fully connected, neighbours exclude self".to_owned()),
            ("symmetric_predictor", "mean of logits (i,j) and (j,i)".to_owned()),
            ("ensemble_vote", "rounded mean of member labels p>=0.5, ties no edge".to_owned()),
            ("orientation", s.orientation.name().to_owned()),
            ("scale_rule", s.scale_rule().to_owned()),
            ("scale_floor_m", s.scale_floor_m.to_string()),
        ];
        // Written only for the ablation, so files from before the option read back unchanged.
        if !s.use_orientation {
            v.push(("use_orientation", "false".to_owned()));
        }
        if let Aggregator::Gaussian { sigma_m } = s.aggregator {
            v.push(("aggregator_sigma_m", sigma_m.to_string()));
        }
        v.into_iter().map(|(k, v)| (k.to_owned(), v)).collect()
    }

    /// Reads a model from the bytes of a safetensors file.
    pub fn from_safetensors_bytes(bytes: &[u8]) -> Result<Self, GrowlError> {
        let (_, header) = SafeTensors::read_metadata(bytes).map_err(|e| GrowlError::Format(e.to_string()))?;
        let meta: BTreeMap<String, String> =
            header.metadata().clone().unwrap_or_default().into_iter().collect();
        let tensors = SafeTensors::deserialize(bytes).map_err(|e| GrowlError::Format(e.to_string()))?;

        let get = |key: &'static str| meta.get(key).ok_or(GrowlError::MissingMetadata(key));
        let bad = |key: &'static str, value: &str, reason: &str| GrowlError::BadMetadata {
            key,
            value: value.to_owned(),
            reason: reason.to_owned(),
        };
        let format = get("format")?;
        if format != FORMAT {
            return Err(bad("format", format, &format!("expected {FORMAT}")));
        }
        let expect_leading = |key: &'static str, want: usize| -> Result<(), GrowlError> {
            let v = get(key)?;
            let lead = v.split(':').next().unwrap_or("").trim();
            match lead.parse::<usize>() {
                Ok(x) if x == want => Ok(()),
                _ => Err(bad(key, v, &format!("this build's inference is compiled for {want}"))),
            }
        };
        expect_leading("node_features", NODE_FEATURES)?;
        expect_leading("edge_features", EDGE_FEATURES)?;
        expect_leading("embed", EMBED)?;
        expect_leading("predictor_hidden", HIDDEN)?;
        let members_s = get("members")?;
        let count = match members_s.parse::<usize>() {
            Ok(c) if (1..=MAX_MEMBERS).contains(&c) => c,
            _ => return Err(bad("members", members_s, &format!("expected 1 to {MAX_MEMBERS}"))),
        };
        let orientation_s = get("orientation")?;
        let orientation: Orientation =
            orientation_s.parse().map_err(|_| bad("orientation", orientation_s, "expected body or head"))?;
        let rule = get("scale_rule")?;
        let spacing_normalised = match rule.as_str() {
            SCALE_RULE => false,
            SCALE_RULE_SPACING => true,
            _ => {
                return Err(bad(
                    "scale_rule",
                    rule,
                    &format!("expected {SCALE_RULE} or {SCALE_RULE_SPACING}"),
                ))
            }
        };
        let floor_s = get("scale_floor_m")?;
        let scale_floor_m = match floor_s.parse::<f32>() {
            Ok(f) if f.is_finite() && f > 0.0 => f,
            _ => return Err(bad("scale_floor_m", floor_s, "expected a positive number of metres")),
        };
        let agg_s = get("aggregator")?;
        let aggregator = match agg_s.as_str() {
            "mean" => Aggregator::Mean,
            "gaussian" => {
                let sig_s = get("aggregator_sigma_m")?;
                match sig_s.parse::<f32>() {
                    Ok(s) if s.is_finite() && s > 0.0 => Aggregator::Gaussian { sigma_m: s },
                    _ => {
                        return Err(bad("aggregator_sigma_m", sig_s, "expected a positive number of metres"))
                    }
                }
            }
            _ => return Err(bad("aggregator", agg_s, "expected mean or gaussian")),
        };

        let use_orientation = match meta.get("use_orientation").map(String::as_str) {
            None | Some("true") => true,
            Some("false") => false,
            Some(v) => return Err(bad("use_orientation", v, "expected true or false")),
        };

        let mut members = Vec::with_capacity(count);
        for m in 0..count {
            let mut w = MemberWeights::default();
            for ((suffix, shape), name) in TENSORS.iter().zip(tensor_names(m)) {
                let view = tensors.tensor(&name).map_err(|_| GrowlError::MissingTensor(name.clone()))?;
                if view.dtype() != Dtype::F32 {
                    return Err(GrowlError::WrongDtype { name, got: format!("{:?}", view.dtype()) });
                }
                if view.shape() != *shape {
                    return Err(GrowlError::WrongShape {
                        name,
                        got: view.shape().to_vec(),
                        expected: shape.to_vec(),
                    });
                }
                let values: Vec<f32> = view
                    .data()
                    .chunks_exact(4)
                    .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                    .collect();
                if values.iter().any(|x| !x.is_finite()) {
                    return Err(GrowlError::NonFiniteWeight { name });
                }
                w.set_tensor(suffix, &values)?;
            }
            members.push(w);
        }
        Self::new(
            members,
            GraphSpec { orientation, aggregator, scale_floor_m, use_orientation, spacing_normalised },
            meta,
        )
    }

    /// Reads a model from a safetensors file (start-up only: it allocates).
    pub fn from_file(path: impl AsRef<Path>) -> Result<Self, GrowlError> {
        let path = path.as_ref();
        let bytes = std::fs::read(path)
            .map_err(|source| GrowlError::Io { path: path.display().to_string(), source })?;
        Self::from_safetensors_bytes(&bytes)
    }

    /// The model as safetensors bytes, with the architecture keys and the kept metadata.
    pub fn to_safetensors_bytes(&self) -> Result<Vec<u8>, GrowlError> {
        let mut data: Vec<(String, Vec<u8>, Vec<usize>)> = Vec::new();
        for (m, w) in self.members.iter().enumerate() {
            for ((suffix, shape), name) in TENSORS.iter().zip(tensor_names(m)) {
                let values = w.tensor(suffix).unwrap_or_default();
                let bytes = values.iter().flat_map(|x| x.to_le_bytes()).collect();
                data.push((name, bytes, shape.to_vec()));
            }
        }
        let mut views = Vec::with_capacity(data.len());
        for (name, bytes, shape) in &data {
            let view = safetensors::tensor::TensorView::new(Dtype::F32, shape.clone(), bytes)
                .map_err(|e| GrowlError::Format(e.to_string()))?;
            views.push((name.clone(), view));
        }
        let meta: HashMap<String, String> = self.metadata().into_iter().collect();
        safetensors::serialize(views, Some(meta)).map_err(|e| GrowlError::Format(e.to_string()))
    }
}

fn check_spec(spec: &GraphSpec) -> Result<(), GrowlError> {
    if !(spec.scale_floor_m.is_finite() && spec.scale_floor_m > 0.0) {
        return Err(GrowlError::BadMetadata {
            key: "scale_floor_m",
            value: spec.scale_floor_m.to_string(),
            reason: "expected a positive number of metres".to_owned(),
        });
    }
    if let Aggregator::Gaussian { sigma_m } = spec.aggregator {
        if !(sigma_m.is_finite() && sigma_m > 0.0) {
            return Err(GrowlError::BadMetadata {
                key: "aggregator_sigma_m",
                value: sigma_m.to_string(),
                reason: "expected a positive number of metres".to_owned(),
            });
        }
    }
    Ok(())
}
