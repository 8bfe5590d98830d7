//! Training the person detector and the orientation network on rendered synthetic scenes, in candle,
//! written as ONNX for `sang_perception::people::onnx` (tract) and any ONNX runtime.
//!
//! # Data
//! Each frame is a seeded synthetic reception crowd (`sang_drivers::synthetic`) seen by the simulated
//! depth camera (`sang_drivers::sensors`, defaults: 640x480 at 1.2 m, noise and dropouts on) from a
//! robot standing 0.5-4.5 m outside the crowd, facing its centre within +-0.35 rad, in a hall closing
//! 1-4 m beyond everyone. The renderer's per-pixel person mask gives the ground truth:
//! - detector: a person covering at least [`MIN_PIXELS`] pixels is a positive with its amodal box
//!   (the pixels its body covers ignoring other people) when at least half of it is visible, and is
//!   ignored (neither person nor background) otherwise;
//! - orientation: positives at least 70 % visible and [`MIN_CROP_PIXELS`] pixels large give a crop
//!   from their true box shifted by up to [`CROP_JITTER`] per edge, and (with a detector) a second
//!   crop from the detection that matches them, since onboard the crop comes from a detected box;
//!   the target is the body orientation relative to the viewing ray.
//!
//! The last 10 % of frames are held out for the validation loss. `sang eval perception` scores on
//! scenes drawn from other generator seeds.
//!
//! # Networks and losses
//! Both are [`super::cnn::CnnSpec`] stacks (see [`detector_spec`], [`orientation_spec`]). Detector:
//! CenterNet's focal loss on the score heatmap (see [`detector_loss`]; cells around ignored people's
//! centres weight 0), cross-entropy on the offset logits against the true fraction, squared error
//! on the log sizes, both only at centre cells. Orientation: the
//! biternion loss `1 - cos(error)` on the normalised output (Beyer et al.'s von Mises loss at
//! kappa = 1). Adam at a constant rate, or a tenth of it for the last `lr_drop_last` epochs;
//! seeded initialisation and shuffling.
//!
//! # Checkpoints and resume
//! After every epoch the network so far is written to the checkpoint file as a normal ONNX model
//! whose metadata also carries the epochs done and both loss curves. Resuming loads the weights
//! and curves and goes on with the next epoch; the batch order is replayed (the shuffler is run
//! through the epochs done), but Adam's moments start afresh (candle keeps them private), so a
//! resumed run is close to, not bit-identical with, an uninterrupted one.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{ensure, Context};
use candle_core::{Device, Tensor, D};
use candle_nn::{AdamW, Optimizer, ParamsAdamW};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sang_drivers::sensors::{DepthCamera, DepthCameraConfig, Pose2, SensorScene};
use sang_drivers::synthetic::{generate, CrowdConfig};
use sang_perception::people::encode::{
    detector_input, detector_targets, orientation_input, orientation_target, DET_CHANNELS, DET_H, DET_W,
    GRID_CELLS, GRID_H, GRID_W, ORIENT_H, ORIENT_W,
};
use sang_perception::people::onnx::{PersonDetector, DETECTOR_FORMAT, FORMAT_KEY, ORIENTATION_FORMAT};
use sang_perception::people::{Detections, PixelBox};
use sang_perception::{Frame, Grouping, Person};

use super::cnn::{tensors_of, CnnSpec, Layer};

/// Smallest person (pixels) the detector is asked to find.
pub const MIN_PIXELS: u32 = 150;
/// Smallest person (pixels) cropped for the orientation network.
pub const MIN_CROP_PIXELS: u32 = 400;

/// The detector: seven 3x3 convolutions, three poolings to the 20x15 grid, a 1x1 head. The four
/// convolutions on the grid give each cell a receptive field of 86 input pixels, the height of a
/// person about 3 m away: a cell must see the whole body to tell its centre from a leg or a side
/// (with one grid convolution, 38 pixels, the cells of a person's parts fired as people).
pub fn detector_spec() -> CnnSpec {
    use Layer::*;
    CnnSpec {
        input: (1, DET_H, DET_W),
        layers: vec![
            Conv { out: 8, kernel: 3, stride: 1, pad: 1 },
            Relu,
            MaxPool2,
            Conv { out: 16, kernel: 3, stride: 1, pad: 1 },
            Relu,
            MaxPool2,
            Conv { out: 32, kernel: 3, stride: 1, pad: 1 },
            Relu,
            MaxPool2,
            Conv { out: 32, kernel: 3, stride: 1, pad: 1 },
            Relu,
            Conv { out: 32, kernel: 3, stride: 1, pad: 1 },
            Relu,
            Conv { out: 32, kernel: 3, stride: 1, pad: 1 },
            Relu,
            Conv { out: 32, kernel: 3, stride: 1, pad: 1 },
            Relu,
            Conv { out: DET_CHANNELS, kernel: 1, stride: 1, pad: 0 },
        ],
    }
}

/// The orientation network: three convolution + pooling stages (VGG-like, as Deep-orientation),
/// then two fully connected layers to the biternion.
pub fn orientation_spec() -> CnnSpec {
    use Layer::*;
    CnnSpec {
        input: (1, ORIENT_H, ORIENT_W),
        layers: vec![
            Conv { out: 16, kernel: 3, stride: 1, pad: 1 },
            Relu,
            MaxPool2,
            Conv { out: 32, kernel: 3, stride: 1, pad: 1 },
            Relu,
            MaxPool2,
            Conv { out: 32, kernel: 3, stride: 1, pad: 1 },
            Relu,
            MaxPool2,
            Flatten,
            Dense { out: 64 },
            Relu,
            Dense { out: 2 },
        ],
    }
}

/// Rendered training data.
#[derive(Debug, Default)]
pub struct RenderedSet {
    pub frames: usize,
    /// `frames * DET_W * DET_H` detector inputs.
    pub det_inputs: Vec<f32>,
    /// Per frame: heatmap, its weight, box mask (`GRID_CELLS` each) and boxes (`4 * GRID_CELLS`).
    pub det_objectness: Vec<f32>,
    pub det_weight: Vec<f32>,
    pub det_mask: Vec<f32>,
    pub det_boxes: Vec<f32>,
    /// Positives and ignored people over all frames.
    pub positives: usize,
    pub ignored: usize,
    /// `crops * ORIENT_W * ORIENT_H` orientation inputs and `crops * 2` biternion targets.
    pub orient_inputs: Vec<f32>,
    pub orient_targets: Vec<f32>,
    /// Frame index of every crop (to split crops by frame).
    pub crop_frame: Vec<usize>,
}

impl RenderedSet {
    pub fn crops(&self) -> usize {
        self.crop_frame.len()
    }
}

/// One rendered scene: the camera after rendering, the scene's people and the robot pose.
#[derive(Debug)]
pub struct RenderedScene {
    pub camera: DepthCamera,
    pub people: Vec<Person>,
    pub pose: Pose2,
    /// Index of the synthetic scene.
    pub index: usize,
    /// Ground-truth groups as lists of person ids (groups of one included).
    pub groups: Vec<Vec<u32>>,
}

/// Renders `frames` scenes of synthetic crowds drawn with generator seed `seed`, calling `visit` on
/// each (the camera holds the image, mask and per-person views).
pub fn render_scenes(
    frames: usize,
    seed: u64,
    camera: DepthCameraConfig,
    visit: impl FnMut(&RenderedScene) -> anyhow::Result<()>,
) -> anyhow::Result<()> {
    let scenes = generate(&CrowdConfig::default(), seed, frames);
    ensure!(scenes.iter().all(|s| !s.frame.is_empty()), "a synthetic scene has nobody");
    render_frames(scenes.iter().map(|s| (&s.frame, &s.grouping)), seed, camera, visit)
}

/// [`render_scenes`] on given frames (a recorded crowd's, `sang eval perception --crowd`); frames
/// with nobody in them are skipped. `index` counts the frames rendered.
pub fn render_frames<'a>(
    scenes: impl IntoIterator<Item = (&'a Frame, &'a Grouping)>,
    seed: u64,
    camera: DepthCameraConfig,
    mut visit: impl FnMut(&RenderedScene) -> anyhow::Result<()>,
) -> anyhow::Result<()> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5eed_ca3e);
    let mut sensor_scene = SensorScene::default();
    let mut rendered = RenderedScene {
        camera: DepthCamera::new(camera, seed).map_err(|e| anyhow::anyhow!("{e}"))?,
        people: Vec::with_capacity(64),
        pose: Pose2::default(),
        index: 0,
        groups: Vec::new(),
    };
    for (k, (frame, grouping)) in scenes.into_iter().filter(|(f, _)| !f.is_empty()).enumerate() {
        let f = frame.people();
        let n = f.len() as f32;
        let (mx, my) = f.iter().fold((0.0, 0.0), |(x, y), p| (x + p.x / n, y + p.y / n));
        let radius = f.iter().map(|p| (p.x - mx).hypot(p.y - my)).fold(0.0f32, f32::max);
        rendered.people.clear();
        rendered.people.extend(f.iter().map(|p| {
            let q = Person::new(p.id, p.x - mx, p.y - my, p.theta);
            if p.has_head() {
                q.with_head(p.theta_head)
            } else {
                q
            }
        }));
        let around = rng.random_range(-core::f32::consts::PI..core::f32::consts::PI);
        let dist = radius + rng.random_range(0.5..4.5);
        let (rx, ry) = (dist * around.cos(), dist * around.sin());
        let heading = (-ry).atan2(-rx) + rng.random_range(-0.35..0.35);
        rendered.pose = Pose2 { x: rx, y: ry, heading };
        let margin = rng.random_range(1.0..4.0);
        let xs = rendered.people.iter().map(|p| p.x).chain([rx]);
        let ys = rendered.people.iter().map(|p| p.y).chain([ry]);
        let (x0, x1) = xs.fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), x| (a.min(x), b.max(x)));
        let (y0, y1) = ys.fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), y| (a.min(y), b.max(y)));
        sensor_scene.set([x0 - margin, y0 - margin, x1 + margin, y1 + margin], &rendered.people);
        rendered.camera.render(&sensor_scene, rendered.pose);
        rendered.index = k;
        rendered.groups = crate::detect::ids_of(frame, grouping);
        visit(&rendered)?;
    }
    Ok(())
}

/// Boxes with the index of the person each belongs to.
pub type IndexedBoxes = Vec<(usize, PixelBox)>;

/// A minibatch loss: parameters and sample indices to a scalar.
type BatchLoss<'a> = &'a dyn Fn(&[Tensor], &[usize]) -> candle_core::Result<Tensor>;

/// Ground-truth boxes of a rendered scene: `(positives, ignored)`, each with its person index.
pub fn ground_truth_boxes(camera: &DepthCamera) -> (IndexedBoxes, IndexedBoxes) {
    let (mut pos, mut ign) = (Vec::new(), Vec::new());
    for (i, v) in camera.views().iter().enumerate() {
        if v.full_pixels < MIN_PIXELS {
            if v.full_pixels > 0 {
                let b = v.full_box.map(f32::from);
                ign.push((i, PixelBox::new(b[0], b[1], b[2], b[3], 1.0)));
            }
            continue;
        }
        let b = v.full_box.map(f32::from);
        let pb = PixelBox::new(b[0], b[1], b[2], b[3], 1.0);
        if v.visible_fraction() >= 0.5 {
            pos.push((i, pb));
        } else {
            ign.push((i, pb));
        }
    }
    (pos, ign)
}

/// Largest shift of a ground-truth box edge for an orientation crop, as a fraction of the box size:
/// onboard the crop comes from a detected box (mean IoU with the truth about 0.6), not the true one.
pub const CROP_JITTER: f32 = 0.15;

/// Renders the training set. With `detector`, every detection that matches a cropped person
/// (IoU >= 0.4) gives that person a second orientation crop, from the detected box: what the
/// orientation network gets onboard.
pub fn render_training_set(
    frames: usize,
    seed: u64,
    mut detector: Option<&mut PersonDetector>,
    progress: bool,
) -> anyhow::Result<RenderedSet> {
    let bar = progress_bar(frames as u64, "rendering", progress);
    let mut set = RenderedSet { frames, ..RenderedSet::default() };
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x0c40_f1e5);
    let mut det = [0.0f32; DET_W * DET_H];
    let mut crop = [0.0f32; ORIENT_W * ORIENT_H];
    let mut dets = Detections::default();
    render_scenes(frames, seed, DepthCameraConfig::default(), |r| {
        let cam = &r.camera;
        let (w, h) = (cam.config().camera.width, cam.config().camera.height);
        detector_input(cam.depth_mm(), w, h, &mut det);
        set.det_inputs.extend_from_slice(&det);
        let (pos, ign) = ground_truth_boxes(cam);
        set.positives += pos.len();
        set.ignored += ign.len();
        let pos_boxes: Vec<PixelBox> = pos.iter().map(|(_, b)| *b).collect();
        let ign_boxes: Vec<PixelBox> = ign.iter().map(|(_, b)| *b).collect();
        let t = detector_targets(&pos_boxes, &ign_boxes, w, h);
        set.det_objectness.extend_from_slice(&t.objectness);
        set.det_weight.extend_from_slice(&t.objectness_weight);
        set.det_mask.extend_from_slice(&t.box_mask);
        set.det_boxes.extend_from_slice(&t.boxes);
        let origin = cam.config().camera.origin(r.pose).truncate();
        if let Some(d) = detector.as_deref_mut() {
            d.detect(cam.depth_mm(), w, h, &mut dets)?;
        }
        for (i, b) in &pos {
            let v = cam.views()[*i];
            if v.visible_fraction() < 0.7 || v.full_pixels < MIN_CROP_PIXELS {
                continue;
            }
            let mut jitter = |x: f32, size: f32| x + rng.random_range(-CROP_JITTER..CROP_JITTER) * size;
            let jb = PixelBox::new(
                jitter(b.x0, b.width()),
                jitter(b.y0, b.height()),
                jitter(b.x1, b.width()),
                jitter(b.y1, b.height()),
                1.0,
            );
            let p = r.people[*i];
            let bearing = (p.y - origin.y).atan2(p.x - origin.x);
            let (c, s) = orientation_target(p.theta, bearing);
            let detected = dets
                .as_slice()
                .iter()
                .copied()
                .filter(|d| d.iou(b) >= 0.4)
                .max_by(|a, b2| a.iou(b).total_cmp(&b2.iou(b)));
            for crop_box in std::iter::once(jb).chain(detected) {
                if orientation_input(cam.depth_mm(), w, h, &crop_box, &mut crop).is_none() {
                    continue;
                }
                set.orient_inputs.extend_from_slice(&crop);
                set.orient_targets.extend_from_slice(&[c, s]);
                set.crop_frame.push(r.index);
            }
        }
        bar.inc(1);
        Ok(())
    })?;
    bar.finish_and_clear();
    Ok(set)
}

fn progress_bar(len: u64, what: &str, show: bool) -> indicatif::ProgressBar {
    if !show {
        return indicatif::ProgressBar::hidden();
    }
    let b = indicatif::ProgressBar::new(len);
    b.set_style(
        indicatif::ProgressStyle::with_template(
            "{msg:>12} [{bar:30}] {pos}/{len} {elapsed_precise} eta {eta}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    b.set_message(what.to_owned());
    b
}

/// Training choices shared by both networks.
#[derive(Debug, Clone, PartialEq)]
pub struct PerceptionTrainOptions {
    pub frames: usize,
    pub epochs: usize,
    pub batch: usize,
    pub learning_rate: f64,
    /// The last this many epochs train at a tenth of `learning_rate`.
    pub lr_drop_last: usize,
    pub seed: u64,
    /// The command line, for the metadata.
    pub command: String,
    /// Written after every epoch (see the module note).
    pub checkpoint: Option<PathBuf>,
    /// Start from the checkpoint when it exists.
    pub resume: bool,
}

/// A trained network: its ONNX bytes and learning curves (train and validation loss per epoch).
#[derive(Debug, Clone)]
pub struct TrainedNet {
    pub onnx: Vec<u8>,
    pub train_loss: Vec<f64>,
    pub val_loss: Vec<f64>,
    pub metadata: BTreeMap<String, String>,
}

/// The detector's loss on a batch: network output `[n, 5, 15, 20]` against the targets. The score
/// map's is CenterNet's penalty-reduced focal loss (alpha 2, beta 4): at centres
/// `-(1 - p)^2 log p`, elsewhere `-(1 - y)^4 p^2 log(1 - p)` (cells near a centre, where the heatmap
/// `y` is high, are barely pushed down), summed and divided by the number of centres.
pub fn detector_loss(
    out: &Tensor,
    objectness: &Tensor,
    weight: &Tensor,
    mask: &Tensor,
    boxes: &Tensor,
) -> candle_core::Result<Tensor> {
    let n = out.dim(0)?;
    let out = out.reshape((n, DET_CHANNELS, GRID_CELLS))?;
    let logit = out.narrow(1, 0, 1)?.squeeze(1)?;
    let positives = (mask.sum_all()?.to_scalar::<f32>()? as f64).max(1.0);
    let p = candle_nn::ops::sigmoid(&logit)?;
    // -log p = softplus(-x), -log(1 - p) = softplus(x).
    let softplus =
        |x: &Tensor| -> candle_core::Result<Tensor> { x.relu()? + (x.abs()?.neg()?.exp()? + 1.0)?.log()? };
    let at_centre = ((p.neg()? + 1.0)?.sqr()? * softplus(&logit.neg()?)?)?.broadcast_mul(mask)?;
    let reduce = (objectness.neg()? + 1.0)?.sqr()?.sqr()?;
    let background = ((reduce * p.sqr()?)? * softplus(&logit)?)?
        .broadcast_mul(&(mask.neg()? + 1.0)?)?
        .broadcast_mul(weight)?;
    let obj = ((at_centre.sum_all()? + background.sum_all()?)? / positives)?;
    let boxes = boxes.reshape((n, 4, GRID_CELLS))?;
    let m = mask.unsqueeze(1)?;
    let off = (softplus(&out.narrow(1, 1, 2)?)? - (out.narrow(1, 1, 2)? * boxes.narrow(1, 0, 2)?)?)?
        .broadcast_mul(&m)?
        .sum_all()?;
    let size = (out.narrow(1, 3, 2)? - boxes.narrow(1, 2, 2)?)?.sqr()?.broadcast_mul(&m)?.sum_all()?;
    obj + ((off + size)? / positives)?
}

/// The biternion loss `mean(1 - cos(error))` of outputs `[n, 2]` against unit targets `[n, 2]`.
pub fn biternion_loss(out: &Tensor, target: &Tensor) -> candle_core::Result<Tensor> {
    let norm = (out.sqr()?.sum_keepdim(D::Minus1)? + 1e-8)?.sqrt()?;
    let unit = out.broadcast_div(&norm)?;
    let cos = (unit * target)?.sum(D::Minus1)?;
    (cos.neg()? + 1.0)?.mean_all()
}

fn metadata(
    spec: &CnnSpec,
    format: &str,
    o: &PerceptionTrainOptions,
    extra: &[(&str, String)],
) -> BTreeMap<String, String> {
    let mut m = BTreeMap::new();
    m.insert(FORMAT_KEY.to_owned(), format.to_owned());
    m.insert("architecture".to_owned(), spec.describe());
    m.insert("parameters".to_owned(), spec.parameter_count().map(|n| n.to_string()).unwrap_or_default());
    m.insert("command".to_owned(), o.command.clone());
    m.insert("commit".to_owned(), super::growl::git_commit());
    m.insert("seed".to_owned(), o.seed.to_string());
    m.insert("frames".to_owned(), o.frames.to_string());
    m.insert(
        "training".to_owned(),
        format!(
            "candle 0.11 CPU, Adam lr {} betas 0.9/0.999{}, batch {}, {} epochs; synthetic crowds (drivers::synthetic, \
             generator seed {}) rendered by drivers::sensors with its default camera, last 10 % of frames held out",
            o.learning_rate,
            if o.lr_drop_last > 0 { format!(" (the last {} epochs at a tenth of it)", o.lr_drop_last) } else { String::new() },
            o.batch,
            o.epochs,
            o.seed
        ),
    );
    for (k, v) in extra {
        m.insert((*k).to_owned(), v.clone());
    }
    m
}

/// Metadata keys of a checkpoint.
const CK_EPOCHS: &str = "checkpoint_epochs";
const CK_TRAIN: &str = "checkpoint_train_loss";
const CK_VAL: &str = "checkpoint_val_loss";

fn curve_text(c: &[f64]) -> String {
    c.iter().map(|v| format!("{v:e}")).collect::<Vec<_>>().join(",")
}

fn curve_of(text: &str) -> anyhow::Result<Vec<f64>> {
    text.split(',').filter(|t| !t.is_empty()).map(|t| t.parse().context("loss curve")).collect()
}

/// A checkpoint read back: weights, epochs done, both curves.
struct Checkpoint {
    params: Vec<Tensor>,
    epochs: usize,
    train: Vec<f64>,
    val: Vec<f64>,
}

fn read_checkpoint(path: &Path, spec: &CnnSpec, o: &PerceptionTrainOptions) -> anyhow::Result<Checkpoint> {
    use prost::Message;
    let bytes = std::fs::read(path).with_context(|| format!("reading checkpoint {}", path.display()))?;
    let model = tract_onnx::pb::ModelProto::decode(bytes.as_slice()).context("decoding the checkpoint")?;
    let meta: BTreeMap<String, String> = model.metadata_props.into_iter().map(|p| (p.key, p.value)).collect();
    let get = |k: &str| meta.get(k).with_context(|| format!("checkpoint {} has no {k}", path.display()));
    ensure!(
        get("architecture")? == &spec.describe(),
        "checkpoint {} is another architecture: {}",
        path.display(),
        get("architecture")?
    );
    for (k, want) in [("seed", o.seed.to_string()), ("frames", o.frames.to_string())] {
        ensure!(
            get(k)? == &want,
            "checkpoint {} was trained with {k} {}, not {want}",
            path.display(),
            get(k)?
        );
    }
    let params = super::cnn::onnx_initializers(&bytes, &Device::Cpu)?;
    Ok(Checkpoint {
        params,
        epochs: get(CK_EPOCHS)?.parse().context("checkpoint epochs")?,
        train: curve_of(get(CK_TRAIN)?)?,
        val: curve_of(get(CK_VAL)?)?,
    })
}

fn write_checkpoint(
    path: &Path,
    spec: &CnnSpec,
    o: &PerceptionTrainOptions,
    vars: &[candle_core::Var],
    train: &[f64],
    val: &[f64],
) -> anyhow::Result<()> {
    let mut m = metadata(spec, "sang-perception-checkpoint", o, &[]);
    m.insert(CK_EPOCHS.to_owned(), train.len().to_string());
    m.insert(CK_TRAIN.to_owned(), curve_text(train));
    m.insert(CK_VAL.to_owned(), curve_text(val));
    let onnx = spec.to_onnx(&tensors_of(vars), &m)?;
    // Write then rename, so a run ended mid-write leaves the previous checkpoint whole.
    let tmp = path.with_extension("partial");
    std::fs::write(&tmp, onnx).with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("writing checkpoint {}", path.display()))?;
    Ok(())
}

/// Generic minibatch loop: `loss(params, batch indices)`; returns per-epoch mean train and
/// validation losses (including a resumed checkpoint's).
fn fit(
    spec: &CnnSpec,
    o: &PerceptionTrainOptions,
    train: &[usize],
    val: &[usize],
    progress: bool,
    what: &str,
    loss: BatchLoss<'_>,
) -> anyhow::Result<(Vec<candle_core::Var>, Vec<f64>, Vec<f64>)> {
    ensure!(!train.is_empty(), "no training samples");
    let dev = Device::Cpu;
    let vars = spec.init(o.seed, &dev)?;
    let (mut train_curve, mut val_curve) = (Vec::new(), Vec::new());
    let mut rng = ChaCha8Rng::seed_from_u64(o.seed.wrapping_add(1));
    let mut order = train.to_vec();
    if let (true, Some(ck)) = (o.resume, o.checkpoint.as_deref().filter(|p| p.exists())) {
        let c = read_checkpoint(ck, spec, o)?;
        ensure!(
            c.params.len() == vars.len(),
            "checkpoint {} holds {} tensors, not {}",
            ck.display(),
            c.params.len(),
            vars.len()
        );
        for (v, t) in vars.iter().zip(&c.params) {
            v.set(t).with_context(|| format!("checkpoint {}: tensor shapes differ", ck.display()))?;
        }
        // The same batch order as an uninterrupted run.
        for _ in 0..c.epochs {
            order.shuffle(&mut rng);
        }
        eprintln!("resuming {what} from {} after {} of {} epochs", ck.display(), c.epochs, o.epochs);
        (train_curve, val_curve) = (c.train, c.val);
    }
    let mut opt = AdamW::new(
        vars.clone(),
        ParamsAdamW { lr: o.learning_rate, weight_decay: 0.0, ..Default::default() },
    )?;
    let batches = train.len().div_ceil(o.batch);
    let done = train_curve.len().min(o.epochs);
    let bar = progress_bar((batches * (o.epochs - done)) as u64, what, progress);
    for epoch in done..o.epochs {
        opt.set_learning_rate(epoch_learning_rate(o, epoch));
        order.shuffle(&mut rng);
        let mut sum = 0.0;
        for chunk in order.chunks(o.batch) {
            let params = tensors_of(&vars);
            let l = loss(&params, chunk)?;
            sum += f64::from(l.to_scalar::<f32>()?) * chunk.len() as f64;
            opt.backward_step(&l)?;
            bar.inc(1);
        }
        train_curve.push(sum / train.len() as f64);
        let params = tensors_of(&vars);
        let mut vsum = 0.0;
        for chunk in val.chunks(o.batch.max(1)) {
            vsum += f64::from(loss(&params, chunk)?.to_scalar::<f32>()?) * chunk.len() as f64;
        }
        val_curve.push(if val.is_empty() { f64::NAN } else { vsum / val.len() as f64 });
        bar.set_message(format!("{what} {:.4}", train_curve.last().copied().unwrap_or_default()));
        if let Some(ck) = &o.checkpoint {
            write_checkpoint(ck, spec, o, &vars, &train_curve, &val_curve)?;
        }
    }
    bar.finish_and_clear();
    Ok((vars, train_curve, val_curve))
}

/// The learning rate of epoch `epoch` (from 0): `learning_rate`, a tenth of it for the last
/// `lr_drop_last` epochs.
fn epoch_learning_rate(o: &PerceptionTrainOptions, epoch: usize) -> f64 {
    if epoch + o.lr_drop_last >= o.epochs {
        o.learning_rate / 10.0
    } else {
        o.learning_rate
    }
}

fn split_frames(frames: usize) -> usize {
    frames - (frames / 10).max(1).min(frames.saturating_sub(1))
}

/// Trains the detector on `set`.
pub fn train_detector(
    set: &RenderedSet,
    o: &PerceptionTrainOptions,
    progress: bool,
) -> anyhow::Result<TrainedNet> {
    let spec = detector_spec();
    let dev = Device::Cpu;
    let n_train = split_frames(set.frames);
    let train: Vec<usize> = (0..n_train).collect();
    let val: Vec<usize> = (n_train..set.frames).collect();
    let gather = |src: &[f32], per: usize, idx: &[usize]| -> Vec<f32> {
        idx.iter().flat_map(|&i| src[i * per..(i + 1) * per].iter().copied()).collect()
    };
    let loss = |p: &[Tensor], idx: &[usize]| -> candle_core::Result<Tensor> {
        let n = idx.len();
        let x = Tensor::from_vec(gather(&set.det_inputs, DET_W * DET_H, idx), (n, 1, DET_H, DET_W), &dev)?;
        let obj = Tensor::from_vec(gather(&set.det_objectness, GRID_CELLS, idx), (n, GRID_CELLS), &dev)?;
        let w = Tensor::from_vec(gather(&set.det_weight, GRID_CELLS, idx), (n, GRID_CELLS), &dev)?;
        let m = Tensor::from_vec(gather(&set.det_mask, GRID_CELLS, idx), (n, GRID_CELLS), &dev)?;
        let b = Tensor::from_vec(gather(&set.det_boxes, 4 * GRID_CELLS, idx), (n, 4 * GRID_CELLS), &dev)?;
        detector_loss(&spec.forward(p, &x)?, &obj, &w, &m, &b)
    };
    let (vars, train_loss, val_loss) = fit(&spec, o, &train, &val, progress, "detector", &loss)?;
    let extra = [
        ("input", format!("depth / {} m, nearest resample to {DET_W}x{DET_H}, 0 = no return", sang_perception::people::encode::DEPTH_SCALE_M)),
        ("output", format!("[1, 5, {GRID_H}, {GRID_W}] raw: centre heatmap logit, offset logits x y, log width, log height in cells")),
        ("positives", set.positives.to_string()),
        ("ignored", set.ignored.to_string()),
        ("final_train_loss", format!("{:.5}", train_loss.last().copied().unwrap_or(f64::NAN))),
        ("final_val_loss", format!("{:.5}", val_loss.last().copied().unwrap_or(f64::NAN))),
    ];
    let metadata = metadata(&spec, DETECTOR_FORMAT, o, &extra);
    let onnx = spec.to_onnx(&tensors_of(&vars), &metadata)?;
    Ok(TrainedNet { onnx, train_loss, val_loss, metadata })
}

/// Trains the orientation network on the crops of `set`.
pub fn train_orientation(
    set: &RenderedSet,
    o: &PerceptionTrainOptions,
    progress: bool,
) -> anyhow::Result<TrainedNet> {
    let spec = orientation_spec();
    let dev = Device::Cpu;
    let n_train_frames = split_frames(set.frames);
    let train: Vec<usize> = (0..set.crops()).filter(|&i| set.crop_frame[i] < n_train_frames).collect();
    let val: Vec<usize> = (0..set.crops()).filter(|&i| set.crop_frame[i] >= n_train_frames).collect();
    let per = ORIENT_W * ORIENT_H;
    let loss = |p: &[Tensor], idx: &[usize]| -> candle_core::Result<Tensor> {
        let n = idx.len();
        let x: Vec<f32> =
            idx.iter().flat_map(|&i| set.orient_inputs[i * per..(i + 1) * per].iter().copied()).collect();
        let t: Vec<f32> =
            idx.iter().flat_map(|&i| set.orient_targets[2 * i..2 * i + 2].iter().copied()).collect();
        let x = Tensor::from_vec(x, (n, 1, ORIENT_H, ORIENT_W), &dev)?;
        let t = Tensor::from_vec(t, (n, 2), &dev)?;
        biternion_loss(&spec.forward(p, &x)?, &t)
    };
    let (vars, train_loss, val_loss) = fit(&spec, o, &train, &val, progress, "orientation", &loss)?;
    let extra = [
        (
            "input",
            format!("{ORIENT_W}x{ORIENT_H} crop of the box, its columns fitted to the person at the box depth (sang_perception::people::depth::person_columns), clamp((depth - box depth) / 0.5 m, -1, 1), no return = 1"),
        ),
        (
            "output",
            "[1, 2] biternion (cos, sin) of the body orientation relative to the viewing ray".to_owned(),
        ),
        ("crops", set.crops().to_string()),
        ("crop_sources", format!("true box, each edge shifted up to {CROP_JITTER} of the box size; plus the matching detection's box when trained with a detector (see command)")),
        ("final_train_loss", format!("{:.5}", train_loss.last().copied().unwrap_or(f64::NAN))),
        ("final_val_loss", format!("{:.5}", val_loss.last().copied().unwrap_or(f64::NAN))),
    ];
    let metadata = metadata(&spec, ORIENTATION_FORMAT, o, &extra);
    let onnx = spec.to_onnx(&tensors_of(&vars), &metadata)?;
    Ok(TrainedNet { onnx, train_loss, val_loss, metadata })
}

/// Writes `net` to `out` and its learning curves (train, validation) to `<out>.loss.png`.
pub fn write_net(net: &TrainedNet, out: &Path) -> anyhow::Result<()> {
    std::fs::write(out, &net.onnx).with_context(|| format!("writing {}", out.display()))?;
    let png = out.with_extension("loss.png");
    let val: Vec<f64> = net.val_loss.iter().copied().filter(|v| v.is_finite()).collect();
    super::plot::write_loss_png(&[net.train_loss.clone(), val], &png)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_last_epochs_train_at_a_tenth_of_the_rate() {
        let o = PerceptionTrainOptions {
            frames: 10,
            epochs: 5,
            batch: 1,
            learning_rate: 1e-3,
            lr_drop_last: 2,
            seed: 0,
            command: String::new(),
            checkpoint: None,
            resume: false,
        };
        let lrs: Vec<f64> = (0..5).map(|e| epoch_learning_rate(&o, e)).collect();
        let want = [1e-3, 1e-3, 1e-3, 1e-4, 1e-4];
        assert!(lrs.iter().zip(want).all(|(a, b)| (a - b).abs() < 1e-12), "{lrs:?}");
        let constant = PerceptionTrainOptions { lr_drop_last: 0, ..o };
        assert!((0..5).all(|e| epoch_learning_rate(&constant, e) == 1e-3));
    }
}
