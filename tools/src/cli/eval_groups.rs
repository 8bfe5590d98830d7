//! `sang eval groups`: score a group detector (or given predictions) on a dataset's frames.

use std::collections::BTreeMap;
use std::path::PathBuf;

use anyhow::Context;
use clap::{Args, ValueEnum};
use serde_json::{json, Value};

use super::ahc_args::{flags_of, AhcArgs};
use super::growl_args::GrowlArgs;
use super::ospace_args::{ospace_flags_of, OspaceArgs};
use crate::data::{self, AnnotatedFrame};
use crate::detect::{run_ahc, run_growl_ospace, run_growl_truth_graph, run_growl_with, run_ospace};
use crate::eval::groups::{evaluate, evaluate_thesis_code, FramePair, GroupEvaluation};
use crate::eval::split::{parse_ordered, SplitPart, SplitRule};
use crate::tune;
use sang_perception::growl::{Decoder, GrowlModel};
use sang_perception::ospace::StrideScale;

/// The group detectors `sang` can run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Method {
    /// Agglomerative hierarchical clustering (thesis chapter 4), allocation-free.
    Ahc,
    /// GROWL (thesis chapter 5): GraphSAGE embeddings and a link predictor, one model.
    Growl,
    /// iGROWL: the 5-fold GROWL ensemble.
    Igrowl,
    /// O-space voting: each person votes for a centre a stride ahead; groups minimise a distance
    /// plus per-group cost with visibility (issue 20), allocation-free.
    Ospace,
}

impl Method {
    pub fn name(self) -> &'static str {
        match self {
            Self::Ahc => "ahc",
            Self::Growl => "growl",
            Self::Igrowl => "igrowl",
            Self::Ospace => "ospace",
        }
    }
}

/// Which evaluation protocol scores GROWL / iGROWL.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Protocol {
    /// The thesis text (every number we claim): fully connected test graphs, no ground truth at test
    /// time, and the benchmark's (GCFF-exact) F1.
    ThesisText,
    /// LEAKS GROUND TRUTH; only to show where the published numbers come from. The authors' published
    /// script: test-time node embeddings by message passing over the ground-truth same-group edges
    /// (only the link predictor sees every pair), and its F1 (a detected group is correct when it holds at
    /// least 2/3 of a ground-truth group, whatever extra people it contains; per-frame F1 averaged). For
    /// AHC, which has no graph, only the F1 rule changes.
    ThesisCode,
    /// Issue 20: each of `--venues` in turn is held out; AHC is tuned, GROWL / iGROWL trained, on
    /// the other venues (plus `--synthetic`, when given) and scored on every annotated frame of the
    /// held-out venue. A fold whose training frames share a frame with the held-out venue is refused.
    #[value(name = "leave-one-venue-out", alias = "lovo")]
    LeaveOneVenueOut,
}

impl Protocol {
    pub fn name(self) -> &'static str {
        match self {
            Self::ThesisText => "thesis-text",
            Self::ThesisCode => "thesis-code (LEAKS GROUND TRUTH)",
            Self::LeaveOneVenueOut => "leave-one-venue-out",
        }
    }
}

#[derive(Debug, Args)]
pub struct EvalGroupsArgs {
    /// A dataset name (salsa-ps, salsa-cpp, salsa, cocktail-party, synth, synthetic[:SEED[:N]]), a
    /// dataset folder, or a frames JSON-lines file with ground truth. Required except under
    /// `--protocol leave-one-venue-out`, which reads `--venues` instead.
    #[arg(long)]
    pub dataset: Option<String>,
    /// The venues of `--protocol leave-one-venue-out`, in report order (dataset arguments).
    #[arg(long, value_delimiter = ',', default_values_t = crate::eval::lovo::DEFAULT_VENUES.map(String::from))]
    pub venues: Vec<String>,
    /// Generated scenes every fold of `--protocol leave-one-venue-out` also learns from (a dataset
    /// argument, e.g. `synthetic:1000:400`); none by default.
    #[arg(long)]
    pub synthetic: Option<String>,
    /// Leave-one-venue-out: stretch every frame (of every venue and of --synthetic) about its centroid
    /// so that its median nearest-neighbour distance is M metres before anything is tuned, trained or
    /// scored (per-frame scale normalisation, each frame by its own people only).
    #[arg(long, value_name = "M")]
    pub normalise_spacing: Option<f32>,
    #[arg(long, value_enum, default_value_t = Method::Ahc)]
    pub method: Method,
    #[command(flatten)]
    pub ahc: AhcArgs,
    #[command(flatten)]
    pub growl: GrowlArgs,
    #[command(flatten)]
    pub ospace: OspaceArgs,
    /// Leave-one-venue-out, GROWL / iGROWL: also tune the o-space detector on each fold's training
    /// venues and decode GROWL's link probabilities blended with its co-membership with weight W
    /// (average linkage; see `GrowlDetector::detect_blended`). W is fixed here, not tuned: scored on
    /// its own training frames GROWL is overconfident, so a weight chosen there would say little.
    #[arg(long, value_name = "W")]
    pub ospace_blend: Option<f32>,
    /// Score these groups (JSON lines `{"t": .., "groups": [[..], ..]}`) instead of running a method.
    #[arg(long)]
    pub predictions: Option<PathBuf>,
    /// Which frames are scored. `test` is the part a tuned or trained model never saw.
    #[arg(long, value_enum, default_value_t = SplitPart::Test)]
    pub split: SplitPart,
    /// Fraction of frames in the training part.
    #[arg(long, default_value_t = 0.6)]
    pub train_fraction: f64,
    /// A fixed split instead of the random one: test on the first TEST_FIRST annotated frames, train on
    /// the last TRAIN_LAST (CPP-T, Thompson et al.: `--dataset salsa-cpp --train-on salsa-cpp
    /// --ordered-split 64:372`). Runs then differ only in the training seed.
    #[arg(long, value_parser = parse_ordered, value_name = "TEST_FIRST:TRAIN_LAST")]
    pub ordered_split: Option<SplitRule>,
    /// The main report's protocol. `thesis-code` LEAKS GROUND TRUTH into GROWL's test graph and uses
    /// a lenient F1; it is there only to show where the published numbers come from.
    #[arg(long, value_enum, default_value_t = Protocol::ThesisText)]
    pub protocol: Protocol,
    /// Also score each run's model on these sets (comma-separated or repeated). A set is one or more
    /// `DATASET[:PART]` joined by `+` (PART train|test|all, default all, cut with the same rule and
    /// seed as the run), e.g. `salsa-ps:test+salsa-cpp` for the thesis's "SALSA" column. Each is
    /// reported for both decoders and for every test graph x F1 rule combination, so one training
    /// serves both protocols.
    #[arg(long, value_delimiter = ',')]
    pub also_test: Vec<String>,
    /// Seed of the split (run r of --runs uses seed + r).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Repeat on freshly shuffled splits and report mean and standard deviation.
    #[arg(long, default_value_t = 1)]
    pub runs: usize,
    /// Choose AHC's linkage, features, stride and selection by grid search on the training part
    /// first (per run), then score the chosen configuration on --split.
    #[arg(long)]
    pub tune: bool,
    /// Tune on the training parts of these datasets instead (comma-separated dataset arguments, each
    /// split with the same seed and weighted equally), then score on --dataset's --split. This is how
    /// the shipped AHC default was chosen.
    #[arg(long, value_delimiter = ',')]
    pub tune_on: Vec<String>,
    /// Keep each finished run in this JSON-lines file and skip runs already in it, so a long --runs
    /// job that was stopped resumes where it ended (runs are keyed by the whole command line).
    #[arg(long)]
    pub checkpoint: Option<PathBuf>,
    /// Print one JSON object as the last line of stdout.
    #[arg(long)]
    pub json: bool,
}

/// One run's evaluation and the speed of the method.
#[derive(serde::Serialize, serde::Deserialize)]
struct RunResult {
    eval: GroupEvaluation,
    #[serde(deserialize_with = "nan_if_null")]
    us_per_frame: f64,
    config_flags: String,
    /// The `--also-test` sets (absent in checkpoints from before the flag).
    #[serde(default)]
    extra: Vec<ExtraEval>,
    /// Leave-one-venue-out: the held-out venue this run scored (absent in other protocols).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    venue: Option<String>,
    /// Leave-one-venue-out: what the run tuned or trained on, `label (N frames)` per set.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    trained_on: Vec<String>,
}

/// One `--also-test` score: which set, decoder, test graph and F1 rule.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
struct ExtraEval {
    set: String,
    /// `threshold`, `average-linkage`, or `ahc`.
    decoder: String,
    /// `full` (fully connected, the thesis text) or `truth` (ground-truth edges: leaks).
    graph: String,
    /// `gcff` (the benchmark) or `thesis-code` (the authors' script).
    rule: String,
    eval: GroupEvaluation,
}

impl ExtraEval {
    /// The protocol this combination is, if it is one of the two.
    fn label(&self) -> String {
        format!("{}/{}/{}", self.decoder, self.graph, self.rule)
    }
}

/// A `--also-test` set: its frames, loaded once.
struct ExtraSet {
    label: String,
    parts: Vec<(data::Dataset, SplitPart)>,
}

fn parse_extra(spec: &str) -> anyhow::Result<ExtraSet> {
    let mut parts = Vec::new();
    for piece in spec.split('+') {
        let (name, part) = match piece.rsplit_once(':') {
            Some((n, p)) if matches!(p, "train" | "test" | "all") => (n, p),
            _ => (piece, "all"),
        };
        let part = match part {
            "train" => SplitPart::Train,
            "test" => SplitPart::Test,
            _ => SplitPart::All,
        };
        let d = data::load(name).with_context(|| format!("--also-test {spec}"))?;
        parts.push((d, part));
    }
    Ok(ExtraSet { label: spec.to_owned(), parts })
}

/// Scores `detected` against the frames' ground truth under one F1 rule.
fn score(detected: &[Vec<Vec<u32>>], frames: &[&AnnotatedFrame], code_rule: bool) -> GroupEvaluation {
    let pairs: Vec<FramePair> = detected
        .iter()
        .zip(frames)
        .filter_map(|(d, f)| f.groups.as_ref().map(|t| FramePair::new(d, t)))
        .collect();
    if code_rule {
        evaluate_thesis_code(&pairs)
    } else {
        evaluate(&pairs)
    }
}

/// What a run detects with: an AHC configuration or a GROWL model.
enum Detector<'a> {
    Ahc(&'a sang_perception::ahc::AhcConfig),
    Growl(&'a GrowlModel),
}

/// Every decoder x test graph x F1 rule combination of one set.
fn score_extra(
    det: &Detector,
    set: &ExtraSet,
    rule: &SplitRule,
    seed: u64,
) -> anyhow::Result<Vec<ExtraEval>> {
    let frames: Vec<&AnnotatedFrame> = set
        .parts
        .iter()
        .flat_map(|(d, part)| {
            let annotated: Vec<&AnnotatedFrame> = d.frames.iter().filter(|f| f.groups.is_some()).collect();
            rule.select(annotated.len(), *part, seed).into_iter().map(move |i| annotated[i])
        })
        .collect();
    anyhow::ensure!(!frames.is_empty(), "--also-test {} selects no frames", set.label);
    let mut out = Vec::new();
    let mut push = |decoder: &str, graph: &str, groups: &[Vec<Vec<u32>>]| {
        for (rule, code) in [("gcff", false), ("thesis-code", true)] {
            let mut eval = score(groups, &frames, code);
            // The per-size table of every combination would make checkpoints megabytes; the main
            // set keeps it.
            eval.by_size.clear();
            out.push(ExtraEval {
                set: set.label.clone(),
                decoder: decoder.to_owned(),
                graph: graph.to_owned(),
                rule: rule.to_owned(),
                eval,
            });
        }
    };
    match det {
        Detector::Ahc(config) => push("ahc", "full", &run_ahc(config, &frames)?.groups),
        Detector::Growl(model) => {
            for decoder in [Decoder::Threshold, Decoder::AverageLinkage] {
                push(decoder.name(), "full", &run_growl_with(model, decoder, &frames)?.groups);
                push(decoder.name(), "truth", &run_growl_truth_graph(model, decoder, &frames)?.groups);
            }
        }
    }
    Ok(out)
}

pub fn run(args: &EvalGroupsArgs) -> anyhow::Result<()> {
    anyhow::ensure!(args.runs >= 1, "--runs must be at least 1");
    if args.protocol == Protocol::LeaveOneVenueOut {
        return run_lovo(args);
    }
    let dataset_arg = args.dataset.as_deref().context("--dataset is required (or --protocol lovo)")?;
    anyhow::ensure!(args.ospace_blend.is_none(), "--ospace-blend applies to --protocol leave-one-venue-out");
    anyhow::ensure!(
        !((args.tune || !args.tune_on.is_empty()) && args.predictions.is_some()),
        "--tune chooses a method's parameters; it cannot apply to --predictions"
    );
    if args.tune && args.split != SplitPart::Test {
        eprintln!("warning: --tune scores on the training part too; only --split test is a fair report");
    }
    let rule = args.ordered_split.unwrap_or(SplitRule::Random { fraction: args.train_fraction });
    if args.protocol == Protocol::ThesisCode {
        eprintln!(
            "warning: --protocol thesis-code LEAKS GROUND TRUTH (GROWL's test graph is the true groups' \
             edges) and scores with a lenient F1; its numbers are not detection results"
        );
    }
    let extra_sets: Vec<ExtraSet> =
        args.also_test.iter().map(|s| parse_extra(s)).collect::<anyhow::Result<_>>()?;
    let dataset = data::load(dataset_arg)?;
    let annotated: Vec<&AnnotatedFrame> = dataset.frames.iter().filter(|f| f.groups.is_some()).collect();
    anyhow::ensure!(!annotated.is_empty(), "{} has no annotated frames", dataset.name);
    let tune_datasets: Vec<data::Dataset> =
        args.tune_on.iter().map(|d| data::load(d)).collect::<anyhow::Result<_>>()?;
    let tune_sets: Vec<Vec<&AnnotatedFrame>> =
        tune_datasets.iter().map(|d| d.frames.iter().filter(|f| f.groups.is_some()).collect()).collect();
    // Retrained GROWL models learn from --train-on's training part; when that is the evaluated
    // dataset, the same split seed keeps its test part unseen.
    let growl_train = if matches!(args.method, Method::Growl | Method::Igrowl)
        && (args.growl.retrain || args.runs > 1)
        && args.predictions.is_none()
    {
        let d = data::load(&args.growl.train_on)?;
        (d.name != dataset.name).then_some(d)
    } else {
        None
    };
    let growl_train_set: Option<(&data::Dataset, Vec<&AnnotatedFrame>)> =
        growl_train.as_ref().map(|d| (d, d.frames.iter().filter(|f| f.groups.is_some()).collect()));
    let predictions = match &args.predictions {
        Some(p) => Some(data::jsonl::read_predictions(p)?),
        None => None,
    };
    eprintln!(
        "evaluating {} on {} ({} annotated frames, split {:?}, {}, {} run(s), protocol {})",
        if predictions.is_some() { "predictions" } else { args.method.name() },
        dataset.name,
        annotated.len(),
        args.split,
        rule.describe(),
        args.runs,
        args.protocol.name()
    );

    let key = checkpoint_key();
    let mut done = match &args.checkpoint {
        Some(p) => read_checkpoint(p, &key)?,
        None => BTreeMap::new(),
    };
    if !done.is_empty() {
        eprintln!("resuming: {} of {} runs already in the checkpoint", done.len(), args.runs);
    }
    let mut results = Vec::with_capacity(args.runs);
    for r in 0..args.runs {
        let seed = args.seed + r as u64;
        if let Some(result) = done.remove(&r) {
            results.push(result);
            continue;
        }
        let frames: Vec<&AnnotatedFrame> =
            rule.select(annotated.len(), args.split, seed).into_iter().map(|i| annotated[i]).collect();
        anyhow::ensure!(!frames.is_empty(), "split {:?} of {} is empty", args.split, dataset.name);
        let code_rule = args.protocol == Protocol::ThesisCode;
        let mut extra = Vec::new();
        let (detected, us_per_frame, config_flags) = match &predictions {
            Some(pred) => {
                anyhow::ensure!(extra_sets.is_empty(), "--also-test needs a method, not --predictions");
                (join_predictions(pred, &frames)?, f64::NAN, "predictions".to_string())
            }
            None if args.method == Method::Ospace => {
                anyhow::ensure!(
                    !args.tune && args.tune_on.is_empty() && extra_sets.is_empty(),
                    "the o-space detector is tuned under --protocol lovo only; --tune, --tune-on and \
                     --also-test apply to AHC and GROWL"
                );
                let config = args.ospace.config();
                let run = run_ospace(&config, &frames)?;
                (run.groups, run.us_per_frame, format!("ospace {}", ospace_flags_of(&config)))
            }
            None if args.method == Method::Ahc => {
                let config = if args.tune || !args.tune_on.is_empty() {
                    let train_sets: Vec<Vec<&AnnotatedFrame>> = if args.tune_on.is_empty() {
                        vec![train_part(&annotated, &rule, seed)]
                    } else {
                        tune_sets.iter().map(|a| train_part(a, &rule, seed)).collect()
                    };
                    let orientations = orientations_for(train_sets.iter().flatten().copied());
                    let tuned = tune::tune(&tune::grid(&orientations), &train_sets, !args.json)?;
                    eprintln!(
                        "run {r}: tuned on {} training frames of {} set(s) over {} configs: best {} (train F1@2/3 {:.3}); best CH {} (train F1@2/3 {:.3})",
                        train_sets.iter().map(Vec::len).sum::<usize>(),
                        train_sets.len(),
                        tuned.tried,
                        flags_of(&tuned.best.0),
                        tuned.best.1.f1_t23,
                        flags_of(&tuned.best_ch.0),
                        tuned.best_ch.1.f1_t23
                    );
                    tuned.best.0
                } else {
                    args.ahc.config()
                };
                let run = run_ahc(&config, &frames)?;
                for set in &extra_sets {
                    extra.extend(score_extra(&Detector::Ahc(&config), set, &rule, seed)?);
                }
                (run.groups, run.us_per_frame, flags_of(&config))
            }
            None => {
                let ensemble = args.method == Method::Igrowl;
                let model = if args.growl.retrain || args.runs > 1 {
                    let (train_name, train_annotated) = growl_train_set.as_ref().map_or_else(
                        || (dataset.name.as_str(), annotated.clone()),
                        |(d, a)| (d.name.as_str(), a.clone()),
                    );
                    let train = train_part(&train_annotated, &rule, seed);
                    eprintln!(
                        "run {r}: training {} ({} member(s)) on {} frames of {train_name}",
                        args.method.name(),
                        args.growl.members(ensemble),
                        train.len()
                    );
                    let fraction = match rule {
                        SplitRule::Random { fraction } => fraction,
                        SplitRule::Ordered { .. } => f64::NAN,
                    };
                    let mut growl = args.growl.clone();
                    growl.truth_messages_default = code_rule;
                    growl.train(ensemble, &train, train_name, fraction, seed, !args.json)?
                } else {
                    args.growl.load(ensemble)?
                };
                let run = if code_rule {
                    run_growl_truth_graph(&model, args.growl.decoder, &frames)?
                } else {
                    run_growl_with(&model, args.growl.decoder, &frames)?
                };
                for set in &extra_sets {
                    extra.extend(score_extra(&Detector::Growl(&model), set, &rule, seed)?);
                }
                let mut variant = args.growl.variant_flags();
                if code_rule && args.growl.train_messages.is_none() && (args.growl.retrain || args.runs > 1) {
                    variant.push_str(if variant.is_empty() { "" } else { " " });
                    variant.push_str("--train-messages truth");
                }
                (
                    run.groups,
                    run.us_per_frame,
                    format!(
                        "{} --decoder {}{}{}",
                        args.method.name(),
                        args.growl.decoder.name(),
                        if variant.is_empty() { "" } else { " " },
                        variant
                    ),
                )
            }
        };
        let result = RunResult {
            eval: score(&detected, &frames, code_rule),
            us_per_frame,
            config_flags,
            extra,
            venue: None,
            trained_on: Vec::new(),
        };
        if let Some(p) = &args.checkpoint {
            append_checkpoint(p, &key, r, &result)?;
        }
        if args.runs > 1 {
            eprintln!("run {r}: F1@2/3 {:.4}", result.eval.f1_t23);
        }
        results.push(result);
    }
    report(args, &dataset.name, &results)
}

/// `--protocol leave-one-venue-out`: run r holds out venue `r % V` with training seed
/// `--seed + r / V`, so `--runs N` repeats every fold N times and a checkpoint resumes fold by fold.
fn run_lovo(args: &EvalGroupsArgs) -> anyhow::Result<()> {
    use crate::eval::lovo::{Fold, Venue};
    anyhow::ensure!(
        args.dataset.is_none() && args.predictions.is_none(),
        "--protocol leave-one-venue-out reads --venues; score GCFF or other predictions per venue with \
         --dataset V --predictions F --split all"
    );
    anyhow::ensure!(
        args.also_test.is_empty() && args.tune_on.is_empty() && args.ordered_split.is_none(),
        "--also-test, --tune-on and --ordered-split do not apply to leave-one-venue-out"
    );
    anyhow::ensure!(
        !(args.growl.retrain && args.growl.model.is_some()),
        "leave-one-venue-out trains a model per fold; --model would be one model for every venue"
    );
    if let Some(m) = args.normalise_spacing {
        anyhow::ensure!(m.is_finite() && m > 0.0, "--normalise-spacing must be a positive distance");
    }
    if let Some(w) = args.ospace_blend {
        anyhow::ensure!(
            matches!(args.method, Method::Growl | Method::Igrowl) && (0.0..=1.0).contains(&w),
            "--ospace-blend W (0 to 1) blends o-space evidence into GROWL or iGROWL"
        );
    }
    let load_venue = |spec: &str| -> anyhow::Result<Venue> {
        let mut frames = data::load(spec)?.frames;
        if let Some(m) = args.normalise_spacing {
            frames.iter_mut().for_each(|f| crate::eval::lovo::normalise_spacing(f, m));
        }
        Venue::new(spec, frames)
    };
    let venues: Vec<Venue> = args.venues.iter().map(|v| load_venue(v)).collect::<anyhow::Result<_>>()?;
    let synthetic = args.synthetic.as_deref().map(load_venue).transpose()?;
    let key = checkpoint_key();
    let mut done = match &args.checkpoint {
        Some(p) => read_checkpoint(p, &key)?,
        None => BTreeMap::new(),
    };
    let total = args.runs * venues.len();
    eprintln!(
        "leave-one-venue-out: {} over {} venues ({}), {} run(s) per venue{}",
        args.method.name(),
        venues.len(),
        args.venues.join(", "),
        args.runs,
        synthetic.as_ref().map_or(String::new(), |s| format!(", plus {} generated scenes", s.frames.len()))
    );
    if !done.is_empty() {
        eprintln!("resuming: {} of {total} folds already in the checkpoint", done.len());
    }
    let mut results = Vec::with_capacity(total);
    for r in 0..total {
        let (held_out, seed) = (r % venues.len(), args.seed + (r / venues.len()) as u64);
        if let Some(result) = done.remove(&r) {
            results.push(result);
            continue;
        }
        let fold = Fold::new(&venues, held_out, synthetic.as_ref())?;
        let label = &venues[held_out].label;
        let trained_on = fold.describe_training();
        eprintln!(
            "fold {r}: held out {label} ({} frames); learning from {}",
            fold.test.len(),
            trained_on.join(", ")
        );
        let (run, config_flags) = match args.method {
            Method::Ospace => {
                let (best, _) = tune_fold_ospace(args, &fold, r)?;
                (run_ospace(&best, &fold.test)?, format!("ospace {}", ospace_flags_of(&best)))
            }
            Method::Ahc => {
                let sets = fold.training_sets();
                let orientations = orientations_for(sets.iter().flatten().copied());
                let tuned = tune::tune(&tune::grid(&orientations), &sets, !args.json)?;
                eprintln!(
                    "fold {r}: tuned over {} configs: {} (training F1@2/3 {:.3})",
                    tuned.tried,
                    flags_of(&tuned.best.0),
                    tuned.best.1.f1_t23
                );
                (run_ahc(&tuned.best.0, &fold.test)?, flags_of(&tuned.best.0))
            }
            Method::Growl | Method::Igrowl => {
                let ensemble = args.method == Method::Igrowl;
                let train = fold.train_frames();
                let names: Vec<&str> = fold.train.iter().map(|s| s.label.as_str()).collect();
                let model =
                    args.growl.train(ensemble, &train, &names.join(" + "), f64::NAN, seed, !args.json)?;
                let variant = args.growl.variant_flags();
                let flags = format!(
                    "{} --decoder {}{}{}",
                    args.method.name(),
                    args.growl.decoder.name(),
                    if variant.is_empty() { "" } else { " " },
                    variant
                );
                match args.ospace_blend {
                    None => (run_growl_with(&model, args.growl.decoder, &fold.test)?, flags),
                    Some(w) => {
                        let (best, score) = tune_fold_ospace(args, &fold, r)?;
                        let flags =
                            format!("{flags} --ospace-blend {w} with ospace {}", ospace_flags_of(&best));
                        eprintln!("fold {r}: o-space tuned (training F1@2/3 {:.3}); {flags}", score.f1_t23);
                        (run_growl_ospace(&model, &best, w, &fold.test)?, flags)
                    }
                }
            }
        };
        let result = RunResult {
            eval: score(&run.groups, &fold.test, false),
            us_per_frame: run.us_per_frame,
            config_flags,
            extra: Vec::new(),
            venue: Some(label.clone()),
            trained_on,
        };
        eprintln!("fold {r}: {label} F1@2/3 {:.4}", result.eval.f1_t23);
        if let Some(p) = &args.checkpoint {
            append_checkpoint(p, &key, r, &result)?;
        }
        results.push(result);
    }
    report_lovo(args, &results)
}

/// The o-space configuration that scores best on the fold's training sets (never its held-out
/// venue), searched at `--stride-scale` (both scales when absent).
fn tune_fold_ospace(
    args: &EvalGroupsArgs,
    fold: &crate::eval::lovo::Fold,
    r: usize,
) -> anyhow::Result<(sang_perception::ospace::OspaceConfig, tune::Score)> {
    let sets = fold.training_sets();
    let orientations = orientations_for(sets.iter().flatten().copied());
    let scales = args.ospace.stride_scale.map_or(StrideScale::ALL.to_vec(), |s| vec![s]);
    let grid = tune::ospace_grid(&orientations, &scales);
    let (best, score) = tune::tune_ospace(&grid, &sets, !args.json)?;
    eprintln!(
        "fold {r}: o-space tuned over {} configs: {} (training F1@2/3 {:.3})",
        grid.len(),
        ospace_flags_of(&best),
        score.f1_t23
    );
    Ok((best, score))
}

/// Per venue (mean and standard deviation over its runs) and the mean over venues.
fn report_lovo(args: &EvalGroupsArgs, results: &[RunResult]) -> anyhow::Result<()> {
    const FIELDS: [&str; 5] = ["f1_t23", "f1_t1", "gtm", "count_mae", "us_per_frame"];
    println!("protocol  leave-one-venue-out ({} run(s) per venue, seeds {}..)", args.runs, args.seed);
    println!("method    {}", args.method.name());
    println!(
        "  {:<16} {:>6} {:>17} {:>17} {:>17} {:>17} {:>9}",
        "held-out venue", "frames", "F1@2/3", "F1@1", "GTM", "count MAE", "us/frame"
    );
    let mut per_venue = Vec::new();
    let mut venue_means: BTreeMap<&str, Vec<f64>> = BTreeMap::new();
    for (v, label) in args.venues.iter().enumerate() {
        let runs: Vec<&RunResult> = results.iter().skip(v).step_by(args.venues.len()).collect();
        let mut o = serde_json::Map::new();
        o.insert("venue".into(), json!(label));
        o.insert("frames".into(), json!(runs[0].eval.frames));
        o.insert("runs".into(), json!(runs.len()));
        o.insert("trained_on".into(), json!(runs[0].trained_on));
        o.insert("configs".into(), json!(runs.iter().map(|r| r.config_flags.as_str()).collect::<Vec<_>>()));
        let mut cells = Vec::new();
        for field in FIELDS {
            let xs: Vec<f64> = runs.iter().map(|r| lovo_field(r, field)).collect();
            let (m, s) = mean_std(&xs);
            o.insert(format!("{field}_mean"), num(m));
            o.insert(format!("{field}_std"), num(s));
            venue_means.entry(field).or_default().push(m);
            cells.push(if field == "us_per_frame" {
                format!("{m:>9.1}")
            } else {
                format!("{m:>8.4} ± {s:.4}")
            });
        }
        println!("  {label:<16} {:>6} {}", runs[0].eval.frames, cells.join(" "));
        per_venue.push(Value::Object(o));
    }
    let mut obj = serde_json::Map::new();
    obj.insert("protocol".into(), json!(Protocol::LeaveOneVenueOut.name()));
    obj.insert("method".into(), json!(args.method.name()));
    obj.insert("venues".into(), Value::Array(per_venue));
    obj.insert("runs".into(), json!(args.runs));
    let mut cells = Vec::new();
    for field in FIELDS {
        let m = venue_means[field].iter().sum::<f64>() / args.venues.len() as f64;
        obj.insert(field.into(), num(m));
        cells.push(if field == "us_per_frame" { format!("{m:>9.1}") } else { format!("{m:>8.4}         ") });
    }
    println!("  {:<16} {:>6} {}", "mean of venues", "", cells.join(" "));
    if args.json {
        println!("{}", Value::Object(obj));
    }
    Ok(())
}

fn lovo_field(r: &RunResult, field: &str) -> f64 {
    match field {
        "f1_t23" => r.eval.f1_t23,
        "f1_t1" => r.eval.f1_t1,
        "gtm" => r.eval.gtm,
        "count_mae" => r.eval.count_mae,
        _ => r.us_per_frame,
    }
}

/// JSON has no NaN: serde_json writes it as null, and this reads it back.
fn nan_if_null<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(<Option<f64> as serde::Deserialize>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// What identifies a run in a checkpoint: every flag except the checkpoint file, `--json` and
/// `--runs` (run r is the same whatever the run count, so a job can be extended from 10 to 30 runs).
fn checkpoint_key() -> String {
    normalised_key(&std::env::args().skip(1).collect::<Vec<_>>().join(" "))
}

/// A command line (or a stored key) without the flags that do not change a run's result.
fn normalised_key(line: &str) -> String {
    let mut key = Vec::new();
    let mut skip = false;
    for a in line.split(' ').filter(|a| !a.is_empty()) {
        if skip {
            skip = false;
        } else if a == "--checkpoint" || a == "--runs" {
            skip = true;
        } else if !a.starts_with("--checkpoint=") && !a.starts_with("--runs=") && a != "--json" {
            key.push(a);
        }
    }
    key.join(" ")
}

fn read_checkpoint(path: &std::path::Path, key: &str) -> anyhow::Result<BTreeMap<usize, RunResult>> {
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(BTreeMap::new()),
        Err(e) => return Err(e).with_context(|| format!("cannot read checkpoint {}", path.display())),
    };
    let mut done = BTreeMap::new();
    for (i, line) in text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty()) {
        let v: Value = serde_json::from_str(line)
            .with_context(|| format!("{}:{}: not a checkpoint line", path.display(), i + 1))?;
        if v["key"].as_str().map(normalised_key).as_deref() != Some(key) {
            anyhow::bail!(
                "{}:{}: the checkpoint belongs to another command ({}); use another file",
                path.display(),
                i + 1,
                v["key"]
            );
        }
        let run =
            v["run"].as_u64().with_context(|| format!("{}:{}: no run number", path.display(), i + 1))?;
        let result: RunResult = serde_json::from_value(v["result"].clone())
            .with_context(|| format!("{}:{}: bad run result", path.display(), i + 1))?;
        done.insert(run as usize, result);
    }
    Ok(done)
}

fn append_checkpoint(
    path: &std::path::Path,
    key: &str,
    run: usize,
    result: &RunResult,
) -> anyhow::Result<()> {
    use std::io::Write;
    let mut f = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)
        .with_context(|| format!("cannot open checkpoint {}", path.display()))?;
    // us_per_frame may be NaN (predictions): JSON has no NaN, so it is stored as null and read back.
    let line = json!({"key": key, "run": run, "result": result});
    writeln!(f, "{line}").with_context(|| format!("cannot write checkpoint {}", path.display()))?;
    Ok(())
}

/// The training part of a dataset's annotated frames for split seed `seed`.
fn train_part<'a>(annotated: &[&'a AnnotatedFrame], rule: &SplitRule, seed: u64) -> Vec<&'a AnnotatedFrame> {
    rule.parts(annotated.len(), seed).0.into_iter().map(|i| annotated[i]).collect()
}

/// Head orientation is only worth searching over where the data has it.
fn orientations_for<'a>(
    mut frames: impl Iterator<Item = &'a AnnotatedFrame>,
) -> Vec<sang_perception::features::Orientation> {
    use sang_perception::features::Orientation;
    if frames.any(|f| f.people.iter().any(|p| p.has_head())) {
        vec![Orientation::Body, Orientation::Head]
    } else {
        vec![Orientation::Body]
    }
}

/// Matches each frame to the prediction with the same timestamp.
fn join_predictions(
    pred: &[(f64, Vec<Vec<u32>>)],
    frames: &[&AnnotatedFrame],
) -> anyhow::Result<Vec<Vec<Vec<u32>>>> {
    frames
        .iter()
        .map(|f| {
            pred.iter()
                .find(|(t, _)| (t - f.t).abs() <= 1e-6)
                .map(|(_, g)| g.clone())
                .with_context(|| format!("the predictions have no frame at t={}", f.t))
        })
        .collect()
}

/// The scalar fields of the contract, in order.
fn scalars(e: &GroupEvaluation, us_per_frame: f64) -> [(&'static str, f64); 10] {
    [
        ("frames", e.frames as f64),
        ("f1_t23", e.f1_t23),
        ("f1_t1", e.f1_t1),
        ("gtm", e.gtm),
        ("precision_t23", e.precision_t23),
        ("recall_t23", e.recall_t23),
        ("frame_mean_f1_t23", e.frame_mean_f1_t23),
        ("count_mae", e.count_mae),
        ("count_rmse", e.count_rmse),
        ("us_per_frame", us_per_frame),
    ]
}

fn mean_std(xs: &[f64]) -> (f64, f64) {
    let n = xs.len() as f64;
    let mean = xs.iter().sum::<f64>() / n;
    // Sample standard deviation, as the thesis's sigma over repeated runs.
    let var = if xs.len() > 1 { xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0) } else { 0.0 };
    (mean, var.sqrt())
}

fn num(x: f64) -> Value {
    if x.is_finite() {
        json!(x)
    } else {
        Value::Null
    }
}

/// Mean and standard deviation over runs of every `--also-test` combination, printed as a table and
/// returned as `{set: {"decoder/graph/rule": {f1_t23_mean, ...}}}`.
fn report_extra(results: &[RunResult]) -> Value {
    let mut cols: BTreeMap<(String, String), Vec<&GroupEvaluation>> = BTreeMap::new();
    for r in results {
        for e in &r.extra {
            cols.entry((e.set.clone(), e.label())).or_default().push(&e.eval);
        }
    }
    println!(
        "also tested ({} runs; graph truth = LEAKS GROUND TRUTH; rule thesis-code = lenient F1):",
        results.len()
    );
    println!("  {:<28} {:<38} {:>17} {:>17} {:>17}", "set", "decoder/graph/rule", "F1@2/3", "F1@1", "GTM");
    let mut out = serde_json::Map::new();
    for ((set, label), evals) in &cols {
        let mut o = serde_json::Map::new();
        let col =
            |f: &dyn Fn(&GroupEvaluation) -> f64| mean_std(&evals.iter().map(|e| f(e)).collect::<Vec<_>>());
        let fields: [(&str, (f64, f64)); 6] = [
            ("f1_t23", col(&|e| e.f1_t23)),
            ("f1_t1", col(&|e| e.f1_t1)),
            ("gtm", col(&|e| e.gtm)),
            ("precision_t23", col(&|e| e.precision_t23)),
            ("recall_t23", col(&|e| e.recall_t23)),
            ("frames", col(&|e| e.frames as f64)),
        ];
        let pm = |(m, s): (f64, f64)| if m.is_finite() { format!("{m:.4} ± {s:.4}") } else { "-".into() };
        println!(
            "  {set:<28} {label:<38} {:>17} {:>17} {:>17}",
            pm(fields[0].1),
            pm(fields[1].1),
            pm(fields[2].1)
        );
        for (k, (m, s)) in fields {
            o.insert(format!("{k}_mean"), num(m));
            o.insert(format!("{k}_std"), num(s));
        }
        o.insert("runs".into(), json!(evals.len()));
        out.entry(set.clone())
            .or_insert_with(|| json!({}))
            .as_object_mut()
            .map(|m| m.insert(label.clone(), Value::Object(o)));
    }
    Value::Object(out)
}

fn report(args: &EvalGroupsArgs, dataset: &str, results: &[RunResult]) -> anyhow::Result<()> {
    let first = &results[0];
    let rule = args.ordered_split.unwrap_or(SplitRule::Random { fraction: args.train_fraction });
    println!("dataset   {dataset}  (split {:?}, {})", args.split, rule.describe());
    println!("method    {}", first.config_flags);
    println!("protocol  {}", args.protocol.name());
    let mut obj = serde_json::Map::new();
    obj.insert("dataset".into(), json!(dataset));
    obj.insert("method".into(), json!(first.config_flags));
    obj.insert("protocol".into(), json!(args.protocol.name()));
    obj.insert("split_rule".into(), json!(rule.describe()));
    if !first.extra.is_empty() {
        obj.insert("also_test".into(), report_extra(results));
    }
    if results.len() == 1 {
        let e = &first.eval;
        for (k, v) in scalars(e, first.us_per_frame) {
            obj.insert(k.into(), if k == "frames" { json!(e.frames) } else { num(v) });
        }
        println!(
            "F1@2/3 {:.4}  F1@1 {:.4}  GTM {:.4}  P@2/3 {:.4}  R@2/3 {:.4}  frame-mean F1@2/3 {:.4}",
            e.f1_t23, e.f1_t1, e.gtm, e.precision_t23, e.recall_t23, e.frame_mean_f1_t23
        );
        println!(
            "group count MAE {:.3}  RMSE {:.3}  over {} frames; {:.2} us/frame",
            e.count_mae, e.count_rmse, e.frames, first.us_per_frame
        );
        println!("size  truth  found  recall   detected  matched  precision   (T = 2/3, summed over frames)");
        for row in &e.by_size {
            let ratio =
                |a: usize, b: usize| if b > 0 { format!("{:.3}", a as f64 / b as f64) } else { "-".into() };
            println!(
                "{:>4}  {:>5}  {:>5}  {:>6}   {:>8}  {:>7}  {:>9}",
                row.size,
                row.truth,
                row.found,
                ratio(row.found, row.truth),
                row.detected,
                row.matched,
                ratio(row.matched, row.detected)
            );
        }
        obj.insert("by_size".into(), serde_json::to_value(&e.by_size)?);
    } else {
        let mut columns: BTreeMap<&str, Vec<f64>> = BTreeMap::new();
        for r in results {
            for (k, v) in scalars(&r.eval, r.us_per_frame) {
                columns.entry(k).or_default().push(v);
            }
        }
        println!(
            "{} runs (split seeds {}..{}):",
            results.len(),
            args.seed,
            args.seed + results.len() as u64 - 1
        );
        for (k, _) in scalars(&first.eval, 0.0) {
            let (m, s) = mean_std(&columns[k]);
            println!("  {k:<18} {m:.4} ± {s:.4}");
            obj.insert(format!("{k}_mean"), num(m));
            obj.insert(format!("{k}_std"), num(s));
        }
        obj.insert("runs".into(), json!(results.len()));
    }
    if args.json {
        println!("{}", Value::Object(obj));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::normalised_key;

    #[test]
    fn checkpoint_keys_ignore_run_count_output_and_file() {
        let a =
            normalised_key("eval groups --method growl --runs 30 --json --checkpoint a.jsonl --split test");
        let b = normalised_key("eval groups --method growl --runs=10 --checkpoint=b.jsonl --split test");
        assert_eq!(a, "eval groups --method growl --split test");
        assert_eq!(a, b);
        assert_ne!(a, normalised_key("eval groups --method igrowl --split test"));
    }
}
