//! `sang train growl`: train GROWL / iGROWL on the seeded training part of a dataset, write the weights
//! (safetensors) and the loss curve (PNG next to them), and score the model on the held-out part.
//!
//! The split is `eval::split::train_test(annotated frames, --split, --seed)`, the same one
//! `sang eval groups --train-fraction F --seed S --split test` scores, so the reported test frames are
//! exactly those the model never saw.

use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::{Args, Subcommand};
use sang_perception::growl::{Aggregator, Decoder, GraphSpec, DEFAULT_SCALE_FLOOR_M};
use sang_perception::Orientation;
use serde_json::json;

use crate::data::{self, AnnotatedFrame};
use crate::detect::run_growl_with;
use crate::eval::groups::{evaluate, FramePair};
use crate::eval::split::train_test;
use crate::train::growl::{train_growl, GrowlTrainOptions, TrainingData};
use crate::train::plot::write_loss_png;

#[derive(Debug, Subcommand)]
pub enum TrainCommand {
    /// Train GROWL (one member) or iGROWL (--ensemble 5) link predictors for group detection.
    Growl(TrainGrowlArgs),
    /// Train the SANG or Do et al. navigation policy with A2C in the crowd simulator.
    Policy(super::train_policy_args::TrainPolicyArgs),
    /// Train the depth-image person detector (ONNX) on rendered synthetic scenes.
    Detector(super::train_perception::TrainPerceptionArgs),
    /// Train the biternion orientation network (ONNX) on rendered depth crops.
    Orientation(super::train_perception::TrainPerceptionArgs),
}

#[derive(Debug, Args)]
pub struct TrainGrowlArgs {
    /// A dataset name (salsa-ps, salsa-cpp, salsa, cocktail-party, synth, synthetic[:SEED[:N]]), a
    /// dataset folder, or a frames JSON-lines file with ground truth.
    #[arg(long)]
    pub dataset: String,
    /// Fraction of the annotated frames to train on (the thesis: 0.6 of SALSA-PS).
    #[arg(long, default_value_t = 0.6)]
    pub split: f64,
    /// Seeds the split and the training (initialisation, folds, downsampling, batch order).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Ensemble size k (k-fold: member m skips fold m). 1 = GROWL, 5 = iGROWL.
    #[arg(long, default_value_t = 1)]
    pub ensemble: usize,
    /// Drop random negative samples until S_n - S_p < X (directed edge counts, as the thesis's x).
    #[arg(long)]
    pub downsample: Option<i64>,
    #[arg(long, default_value_t = 100)]
    pub epochs: usize,
    #[arg(long, default_value_t = 1e-3)]
    pub lr: f64,
    /// Frames per optimiser step.
    #[arg(long, default_value_t = 8)]
    pub batch_frames: usize,
    /// Orientation feature: body, or head (where measured; body otherwise).
    #[arg(long, default_value = "body")]
    pub orientation: Orientation,
    /// Neighbour aggregation: mean (GraphSAGE, the thesis) or gaussian (distance-weighted; an option).
    #[arg(long, default_value = "mean", value_parser = ["mean", "gaussian"])]
    pub aggregator: String,
    /// Width of the gaussian aggregator's distance weighting, metres.
    #[arg(long, default_value_t = 1.0)]
    pub sigma: f32,
    /// Floor of the per-frame position scale, metres.
    #[arg(long, default_value_t = DEFAULT_SCALE_FLOOR_M)]
    pub scale_floor: f32,
    /// The thesis's ablation: train on positive edges only, messages along positive edges only.
    #[arg(long)]
    pub no_negative_injection: bool,
    /// Pass training messages along ground-truth edges only (the authors' script, inferred; pairs
    /// with `sang eval groups --protocol thesis-code`).
    #[arg(long)]
    pub truth_messages: bool,
    /// The thesis's GROWL-O ablation (Table 5.2): position only, no orientation in the node features
    /// nor in the effort angle.
    #[arg(long)]
    pub no_orientation: bool,
    /// Not in the thesis: rotate each training frame by a random angle every epoch, so the model
    /// cannot memorise the training room's layout (helps transfer from SALSA-PS to SALSA-CPP).
    #[arg(long)]
    pub augment_rotation: bool,
    /// Not in the thesis: stretch each training frame by a random factor in [1/S, S] every epoch
    /// (1 = off), so the model cannot learn one venue's spacing by heart.
    #[arg(long, default_value_t = 1.0)]
    pub augment_scale: f32,
    /// Not in the thesis: read pair distances over the frame's median nearest-neighbour distance
    /// instead of over its RMS spread (`GraphSpec::spacing_normalised`).
    #[arg(long)]
    pub spacing_normalised: bool,
    /// Where the weights go (safetensors); the loss curve goes next to it as `<stem>.loss.png`.
    /// Required unless --search-epochs is given.
    #[arg(long, required_unless_present = "search_epochs")]
    pub out: Option<PathBuf>,
    /// Instead of training one model: the thesis's hyper-parameter search (§5.4.3) over these epoch
    /// counts (comma-separated, or `thesis` for 10..50 step 5 and 100..250 step 50): --folds-fold
    /// cross-validation on the --split training part, repeated --repeats times with fresh splits
    /// (seeds --seed, --seed + 1, ...). Embedding size is fixed at 20 (compile-time in the inference).
    #[arg(long, value_delimiter = ',')]
    pub search_epochs: Vec<String>,
    #[arg(long, default_value_t = 10)]
    pub folds: usize,
    #[arg(long, default_value_t = 3)]
    pub repeats: usize,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
    /// Print one JSON object as the last line of stdout.
    #[arg(long)]
    pub json: bool,
}

pub fn run(cmd: &TrainCommand) -> anyhow::Result<()> {
    match cmd {
        TrainCommand::Growl(a) => run_growl_training(a),
        TrainCommand::Policy(a) => super::train_policy_args::run(a),
        TrainCommand::Detector(a) => {
            super::train_perception::run(super::train_perception::PerceptionNet::Detector, a)
        }
        TrainCommand::Orientation(a) => {
            super::train_perception::run(super::train_perception::PerceptionNet::Orientation, a)
        }
    }
}

/// `<dir>/<stem>.loss.png` for `<dir>/<stem>.safetensors`.
pub fn loss_png_path(out: &Path) -> PathBuf {
    let stem = out.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "growl".into());
    out.with_file_name(format!("{stem}.loss.png"))
}

fn run_growl_training(a: &TrainGrowlArgs) -> anyhow::Result<()> {
    anyhow::ensure!(a.split > 0.0 && a.split <= 1.0, "--split must be in (0, 1]");
    let aggregator = match a.aggregator.as_str() {
        "gaussian" => {
            anyhow::ensure!(a.sigma.is_finite() && a.sigma > 0.0, "--sigma must be positive");
            Aggregator::Gaussian { sigma_m: a.sigma }
        }
        _ => Aggregator::Mean,
    };
    anyhow::ensure!(a.scale_floor.is_finite() && a.scale_floor > 0.0, "--scale-floor must be positive");
    let dataset = data::load(&a.dataset)?;
    let annotated: Vec<&AnnotatedFrame> = dataset.frames.iter().filter(|f| f.groups.is_some()).collect();
    anyhow::ensure!(!annotated.is_empty(), "{} has no annotated frames", dataset.name);
    let (train_idx, test_idx) = train_test(annotated.len(), a.split, a.seed);
    let train: Vec<&AnnotatedFrame> = train_idx.iter().map(|&i| annotated[i]).collect();
    let test: Vec<&AnnotatedFrame> = test_idx.iter().map(|&i| annotated[i]).collect();
    anyhow::ensure!(!train.is_empty(), "the training part of {} is empty", dataset.name);
    if a.orientation == Orientation::Head && !train.iter().flat_map(|f| &f.people).any(|p| p.has_head()) {
        eprintln!(
            "warning: {} has no head orientations; --orientation head falls back to body",
            dataset.name
        );
    }

    let opts = GrowlTrainOptions {
        epochs: a.epochs,
        lr: a.lr,
        batch_frames: a.batch_frames,
        seed: a.seed,
        ensemble: a.ensemble,
        downsample: a.downsample,
        negative_injection: !a.no_negative_injection,
        truth_messages: a.truth_messages,
        augment_rotation: a.augment_rotation,
        augment_scale: a.augment_scale,
        spec: GraphSpec {
            orientation: a.orientation,
            aggregator,
            scale_floor_m: a.scale_floor,
            use_orientation: !a.no_orientation,
            spacing_normalised: a.spacing_normalised,
        },
        data: TrainingData {
            dataset: dataset.name.clone(),
            split_fraction: Some(a.split),
            split_seed: Some(a.seed),
        },
    };
    eprintln!(
        "training {} on {} of {} annotated frames of {} ({} epochs, {} member(s), seed {})",
        if a.ensemble == 1 { "GROWL" } else { "an ensemble" },
        train.len(),
        annotated.len(),
        dataset.name,
        a.epochs,
        a.ensemble,
        a.seed
    );
    if !a.search_epochs.is_empty() {
        return run_growl_search(a, &annotated, &opts);
    }
    let out = a.out.as_ref().context("--out is required")?;
    let trained = train_growl(&train, &opts, !a.quiet)?;
    trained.write(out)?;
    let png = loss_png_path(out);
    write_loss_png(&trained.loss_history, &png)?;
    for (m, s) in trained.samples.iter().enumerate() {
        eprintln!(
            "member {m}: {} frames, samples (directed) {} positive, {} negative, {} dropped; final loss {:.4}",
            s.frames,
            s.positive,
            s.negative,
            s.dropped,
            trained.loss_history[m].last().copied().unwrap_or(f64::NAN)
        );
    }
    println!("wrote {} and {} ({:.1} s training)", out.display(), png.display(), trained.train_seconds);

    let mut obj = serde_json::Map::new();
    obj.insert("model".into(), json!(out.display().to_string()));
    obj.insert("loss_png".into(), json!(png.display().to_string()));
    obj.insert("train_frames".into(), json!(train.len()));
    obj.insert("train_seconds".into(), json!(trained.train_seconds));
    obj.insert("final_loss".into(), json!(trained.final_loss()));
    if !test.is_empty() {
        let model = trained.model()?;
        let truth: Vec<&Vec<Vec<u32>>> = test.iter().filter_map(|f| f.groups.as_ref()).collect();
        for decoder in [Decoder::Threshold, Decoder::AverageLinkage] {
            let run = run_growl_with(&model, decoder, &test).context("scoring the held-out frames")?;
            let pairs: Vec<FramePair> =
                run.groups.iter().zip(&truth).map(|(d, t)| FramePair::new(d, t)).collect();
            let e = evaluate(&pairs);
            println!(
                "held-out {} frames, {:<15} F1@2/3 {:.4}  F1@1 {:.4}  ({:.1} us/frame)",
                test.len(),
                decoder.name(),
                e.f1_t23,
                e.f1_t1,
                run.us_per_frame
            );
            let key = if decoder == Decoder::Threshold { "test" } else { "test_average_linkage" };
            obj.insert(
                key.into(),
                json!({"frames": e.frames, "f1_t23": e.f1_t23, "f1_t1": e.f1_t1, "us_per_frame": run.us_per_frame}),
            );
        }
    }
    if a.json {
        println!("{}", serde_json::Value::Object(obj));
    }
    Ok(())
}

/// `--search-epochs`: cross-validated F1@2/3 per epoch count, as a table and (with --json) one object.
fn run_growl_search(
    a: &TrainGrowlArgs,
    annotated: &[&AnnotatedFrame],
    opts: &GrowlTrainOptions,
) -> anyhow::Result<()> {
    use crate::eval::growl_search::{search, thesis_epochs};
    let mut epochs = Vec::new();
    for e in &a.search_epochs {
        if e == "thesis" {
            epochs.extend(thesis_epochs());
        } else {
            epochs
                .push(e.parse::<usize>().with_context(|| format!("--search-epochs: {e:?} is not a count"))?);
        }
    }
    anyhow::ensure!(opts.ensemble == 1, "the search trains GROWL (--ensemble 1), as the thesis did");
    let found = search(annotated, opts, &epochs, a.split, a.folds, a.repeats, a.seed)?;
    let stats = |xs: &[f64]| {
        let n = xs.len() as f64;
        let m = xs.iter().sum::<f64>() / n;
        let v = if xs.len() > 1 { xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0) } else { 0.0 };
        (m, v.sqrt())
    };
    println!(
        "{}-fold CV x {} repeat(s) on the {} training part (embedding 20), validation F1@2/3 (GCFF rule):",
        a.folds, a.repeats, a.dataset
    );
    println!("  epochs   threshold          average-linkage    folds");
    let mut rows = Vec::new();
    for c in &found {
        let (tm, ts) = stats(&c.threshold);
        let (am, as_) = stats(&c.average_linkage);
        println!("  {:>6}   {tm:.4} ± {ts:.4}    {am:.4} ± {as_:.4}    {}", c.epochs, c.threshold.len());
        rows.push(json!({"epochs": c.epochs, "folds": c.threshold.len(),
            "threshold_f1_t23_mean": tm, "threshold_f1_t23_std": ts,
            "average_linkage_f1_t23_mean": am, "average_linkage_f1_t23_std": as_}));
    }
    if a.json {
        println!("{}", json!({"search": rows, "folds": a.folds, "repeats": a.repeats, "embed": 20}));
    }
    Ok(())
}
