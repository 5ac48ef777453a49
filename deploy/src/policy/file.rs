//! [`PolicyFile`]: a policy in memory, its shape checks, and its safetensors
//! serialization and verified parsing.

use super::meta::parse_meta;
use super::{
    bias_name, sha256_of_tensors, weight_name, write_atomic_bytes, PolicyError, PolicyMeta,
    METADATA_KEY, OBS_MEAN, OBS_STD,
};
use crate::action::NUM_ACTIONS;
use safetensors::tensor::{Dtype, SafeTensors, TensorView};
use std::collections::HashMap;
use std::path::Path;

/// A policy in memory: metadata, layers and normalizer.
#[derive(Debug, Clone, PartialEq)]
pub struct PolicyFile {
    /// Metadata (`sha256_of_tensors` is recomputed on write and checked on read).
    pub meta: PolicyMeta,
    /// `(weight [out, in] row-major, bias [out])` per layer.
    pub layers: Vec<(Vec<f32>, Vec<f32>)>,
    /// Normalizer mean `[obs_dim]`.
    pub obs_mean: Vec<f32>,
    /// Normalizer std `[obs_dim]` (> 0).
    pub obs_std: Vec<f32>,
}

impl PolicyFile {
    /// `(in, out)` of every layer, checking the chain, the observation dimension and
    /// the 12 actions.
    pub fn layer_dims(&self) -> Result<Vec<(usize, usize)>, PolicyError> {
        let layout = self.meta.validate()?;
        self.check_tensors(layout.dim())
    }

    fn check_tensors(&self, obs_dim: usize) -> Result<Vec<(usize, usize)>, PolicyError> {
        if self.layers.is_empty() {
            return Err(PolicyError::NoLayers);
        }
        let mut dims = Vec::with_capacity(self.layers.len());
        let mut n_in = obs_dim;
        for (i, (w, b)) in self.layers.iter().enumerate() {
            let n_out = b.len();
            if n_out == 0 {
                return Err(PolicyError::Shape {
                    name: bias_name(i),
                    shape: vec![0],
                    expected: "a non-empty bias".into(),
                });
            }
            if w.len() != n_out * n_in {
                if i == 0 && w.len() % n_out == 0 {
                    return Err(PolicyError::ObsDim {
                        obs_dim,
                        first_layer_in: w.len() / n_out,
                    });
                }
                return Err(PolicyError::Shape {
                    name: weight_name(i),
                    shape: vec![w.len()],
                    expected: format!("{n_out}×{n_in} = {} values", n_out * n_in),
                });
            }
            check_finite(&weight_name(i), w)?;
            check_finite(&bias_name(i), b)?;
            dims.push((n_in, n_out));
            n_in = n_out;
        }
        if n_in != NUM_ACTIONS {
            return Err(PolicyError::ActionDim(n_in));
        }
        for (name, v) in [(OBS_MEAN, &self.obs_mean), (OBS_STD, &self.obs_std)] {
            if v.len() != obs_dim {
                return Err(PolicyError::Shape {
                    name: name.into(),
                    shape: vec![v.len()],
                    expected: format!("[{obs_dim}] (observation dim)"),
                });
            }
            check_finite(name, v)?;
        }
        if let Some((index, &value)) = self.obs_std.iter().enumerate().find(|(_, s)| **s <= 0.0) {
            return Err(PolicyError::ObsStd { index, value });
        }
        Ok(dims)
    }

    /// SHA-256 of the tensors ([`policy`](super) module doc). Requires consistent shapes.
    pub fn compute_sha256(&self) -> Result<String, PolicyError> {
        let dims = self.layer_dims()?;
        Ok(self.sha_with_dims(&dims))
    }

    fn sha_with_dims(&self, dims: &[(usize, usize)]) -> String {
        let names: Vec<(String, String)> = (0..self.layers.len())
            .map(|i| (weight_name(i), bias_name(i)))
            .collect();
        let shapes: Vec<([usize; 2], [usize; 1])> =
            dims.iter().map(|&(i, o)| ([o, i], [o])).collect();
        let obs_shape = [self.obs_mean.len()];
        let mut items: Vec<(&str, &[usize], &[f32])> = Vec::new();
        for (k, (w, b)) in self.layers.iter().enumerate() {
            items.push((&names[k].0, &shapes[k].0, w));
            items.push((&names[k].1, &shapes[k].1, b));
        }
        items.push((OBS_MEAN, &obs_shape, &self.obs_mean));
        items.push((OBS_STD, &obs_shape, &self.obs_std));
        sha256_of_tensors(items)
    }

    /// Validate and serialize; the written `sha256_of_tensors` is recomputed (the
    /// in-memory value is ignored).
    pub fn to_bytes(&self) -> Result<Vec<u8>, PolicyError> {
        let dims = self.layer_dims()?;
        let mut meta = self.meta.clone();
        meta.sha256_of_tensors = self.sha_with_dims(&dims);
        let json = serde_json::to_string(&meta)
            .map_err(|e| PolicyError::InvalidMetadata(e.to_string()))?;
        let mut owned: Vec<(String, Vec<usize>, Vec<u8>)> = Vec::new();
        let le = |v: &[f32]| v.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>();
        for (i, ((w, b), &(n_in, n_out))) in self.layers.iter().zip(&dims).enumerate() {
            owned.push((weight_name(i), vec![n_out, n_in], le(w)));
            owned.push((bias_name(i), vec![n_out], le(b)));
        }
        owned.push((
            OBS_MEAN.into(),
            vec![self.obs_mean.len()],
            le(&self.obs_mean),
        ));
        owned.push((OBS_STD.into(), vec![self.obs_std.len()], le(&self.obs_std)));
        let views = owned
            .iter()
            .map(|(n, s, d)| Ok((n.as_str(), TensorView::new(Dtype::F32, s.clone(), d)?)))
            .collect::<Result<Vec<_>, safetensors::SafeTensorError>>()?;
        let info = HashMap::from([(METADATA_KEY.to_string(), json)]);
        Ok(safetensors::serialize(views, Some(info))?)
    }

    /// Write atomically: a temporary file in the same directory, fsync, rename, fsync
    /// of the directory. Readers see the old file or the new one, never a torn one.
    pub fn write_atomic(&self, path: impl AsRef<Path>) -> Result<(), PolicyError> {
        let bytes = self.to_bytes()?;
        write_atomic_bytes(path.as_ref(), &bytes)?;
        Ok(())
    }

    /// Read and verify a policy file.
    pub fn load(path: impl AsRef<Path>) -> Result<Self, PolicyError> {
        let bytes = std::fs::read(path.as_ref())?;
        Self::from_bytes(&bytes)
    }

    /// Parse and verify a policy file (every refusal listed in the [`policy`](super) module doc).
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, PolicyError> {
        let st = SafeTensors::deserialize(bytes)?;
        let (_, header) = SafeTensors::read_metadata(bytes)?;
        let json = header
            .metadata()
            .as_ref()
            .and_then(|m| m.get(METADATA_KEY))
            .ok_or(PolicyError::MissingMetadata)?;
        let meta = parse_meta(json)?;
        let layout = meta.validate()?;
        let obs_dim = layout.dim();

        // Tensor names: actor.0.. consecutive, plus the normalizer; nothing else.
        let mut n_layers = 0;
        while st.names().contains(&weight_name(n_layers).as_str()) {
            n_layers += 1;
        }
        if n_layers == 0 {
            return Err(PolicyError::NoLayers);
        }
        let mut expected: Vec<String> = (0..n_layers)
            .flat_map(|i| [weight_name(i), bias_name(i)])
            .collect();
        expected.push(OBS_MEAN.into());
        expected.push(OBS_STD.into());
        for name in st.names() {
            if !expected.iter().any(|e| e == name) {
                return Err(PolicyError::UnexpectedTensor(name.to_string()));
            }
        }
        let get = |name: &str, rank: usize| -> Result<(Vec<usize>, Vec<f32>), PolicyError> {
            let t = st
                .tensor(name)
                .map_err(|_| PolicyError::MissingTensor(name.to_string()))?;
            if t.dtype() != Dtype::F32 {
                return Err(PolicyError::WrongDtype {
                    name: name.to_string(),
                    dtype: format!("{:?}", t.dtype()),
                });
            }
            if t.shape().len() != rank {
                return Err(PolicyError::Shape {
                    name: name.to_string(),
                    shape: t.shape().to_vec(),
                    expected: format!("rank {rank}"),
                });
            }
            let data: Vec<f32> = t
                .data()
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect();
            Ok((t.shape().to_vec(), data))
        };

        let mut layers = Vec::with_capacity(n_layers);
        let mut n_in = obs_dim;
        for i in 0..n_layers {
            let (ws, w) = get(&weight_name(i), 2)?;
            let (bs, b) = get(&bias_name(i), 1)?;
            let (n_out, w_in) = (ws[0], ws[1]);
            if bs[0] != n_out {
                return Err(PolicyError::Shape {
                    name: bias_name(i),
                    shape: bs,
                    expected: format!("[{n_out}] (rows of {})", weight_name(i)),
                });
            }
            if w_in != n_in {
                if i == 0 {
                    return Err(PolicyError::ObsDim {
                        obs_dim,
                        first_layer_in: w_in,
                    });
                }
                return Err(PolicyError::Shape {
                    name: weight_name(i),
                    shape: ws,
                    expected: format!("[_, {n_in}] (outputs of layer {})", i - 1),
                });
            }
            layers.push((w, b));
            n_in = n_out;
        }
        if n_in != NUM_ACTIONS {
            return Err(PolicyError::ActionDim(n_in));
        }
        let (ms, obs_mean) = get(OBS_MEAN, 1)?;
        let (ss, obs_std) = get(OBS_STD, 1)?;
        for (name, s) in [(OBS_MEAN, ms), (OBS_STD, ss)] {
            if s[0] != obs_dim {
                return Err(PolicyError::Shape {
                    name: name.into(),
                    shape: s,
                    expected: format!("[{obs_dim}] (observation dim)"),
                });
            }
        }
        let file = PolicyFile {
            meta,
            layers,
            obs_mean,
            obs_std,
        };
        let dims = file.check_tensors(obs_dim)?;
        let computed = file.sha_with_dims(&dims);
        if computed != file.meta.sha256_of_tensors {
            return Err(PolicyError::ShaMismatch {
                stored: file.meta.sha256_of_tensors.clone(),
                computed,
            });
        }
        Ok(file)
    }
}

fn check_finite(name: &str, v: &[f32]) -> Result<(), PolicyError> {
    match v.iter().position(|x| !x.is_finite()) {
        Some(index) => Err(PolicyError::NonFinite {
            name: name.to_string(),
            index,
        }),
        None => Ok(()),
    }
}
