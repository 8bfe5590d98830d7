//! The detector and orientation networks: the ONNX file that training writes, run by tract onboard,
//! computes what candle computed (to 1e-4 on random inputs), and a short training run on rendered
//! scenes lowers the detector's loss and yields a model tract loads and decodes.

use std::collections::BTreeMap;

use candle_core::{Device, Tensor};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sang_perception::people::encode::{DET_CHANNELS, DET_H, DET_W, GRID_CELLS, ORIENT_H, ORIENT_W};
use sang_perception::people::onnx::{
    OnnxNet, PersonDetector, DETECTOR_FORMAT, FORMAT_KEY, ORIENTATION_FORMAT,
};
use sang_perception::people::Detections;
use sang_tools::train::cnn::{onnx_initializers, tensors_of, CnnSpec};
use sang_tools::train::perception::{
    detector_spec, orientation_spec, render_training_set, train_detector, train_orientation,
    PerceptionTrainOptions,
};

fn parity(spec: &CnnSpec, format: &'static str, seed: u64) {
    let dev = Device::Cpu;
    let params = tensors_of(&spec.init(seed, &dev).unwrap());
    let meta = BTreeMap::from([(FORMAT_KEY.to_owned(), format.to_owned())]);
    let onnx = spec.to_onnx(&params, &meta).unwrap();
    let (c, h, w) = spec.input;
    let out_len: usize = spec.output_shape().unwrap().iter().product();
    let mut net = OnnxNet::from_bytes(&onnx, format, [1, c, h, w], out_len).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(seed + 100);
    for _ in 0..3 {
        let x: Vec<f32> = (0..c * h * w).map(|_| rng.random_range(-1.0..1.0)).collect();
        let want = spec.forward(&params, &Tensor::from_vec(x.clone(), (1, c, h, w), &dev).unwrap()).unwrap();
        let want = want.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        let mut got = vec![0.0; out_len];
        net.run(&x, &mut got).unwrap();
        let worst = want.iter().zip(&got).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
        assert!(worst < 1e-4, "{format}: tract differs from candle by {worst}");
    }
    // The weights read back from the file are the ones written.
    let back = onnx_initializers(&onnx, &dev).unwrap();
    assert_eq!(back.len(), params.len());
    for (a, b) in back.iter().zip(&params) {
        assert_eq!(
            a.flatten_all().unwrap().to_vec1::<f32>().unwrap(),
            b.flatten_all().unwrap().to_vec1::<f32>().unwrap()
        );
    }
}

#[test]
fn the_detector_in_tract_equals_candle() {
    parity(&detector_spec(), DETECTOR_FORMAT, 1);
}

#[test]
fn the_orientation_network_in_tract_equals_candle() {
    parity(&orientation_spec(), ORIENTATION_FORMAT, 2);
}

#[test]
fn a_model_of_the_wrong_kind_is_refused() {
    let spec = orientation_spec();
    let params = tensors_of(&spec.init(0, &Device::Cpu).unwrap());
    let meta = BTreeMap::from([(FORMAT_KEY.to_owned(), ORIENTATION_FORMAT.to_owned())]);
    let onnx = spec.to_onnx(&params, &meta).unwrap();
    assert!(PersonDetector::from_bytes(&onnx).is_err());
    assert!(PersonDetector::from_bytes(b"not an onnx file").is_err());
}

#[test]
fn a_short_detector_training_lowers_the_loss_and_loads_in_tract() {
    let set = render_training_set(24, 5, None, false).unwrap();
    assert!(set.positives > 24, "people in view: {}", set.positives);
    let o = PerceptionTrainOptions {
        frames: 24,
        epochs: 4,
        batch: 4,
        learning_rate: 3e-3,
        lr_drop_last: 0,
        seed: 5,
        command: "test".into(),
        checkpoint: None,
        resume: false,
    };
    let net = train_detector(&set, &o, false).unwrap();
    let (first, last) = (net.train_loss[0], *net.train_loss.last().unwrap());
    assert!(last < 0.8 * first, "training loss {first} -> {last}");
    let mut det = PersonDetector::from_bytes(&net.onnx).unwrap();
    assert_eq!(det.metadata().get("frames").map(String::as_str), Some("24"));
    let depth = vec![3000u16; 640 * 480];
    let mut out = Detections::default();
    det.detect(&depth, 640, 480, &mut out).unwrap();
    assert_eq!(det.raw_output().len(), DET_CHANNELS * GRID_CELLS);
    let _ = (DET_W, DET_H, ORIENT_W, ORIENT_H);
}

#[test]
fn orientation_training_checkpoints_and_resumes() {
    let set = render_training_set(16, 7, None, false).unwrap();
    assert!(set.crops() > 8, "crops: {}", set.crops());
    let dir = std::env::temp_dir().join(format!("sang-perception-ckpt-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let ck = dir.join("orientation.ckpt");
    let _ = std::fs::remove_file(&ck);
    let o = |epochs: usize, resume: bool| PerceptionTrainOptions {
        frames: 16,
        epochs,
        batch: 16,
        learning_rate: 1e-3,
        lr_drop_last: 0,
        seed: 7,
        command: "test".into(),
        checkpoint: Some(ck.clone()),
        resume,
    };
    // Two epochs, then resumed to four: the first two epochs are the checkpoint's.
    let first = train_orientation(&set, &o(2, false), false).unwrap();
    assert_eq!(first.train_loss.len(), 2);
    assert!(ck.exists(), "no checkpoint written");
    let resumed = train_orientation(&set, &o(4, true), false).unwrap();
    assert_eq!(resumed.train_loss.len(), 4);
    assert_eq!(resumed.train_loss[..2], first.train_loss[..]);
    assert_eq!(resumed.val_loss[..2], first.val_loss[..]);
    // It continued from the checkpoint's weights, not from scratch: its third epoch starts lower
    // than a fresh run's first.
    assert!(resumed.train_loss[2] < first.train_loss[0], "{:?}", resumed.train_loss);
    // A finished checkpoint resumes to nothing left to do, and another seed is refused.
    let again = train_orientation(&set, &o(4, true), false).unwrap();
    assert_eq!(again.train_loss, resumed.train_loss);
    let mut other = o(5, true);
    other.seed = 8;
    assert!(train_orientation(&set, &other, false).is_err());
    let _ = std::fs::remove_dir_all(&dir);
}
