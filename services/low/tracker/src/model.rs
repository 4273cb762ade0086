//! The ONNX model behind a policy: ONNX Runtime loaded at run time (`ort`, `load-dynamic`), the tensor
//! contract checked against the spec, preallocated input tensors written in place every tick.

use crate::spec::TensorSpec;
use crate::TrackerError;
use rt_onnx::ort::session::Session;
use rt_onnx::ort::value::{Tensor, TensorElementType};
use rt_onnx::{OnnxError, SessionConfig};
use std::collections::HashMap;
use std::path::Path;

/// Loads ONNX Runtime from `ORT_DYLIB_PATH` once per process (`rt_onnx::init_runtime`).
pub fn init_runtime() -> Result<&'static rt_onnx::ort::environment::Environment, TrackerError> {
    rt_onnx::init_runtime().map_err(|e| TrackerError::Runtime(e.to_string()))
}

/// `rt_onnx`'s error as the tracker's: a session step names the model, the rest is the runtime.
fn onnx_error(model: &str, e: OnnxError) -> TrackerError {
    match e {
        OnnxError::Session { .. } => TrackerError::Model { model: model.to_string(), message: e.to_string() },
        e => TrackerError::Runtime(e.to_string()),
    }
}

/// A loaded model with its input tensors and output buffers.
pub struct Model {
    session: Session,
    path: String,
    /// Input tensors in the session's input order.
    inputs: Vec<Tensor<f32>>,
    /// Session input index of each spec input.
    spec_input_slot: Vec<usize>,
    /// Copies of the spec outputs after the last run, spec order.
    outputs: Vec<Vec<f32>>,
    output_names: Vec<String>,
    metadata: HashMap<String, String>,
}

fn dims_match(expected: &[i64], found: &[i64]) -> bool {
    expected.len() == found.len() && expected.iter().zip(found).all(|(e, f)| *f < 0 || e == f)
}

impl Model {
    /// Loads `path` and checks that every spec tensor exists with the expected shape and f32 type, and that every
    /// model input is in the spec. Single-threaded (intra/inter op 1): the tracker shares a small machine.
    pub fn load(path: &Path, spec_inputs: &[TensorSpec], spec_outputs: &[TensorSpec]) -> Result<Self, TrackerError> {
        init_runtime()?;
        let p = path.display().to_string();
        if !path.exists() {
            return Err(TrackerError::Model { model: p, message: "file not found (run scripts/setup for holosoma's models)".into() });
        }
        let merr = |m: String| TrackerError::Model { model: p.clone(), message: m };
        // Single-threaded (intra/inter op 1): the tracker shares a small machine.
        let session = rt_onnx::build_session(path, SessionConfig { intra_threads: 1, inter_threads: 1 }).map_err(|e| onnx_error(&p, e))?;

        let describe = |outlets: &[rt_onnx::ort::value::Outlet]| -> String {
            rt_onnx::outlet_shapes(outlets).iter().map(|(name, shape)| format!("{name} {shape:?}")).collect::<Vec<_>>().join(", ")
        };
        let check = |kind: &str, spec: &TensorSpec, outlets: &[rt_onnx::ort::value::Outlet]| -> Result<usize, TrackerError> {
            let Some(i) = outlets.iter().position(|o| o.name() == spec.name) else {
                return Err(TrackerError::Contract {
                    model: p.clone(),
                    tensor: spec.name.clone(),
                    expected: format!("{kind} of shape {:?}", spec.shape),
                    found: format!("no such {kind}; the model has {kind}s: {}", describe(outlets)),
                });
            };
            let dt = outlets[i].dtype();
            let found: Vec<i64> = dt.tensor_shape().map(|s| s.to_vec()).unwrap_or_default();
            if dt.tensor_type() != Some(TensorElementType::Float32) || !dims_match(&spec.shape, &found) {
                return Err(TrackerError::Contract {
                    model: p.clone(),
                    tensor: spec.name.clone(),
                    expected: format!("{kind} f32 {:?}", spec.shape),
                    found: format!("{:?} {:?}", dt.tensor_type(), found),
                });
            }
            Ok(i)
        };
        let mut spec_input_slot = Vec::new();
        for s in spec_inputs {
            spec_input_slot.push(check("input", s, session.inputs())?);
        }
        for (i, o) in session.inputs().iter().enumerate() {
            if !spec_input_slot.contains(&i) {
                return Err(TrackerError::Contract {
                    model: p.clone(),
                    tensor: o.name().to_string(),
                    expected: "every model input listed in the spec's [[input]]".into(),
                    found: format!("model input '{}' {:?} is not in the spec", o.name(), o.dtype().tensor_shape().map(|s| s.to_vec())),
                });
            }
        }
        for s in spec_outputs {
            check("output", s, session.outputs())?;
        }
        let mut inputs = Vec::new();
        for o in session.inputs() {
            let spec = &spec_inputs[spec_input_slot.iter().position(|&k| k == inputs.len()).expect("every input mapped")];
            let _ = o;
            let shape: Vec<i64> = spec.shape.clone();
            let t = Tensor::from_array((shape, vec![0f32; spec.len()].into_boxed_slice())).map_err(|e| merr(format!("tensor: {e}")))?;
            inputs.push(t);
        }
        let metadata = rt_onnx::read_metadata(&session);
        Ok(Self {
            session,
            path: p,
            inputs,
            spec_input_slot,
            outputs: spec_outputs.iter().map(|s| vec![0f32; s.len()]).collect(),
            output_names: spec_outputs.iter().map(|s| s.name.clone()).collect(),
            metadata,
        })
    }

    /// The model file.
    pub fn path(&self) -> &str {
        &self.path
    }

    /// The data of spec input `i` (written in place before [`Model::run`]).
    #[inline]
    pub fn input_mut(&mut self, i: usize) -> &mut [f32] {
        self.inputs[self.spec_input_slot[i]].extract_tensor_mut().1
    }

    /// The data of spec input `i`.
    #[inline]
    pub fn input(&self, i: usize) -> &[f32] {
        self.inputs[self.spec_input_slot[i]].extract_tensor().1
    }

    /// Output `i` (spec order) of the last run.
    #[inline]
    pub fn output(&self, i: usize) -> &[f32] {
        &self.outputs[i]
    }

    /// Copies output `out` (spec order) into spec input `inp` (recurrent state).
    #[inline]
    pub fn feed_back(&mut self, out: usize, inp: usize) {
        let slot = self.spec_input_slot[inp];
        self.inputs[slot].extract_tensor_mut().1.copy_from_slice(&self.outputs[out]);
    }

    /// A metadata_props value.
    pub fn metadata(&self, key: &str) -> Option<&str> {
        self.metadata.get(key).map(String::as_str)
    }

    /// Runs the model on the current inputs and copies the spec outputs.
    #[inline]
    pub fn run(&mut self) -> Result<(), TrackerError> {
        let inputs = &self.inputs;
        let res = match inputs.len() {
            1 => self.session.run([(&inputs[0]).into()]),
            2 => self.session.run([(&inputs[0]).into(), (&inputs[1]).into()]),
            3 => self.session.run([(&inputs[0]).into(), (&inputs[1]).into(), (&inputs[2]).into()]),
            4 => self.session.run([(&inputs[0]).into(), (&inputs[1]).into(), (&inputs[2]).into(), (&inputs[3]).into()]),
            n => return Err(TrackerError::Model { model: self.path.clone(), message: format!("{n} inputs: at most 4 supported") }),
        };
        let outs = res.map_err(|e| TrackerError::Model { model: self.path.clone(), message: format!("inference failed: {e}") })?;
        for (buf, name) in self.outputs.iter_mut().zip(&self.output_names) {
            let v = outs
                .get(name.as_str())
                .ok_or_else(|| TrackerError::Model { model: self.path.clone(), message: format!("output '{name}' missing") })?;
            let (_, data) = v
                .try_extract_tensor::<f32>()
                .map_err(|e| TrackerError::Model { model: self.path.clone(), message: format!("output '{name}': {e}") })?;
            if data.len() != buf.len() {
                return Err(TrackerError::Model {
                    model: self.path.clone(),
                    message: format!("output '{name}' has {} elements, expected {}", data.len(), buf.len()),
                });
            }
            buf.copy_from_slice(data);
        }
        Ok(())
    }
}
