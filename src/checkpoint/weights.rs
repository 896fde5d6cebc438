//! Named tensors in and out of a burn module, and the safetensors files that hold
//! them. A parameter's name is its module path (`layers.0.root`), so a file can be
//! read by any safetensors reader and checked by name and shape on load.

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use anyhow::{Context, Result, anyhow, bail};
use burn::module::{Module, ModuleMapper, ModuleVisitor, Param};
use burn::tensor::{Tensor, TensorData};
use safetensors::{Dtype, SafeTensors, tensor::TensorView};
use sha2::{Digest, Sha256};

/// A float tensor on the host.
#[derive(Debug, Clone, PartialEq)]
pub struct NamedTensor {
    pub name: String,
    pub shape: Vec<usize>,
    pub values: Vec<f32>,
}

/// The dotted path of the module being visited.
#[derive(Debug, Default, Clone)]
pub struct PathStack(Vec<String>);

impl PathStack {
    pub fn enter(&mut self, name: &str) {
        self.0.push(name.to_string());
    }

    pub fn exit(&mut self) {
        self.0.pop();
    }

    pub fn current(&self) -> String {
        self.0.join(".")
    }
}

/// Every float parameter of `module`, in visit order.
pub fn collect<M: Module>(module: &M) -> Vec<NamedTensor> {
    struct Collector {
        path: PathStack,
        out: Vec<NamedTensor>,
    }
    impl ModuleVisitor for Collector {
        fn enter_module(&mut self, name: &str, _: &str) {
            self.path.enter(name);
        }
        fn exit_module(&mut self, _: &str, _: &str) {
            self.path.exit();
        }
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            let t = param.val();
            self.out.push(NamedTensor {
                name: self.path.current(),
                shape: t.dims().to_vec(),
                values: t.into_data().try_into_vec::<f32>().expect("f32 parameters"),
            });
        }
    }
    let mut c = Collector {
        path: PathStack::default(),
        out: Vec::new(),
    };
    module.visit(&mut c);
    c.out
}

/// Replaces every float parameter of `module` by the tensor of the same name.
/// Fails, naming the tensor, on a missing name, a shape mismatch or an extra name.
pub fn assign<M: Module>(module: M, tensors: &[NamedTensor]) -> Result<M> {
    struct Loader<'a> {
        path: PathStack,
        by_name: HashMap<&'a str, &'a NamedTensor>,
        used: usize,
        errors: Vec<String>,
    }
    impl ModuleMapper for Loader<'_> {
        fn enter_module(&mut self, name: &str, _: &str) {
            self.path.enter(name);
        }
        fn exit_module(&mut self, _: &str, _: &str) {
            self.path.exit();
        }
        fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
            let name = self.path.current();
            let (id, old, mapper) = param.consume();
            let Some(t) = self.by_name.get(name.as_str()) else {
                self.errors.push(format!("tensor {name:?} is missing"));
                return Param::from_mapped_value(id, old, mapper);
            };
            if t.shape != old.dims() {
                self.errors.push(format!(
                    "tensor {name:?} has shape {:?}, the model expects {:?}",
                    t.shape,
                    old.dims()
                ));
                return Param::from_mapped_value(id, old, mapper);
            }
            self.used += 1;
            let device = old.device();
            let new =
                Tensor::<D>::from_data(TensorData::new(t.values.clone(), t.shape.clone()), &device);
            let new = if old.is_require_grad() {
                new.require_grad()
            } else {
                new
            };
            Param::from_mapped_value(id, new, mapper)
        }
    }
    let mut loader = Loader {
        path: PathStack::default(),
        by_name: tensors.iter().map(|t| (t.name.as_str(), t)).collect(),
        used: 0,
        errors: Vec::new(),
    };
    let module = module.map(&mut loader);
    if loader.used < tensors.len() && loader.errors.is_empty() {
        let expected: Vec<String> = collect(&module).into_iter().map(|t| t.name).collect();
        let extra: Vec<&str> = tensors
            .iter()
            .map(|t| t.name.as_str())
            .filter(|n| !expected.iter().any(|e| e == n))
            .collect();
        loader.errors.push(format!("unexpected tensors {extra:?}"));
    }
    if !loader.errors.is_empty() {
        bail!(
            "the weights do not fit this model: {}",
            loader.errors.join("; ")
        );
    }
    Ok(module)
}

/// Copies a trained network's weights into a larger one: every tensor of the same
/// shape as is, the old rows of the embedding, and the old columns of the
/// classifier. New classes keep their fresh initialisation.
pub fn grow<M: Module>(net: M, old: &[NamedTensor]) -> Result<M> {
    let mut tensors = collect(&net);
    for t in &mut tensors {
        let Some(o) = old.iter().find(|o| o.name == t.name) else {
            bail!(
                "--from: the trained run has no tensor {:?}: another architecture",
                t.name
            );
        };
        if o.shape == t.shape {
            t.values.clone_from(&o.values);
        } else if t.shape.len() == 2 && o.shape[1] == t.shape[1] && o.shape[0] <= t.shape[0] {
            // More rows: the embedding with new object classes.
            t.values[..o.values.len()].copy_from_slice(&o.values);
        } else if t.shape.len() == 2 && o.shape[0] == t.shape[0] && o.shape[1] <= t.shape[1] {
            // More columns: the classifier [in, classes] with new labels.
            let (cols_old, cols_new) = (o.shape[1], t.shape[1]);
            for r in 0..t.shape[0] {
                t.values[r * cols_new..r * cols_new + cols_old]
                    .copy_from_slice(&o.values[r * cols_old..(r + 1) * cols_old]);
            }
        } else if t.shape.len() == 1 && o.shape[0] <= t.shape[0] {
            t.values[..o.values.len()].copy_from_slice(&o.values);
        } else {
            bail!(
                "--from: tensor {:?} is {:?} in the trained run and {:?} here",
                t.name,
                o.shape,
                t.shape
            );
        }
    }
    assign(net, &tensors)
}

/// SHA-256 over names, shapes and values, in name order: a checksum of content
/// that does not depend on how the file lays it out.
pub fn digest(tensors: &[NamedTensor]) -> String {
    let mut sorted: Vec<&NamedTensor> = tensors.iter().collect();
    sorted.sort_by(|a, b| a.name.cmp(&b.name));
    let mut h = Sha256::new();
    for t in sorted {
        h.update(t.name.as_bytes());
        h.update([0]);
        for d in &t.shape {
            h.update((*d as u64).to_le_bytes());
        }
        for v in &t.values {
            h.update(v.to_le_bytes());
        }
    }
    h.finalize().iter().map(|b| format!("{b:02x}")).collect()
}

/// Serialises tensors (f32, little-endian) and string metadata as safetensors.
pub fn to_safetensors(
    tensors: &[NamedTensor],
    metadata: BTreeMap<String, String>,
) -> Result<Vec<u8>> {
    let bytes: Vec<Vec<u8>> = tensors
        .iter()
        .map(|t| t.values.iter().flat_map(|v| v.to_le_bytes()).collect())
        .collect();
    let views = tensors
        .iter()
        .zip(&bytes)
        .map(|(t, b)| {
            Ok((
                t.name.clone(),
                TensorView::new(Dtype::F32, t.shape.clone(), b)?,
            ))
        })
        .collect::<Result<Vec<_>>>()?;
    let metadata: HashMap<String, String> = metadata.into_iter().collect();
    Ok(safetensors::serialize(views, Some(metadata))?)
}

/// Parses a safetensors file of f32 tensors; returns them in name order with the
/// metadata.
pub fn from_safetensors(
    bytes: &[u8],
    file: &Path,
) -> Result<(Vec<NamedTensor>, BTreeMap<String, String>)> {
    let st = SafeTensors::deserialize(bytes).map_err(|e| {
        anyhow!(
            "{}: not a readable safetensors file ({e}); it may be truncated or corrupt",
            file.display()
        )
    })?;
    let (_, meta) = SafeTensors::read_metadata(bytes)
        .with_context(|| format!("{}: unreadable safetensors header", file.display()))?;
    let metadata: BTreeMap<String, String> = meta
        .metadata()
        .clone()
        .unwrap_or_default()
        .into_iter()
        .collect();
    let mut out = Vec::new();
    let mut names: Vec<String> = st.names().into_iter().map(|s| s.to_string()).collect();
    names.sort();
    for name in names {
        let view = st.tensor(&name)?;
        if view.dtype() != Dtype::F32 {
            bail!(
                "{}: tensor {name:?} is {:?}, expected F32",
                file.display(),
                view.dtype()
            );
        }
        let values = view
            .data()
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        out.push(NamedTensor {
            name,
            shape: view.shape().to_vec(),
            values,
        });
    }
    Ok((out, metadata))
}
