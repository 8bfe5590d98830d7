//! `sang train detector` and `sang train orientation`: render synthetic scenes, train the network
//! with candle, write it as ONNX (with its training metadata) and its learning curves as a PNG.
//! After every epoch the network so far goes to `<out>.ckpt` (an ONNX file), which `--resume`
//! continues from.

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use sang_perception::people::onnx::PersonDetector;

use crate::train::perception::{
    render_training_set, train_detector, train_orientation, write_net, PerceptionTrainOptions,
};

/// Which network `sang train` trains.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PerceptionNet {
    Detector,
    Orientation,
}

#[derive(Debug, Args)]
pub struct TrainPerceptionArgs {
    /// Rendered frames (the last 10 % are held out for the validation loss).
    #[arg(long, default_value_t = 2000)]
    pub frames: usize,
    #[arg(long, default_value_t = 12)]
    pub epochs: usize,
    /// Images (detector) or crops (orientation) per optimiser step.
    #[arg(long)]
    pub batch: Option<usize>,
    #[arg(long, default_value_t = 1e-3)]
    pub lr: f64,
    /// Train the last this many epochs at a tenth of `--lr`, so that the network settles instead of
    /// ending wherever Adam's noise at the full rate left it (the rate is a function of the epoch,
    /// so a resumed run keeps the schedule).
    #[arg(long, default_value_t = 0)]
    pub lr_drop_last: usize,
    /// Seeds the synthetic crowds, the renderer's noise, the initialisation and the batch order.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output ONNX file; the learning curves go to `<out without extension>.loss.png`.
    #[arg(long)]
    pub out: PathBuf,
    /// Orientation only: the detector whose boxes give the second crop of each person (default: the
    /// shipped `models/detector-synthetic.onnx`), so the network learns from the boxes it gets onboard.
    #[arg(long)]
    pub detector: Option<PathBuf>,
    /// Continue from the checkpoint `<out>.ckpt` (written after every epoch) when it exists.
    #[arg(long)]
    pub resume: bool,
    /// No progress bars.
    #[arg(long)]
    pub quiet: bool,
}

pub fn run(net: PerceptionNet, a: &TrainPerceptionArgs) -> anyhow::Result<()> {
    anyhow::ensure!(a.frames >= 10, "--frames {} is too few (at least 10)", a.frames);
    anyhow::ensure!(a.epochs >= 1, "--epochs must be at least 1");
    let batch = a.batch.unwrap_or(match net {
        PerceptionNet::Detector => 16,
        PerceptionNet::Orientation => 64,
    });
    anyhow::ensure!(batch >= 1, "--batch must be at least 1");
    let o = PerceptionTrainOptions {
        frames: a.frames,
        epochs: a.epochs,
        batch,
        learning_rate: a.lr,
        lr_drop_last: a.lr_drop_last,
        seed: a.seed,
        command: std::env::args().collect::<Vec<_>>().join(" "),
        checkpoint: Some(crate::cli::train_policy_args::with_suffix(&a.out, ".ckpt")),
        resume: a.resume,
    };
    let progress = !a.quiet;
    let mut detector = match net {
        PerceptionNet::Detector => {
            anyhow::ensure!(a.detector.is_none(), "--detector is for `sang train orientation`");
            None
        }
        PerceptionNet::Orientation => {
            let bytes = match &a.detector {
                Some(p) => std::fs::read(p).with_context(|| format!("reading {}", p.display()))?,
                None => crate::detect::SHIPPED_DETECTOR.to_vec(),
            };
            Some(PersonDetector::from_bytes(&bytes).context("loading the detector")?)
        }
    };
    let set = render_training_set(a.frames, a.seed, detector.as_mut(), progress)
        .context("rendering the training scenes")?;
    eprintln!(
        "rendered {} frames: {} people to detect, {} ignored (mostly hidden or tiny), {} orientation crops",
        set.frames,
        set.positives,
        set.ignored,
        set.crops()
    );
    let trained = match net {
        PerceptionNet::Detector => train_detector(&set, &o, progress)?,
        PerceptionNet::Orientation => train_orientation(&set, &o, progress)?,
    };
    write_net(&trained, &a.out)?;
    println!(
        "wrote {} ({} bytes): train loss {:.4} -> {:.4}, validation {:.4}",
        a.out.display(),
        trained.onnx.len(),
        trained.train_loss.first().copied().unwrap_or(f64::NAN),
        trained.train_loss.last().copied().unwrap_or(f64::NAN),
        trained.val_loss.last().copied().unwrap_or(f64::NAN)
    );
    Ok(())
}
