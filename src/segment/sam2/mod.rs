//! SAM 2 through ONNX Runtime (ort, `load-dynamic`): an image encoder and a prompt-driven
//! mask decoder, as exported by samexporter or by ONNX Runtime's own SAM 2 exporter. No
//! weights ship with Hydra: `[segment.sam2]` names the files (README: how to make them).

pub mod error;
pub mod frame;
pub mod prompts;

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use ort::session::Session;
use ort::value::{DynTensor, Tensor, TensorElementType, ValueType};
use serde::Deserialize;

pub use error::Sam2Error;
pub use frame::{Fit, Placement, Rgb};
pub use prompts::Prompt;

fn err(msg: impl Into<String>) -> Sam2Error {
    Sam2Error(msg.into())
}

/// `[segment.sam2]`.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Sam2Config {
    /// Image encoder `.onnx`.
    pub encoder: Option<PathBuf>,
    /// Mask decoder `.onnx`.
    pub decoder: Option<PathBuf>,
    /// libonnxruntime.so: a path, or `auto` (ORT_DYLIB_PATH, then `onnxruntime/` in the
    /// build's target folder, where tests/setup-onnxruntime.sh puts it).
    pub onnxruntime: String,
    /// `stretch` (SAM 2's transform) or `pad` (long side, zero padding).
    pub fit: Fit,
    /// Intra-op threads (0 = ONNX Runtime's choice).
    pub threads: usize,
}

impl Default for Sam2Config {
    fn default() -> Self {
        Self {
            encoder: None,
            decoder: None,
            onnxruntime: "auto".into(),
            fit: Fit::Stretch,
            threads: 0,
        }
    }
}

impl Sam2Config {
    pub fn configured(&self) -> bool {
        self.encoder.is_some() && self.decoder.is_some()
    }
}

/// Where `auto` looks for the library, in order.
fn library_candidates() -> Vec<PathBuf> {
    let mut c = Vec::new();
    if let Some(p) = std::env::var_os("ORT_DYLIB_PATH") {
        c.push(PathBuf::from(p));
    }
    if let Ok(exe) = std::env::current_exe() {
        // target/{debug,release}/hydra and target/debug/deps/<test>
        for up in exe.ancestors().skip(1).take(3) {
            c.push(up.join("onnxruntime/libonnxruntime.so"));
        }
    }
    c.push(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("target/onnxruntime/libonnxruntime.so"));
    c
}

static ENVIRONMENT: OnceLock<Result<(PathBuf, ort::environment::Environment), String>> =
    OnceLock::new();

/// Loads ONNX Runtime once per process; a missing or unusable library is an error naming it.
fn environment(setting: &str) -> Result<&'static ort::environment::Environment, Sam2Error> {
    let r = ENVIRONMENT.get_or_init(|| {
        let path = if setting == "auto" {
            library_candidates()
                .into_iter()
                .find(|p| p.is_file())
                .ok_or_else(|| {
                    format!(
                        "no libonnxruntime found (looked at ORT_DYLIB_PATH and {}); run \
                         tests/setup-onnxruntime.sh or set segment.sam2.onnxruntime",
                        library_candidates()
                            .iter()
                            .map(|p| p.display().to_string())
                            .collect::<Vec<_>>()
                            .join(", ")
                    )
                })?
        } else {
            PathBuf::from(setting)
        };
        if !path.is_file() {
            return Err(format!(
                "ONNX Runtime library {} does not exist",
                path.display()
            ));
        }
        let env = ort::init_from(&path)
            .map_err(|e| format!("cannot load ONNX Runtime from {}: {e}", path.display()))?
            .with_name("hydra")
            .build()
            .map_err(|e| format!("ONNX Runtime from {}: {e}", path.display()))?;
        Ok((path, env))
    });
    match r {
        Ok((_, env)) => Ok(env),
        Err(e) => Err(err(e.clone())),
    }
}

/// The role of each tensor, whatever the exporter named it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Role {
    Image,
    Feat0,
    Feat1,
    Embed,
    Coords,
    Labels,
    MaskIn,
    HasMask,
    OrigSize,
    Masks,
    Iou,
    LowRes,
}

/// samexporter's names, then ONNX Runtime's SAM 2 exporter's.
const NAMES: &[(&str, Role)] = &[
    ("image", Role::Image),
    ("high_res_feats_0", Role::Feat0),
    ("high_res_feats_1", Role::Feat1),
    ("image_embed", Role::Embed),
    ("image_features_0", Role::Feat0),
    ("image_features_1", Role::Feat1),
    ("image_embeddings", Role::Embed),
    ("point_coords", Role::Coords),
    ("point_labels", Role::Labels),
    ("mask_input", Role::MaskIn),
    ("input_masks", Role::MaskIn),
    ("has_mask_input", Role::HasMask),
    ("has_input_masks", Role::HasMask),
    ("orig_im_size", Role::OrigSize),
    ("original_image_size", Role::OrigSize),
    ("masks", Role::Masks),
    ("iou_predictions", Role::Iou),
    ("low_res_masks", Role::LowRes),
];

fn role(name: &str) -> Option<Role> {
    NAMES.iter().find(|(n, _)| *n == name).map(|&(_, r)| r)
}

struct Port {
    name: String,
    role: Role,
    ty: TensorElementType,
    shape: Vec<i64>,
}

fn ports(outlets: &[ort::value::Outlet], what: &str, path: &Path) -> Result<Vec<Port>, Sam2Error> {
    outlets
        .iter()
        .map(|o| {
            let role = role(o.name()).ok_or_else(|| {
                err(format!(
                    "{what} {}: {} `{}` is not a SAM 2 tensor this reader knows (expected the \
                     names of samexporter or of ONNX Runtime's SAM 2 exporter)",
                    path.display(),
                    if what.ends_with("input") {
                        "input"
                    } else {
                        "output"
                    },
                    o.name()
                ))
            })?;
            let (ty, shape) = match o.dtype() {
                ValueType::Tensor { ty, shape, .. } => (*ty, shape.to_vec()),
                other => {
                    return Err(err(format!(
                        "{what} {}: `{}` is {other:?}, not a tensor",
                        path.display(),
                        o.name()
                    )))
                }
            };
            Ok(Port {
                name: o.name().to_string(),
                role,
                ty,
                shape,
            })
        })
        .collect()
}

fn has(ports: &[Port], roles: &[Role]) -> bool {
    roles.iter().all(|r| ports.iter().any(|p| p.role == *r))
}

/// One image's encoder outputs, kept to prompt the decoder any number of times.
pub struct Embedding {
    pub placement: Placement,
    tensors: Vec<(Role, Vec<i64>, Vec<f32>)>,
}

impl Embedding {
    /// The encoder output of a role (shape, values): for tests and diagnostics.
    pub fn get(&self, name: &str) -> Option<(&[i64], &[f32])> {
        let r = role(name)?;
        self.tensors
            .iter()
            .find(|(t, _, _)| *t == r)
            .map(|(_, s, v)| (s.as_slice(), v.as_slice()))
    }
}

/// A mask on the image, the decoder's predicted IoU, and which of its masks it was.
#[derive(Clone, Debug)]
pub struct Sam2Mask {
    pub width: usize,
    pub height: usize,
    pub data: Vec<bool>,
    pub iou: f32,
    pub index: usize,
}

pub struct Sam2 {
    encoder: Session,
    decoder: Session,
    enc_in: Port,
    dec_in: Vec<Port>,
    dec_out: Vec<Port>,
    size: usize,
    fit: Fit,
}

fn session(
    env: &ort::environment::Environment,
    path: &Path,
    threads: usize,
) -> Result<Session, Sam2Error> {
    if !path.is_file() {
        return Err(err(format!("model {} does not exist", path.display())));
    }
    let e = |x: String| err(format!("model {}: {x}", path.display()));
    let mut b = Session::builder(env).map_err(|x| e(x.to_string()))?;
    if threads > 0 {
        b = b
            .with_intra_threads(threads)
            .map_err(|x| e(x.to_string()))?;
    }
    b.commit_from_file(path).map_err(|x| e(x.to_string()))
}

impl Sam2 {
    /// Loads both models (paths as given: the config resolves them at load).
    pub fn load(cfg: &Sam2Config) -> Result<Self, Sam2Error> {
        let (Some(enc), Some(dec)) = (&cfg.encoder, &cfg.decoder) else {
            return Err(err(
                "segment.sam2.encoder and segment.sam2.decoder must both be set",
            ));
        };
        let fit = cfg.fit;
        let env = environment(&cfg.onnxruntime)?;
        let encoder = session(env, enc, cfg.threads)?;
        let decoder = session(env, dec, cfg.threads)?;
        let enc_inputs = ports(encoder.inputs(), "encoder input", enc)?;
        let enc_outputs = ports(encoder.outputs(), "encoder output", enc)?;
        let dec_in = ports(decoder.inputs(), "decoder input", dec)?;
        let dec_out = ports(decoder.outputs(), "decoder output", dec)?;
        let enc_in = match enc_inputs.as_slice() {
            [p] if p.role == Role::Image => p,
            _ => {
                return Err(err(format!(
                "encoder {}: expected one input `image` [1,3,S,S], found {:?} (is it the decoder?)",
                enc.display(),
                enc_inputs.iter().map(|p| &p.name).collect::<Vec<_>>()
            )))
            }
        };
        if !has(&enc_outputs, &[Role::Feat0, Role::Feat1, Role::Embed]) {
            return Err(err(format!(
                "encoder {}: outputs must be the image embedding and two high-resolution feature maps",
                enc.display()
            )));
        }
        let need = [
            Role::Feat0,
            Role::Feat1,
            Role::Embed,
            Role::Coords,
            Role::Labels,
            Role::MaskIn,
            Role::HasMask,
        ];
        if !has(&dec_in, &need) || !has(&dec_out, &[Role::Masks, Role::Iou]) {
            return Err(err(format!(
                "decoder {}: needs inputs (embedding, features, point_coords, point_labels, mask \
                 input, has-mask flag) and outputs masks, iou_predictions; found inputs {:?} \
                 (is it the encoder?)",
                dec.display(),
                dec_in.iter().map(|p| &p.name).collect::<Vec<_>>()
            )));
        }
        let s = &enc_in.shape;
        let size = match s.as_slice() {
            [_, 3, h, w] if h == w && *h > 0 => *h as usize,
            [_, 3, -1, -1] => 1024,
            _ => {
                return Err(err(format!(
                    "encoder {}: input shape {s:?} is not [1,3,S,S]",
                    enc.display()
                )))
            }
        };
        let enc_in = Port {
            name: enc_in.name.clone(),
            role: enc_in.role,
            ty: enc_in.ty,
            shape: enc_in.shape.clone(),
        };
        Ok(Self {
            encoder,
            decoder,
            enc_in,
            dec_in,
            dec_out,
            size,
            fit,
        })
    }

    pub fn input_size(&self) -> usize {
        self.size
    }

    pub fn placement(&self, width: usize, height: usize) -> Placement {
        Placement::new(width, height, self.size, self.fit)
    }

    /// Runs the encoder on one image.
    pub fn embed(&mut self, img: &Rgb) -> Result<Embedding, Sam2Error> {
        let placement = self.placement(img.width, img.height);
        let input = frame::preprocess(img, &placement);
        let s = self.size as i64;
        let t = Tensor::from_array((vec![1i64, 3, s, s], input)).map_err(|e| err(e.to_string()))?;
        let name = self.enc_in.name.clone();
        let out = self
            .encoder
            .run(vec![(name, t.upcast())])
            .map_err(|e| err(format!("encoder: {e}")))?;
        let mut tensors = Vec::new();
        for (name, value) in out.iter() {
            let Some(r) = role(name) else { continue };
            let (shape, data) = value
                .try_extract_tensor::<f32>()
                .map_err(|e| err(format!("encoder output `{name}`: {e}")))?;
            tensors.push((r, shape.to_vec(), data.to_vec()));
        }
        Ok(Embedding { placement, tensors })
    }

    /// Runs the decoder with a prompt and keeps its best mask by predicted IoU.
    pub fn segment(&mut self, emb: &Embedding, prompt: &Prompt) -> Result<Sam2Mask, Sam2Error> {
        let p = &emb.placement;
        let (coords, labels) = prompt.model_points(p)?;
        let n = labels.len() as i64;
        let low = (self.size / 4) as i64;
        let mut feeds: Vec<(String, DynTensor)> = Vec::new();
        for port in &self.dec_in {
            let v: DynTensor = match port.role {
                Role::Feat0 | Role::Feat1 | Role::Embed => {
                    let (_, shape, data) = emb
                        .tensors
                        .iter()
                        .find(|(r, _, _)| *r == port.role)
                        .ok_or_else(|| err(format!("the embedding has no `{}`", port.name)))?;
                    tensor_f32(shape.clone(), data.clone())?
                }
                Role::Coords => tensor_f32(vec![1, n, 2], coords.clone())?,
                Role::Labels => typed(port, vec![1, n], labels.iter().map(|&l| l as f64))?,
                Role::MaskIn => tensor_f32(vec![1, 1, low, low], vec![0.0; (low * low) as usize])?,
                Role::HasMask => typed(port, vec![1], [0.0])?,
                Role::OrigSize => typed(port, vec![2], [p.height as f64, p.width as f64])?,
                r => {
                    return Err(err(format!(
                        "decoder input `{}` has output role {r:?}",
                        port.name
                    )))
                }
            };
            feeds.push((port.name.clone(), v));
        }
        let full_size = self.dec_in.iter().any(|q| q.role == Role::OrigSize);
        let masks_name = &self
            .dec_out
            .iter()
            .find(|q| q.role == Role::Masks)
            .expect("checked")
            .name;
        let iou_name = &self
            .dec_out
            .iter()
            .find(|q| q.role == Role::Iou)
            .expect("checked")
            .name;
        let out = self
            .decoder
            .run(feeds)
            .map_err(|e| err(format!("decoder: {e}")))?;
        let (ms, masks) = out[masks_name.as_str()]
            .try_extract_tensor::<f32>()
            .map_err(|e| err(format!("decoder output `{masks_name}`: {e}")))?;
        let (_, iou) = out[iou_name.as_str()]
            .try_extract_tensor::<f32>()
            .map_err(|e| err(format!("decoder output `{iou_name}`: {e}")))?;
        let ms = ms.to_vec();
        let [_, m, h, w] = ms[..] else {
            return Err(err(format!(
                "decoder masks have shape {ms:?}, not [1,M,H,W]"
            )));
        };
        let (m, h, w) = (m as usize, h as usize, w as usize);
        if m == 0 || iou.len() < m || masks.len() < m * h * w {
            return Err(err(format!(
                "decoder returned {m} masks of {h}x{w} and {} IoU predictions",
                iou.len()
            )));
        }
        let (index, &best) = iou[..m]
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(b.1))
            .expect("m > 0");
        let plane = &masks[index * h * w..(index + 1) * h * w];
        let data = if full_size && h == p.height && w == p.width {
            plane.iter().map(|&v| v > 0.0).collect()
        } else if h == w {
            frame::mask_from_low_res(plane, h, p)
        } else {
            return Err(err(format!(
                "decoder masks are {w}x{h}: neither the image's {}x{} nor square low-resolution",
                p.width, p.height
            )));
        };
        Ok(Sam2Mask {
            width: p.width,
            height: p.height,
            data,
            iou: best,
            index,
        })
    }
}

fn tensor_f32(shape: Vec<i64>, data: Vec<f32>) -> Result<DynTensor, Sam2Error> {
    Ok(Tensor::from_array((shape, data))
        .map_err(|e| err(e.to_string()))?
        .upcast())
}

/// A small tensor in the element type the model declares for it.
fn typed(
    port: &Port,
    shape: Vec<i64>,
    values: impl IntoIterator<Item = f64>,
) -> Result<DynTensor, Sam2Error> {
    let v: Vec<f64> = values.into_iter().collect();
    let e = |x: ort::Error| err(format!("`{}`: {x}", port.name));
    Ok(match port.ty {
        TensorElementType::Float32 => {
            Tensor::from_array((shape, v.iter().map(|&x| x as f32).collect::<Vec<_>>()))
                .map_err(e)?
                .upcast()
        }
        TensorElementType::Int64 => {
            Tensor::from_array((shape, v.iter().map(|&x| x as i64).collect::<Vec<_>>()))
                .map_err(e)?
                .upcast()
        }
        TensorElementType::Int32 => {
            Tensor::from_array((shape, v.iter().map(|&x| x as i32).collect::<Vec<_>>()))
                .map_err(e)?
                .upcast()
        }
        t => return Err(err(format!("decoder input `{}` has type {t:?}", port.name))),
    })
}
