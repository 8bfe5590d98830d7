//! Grid search of AHC's choices on a training split. Only training frames are ever scored here; the
//! chosen configuration is then reported on frames it never saw.

use indicatif::{ProgressBar, ProgressStyle};
use sang_perception::ahc::{AhcConfig, Linkage, Selection};
use sang_perception::features::{Orientation, TopDownFeatures};
use sang_perception::ospace::{OspaceConfig, StrideScale};

use crate::data::AnnotatedFrame;
use crate::detect::{run_ahc, run_ospace, DetectorRun};
use crate::eval::groups::{evaluate, FramePair, GroupEvaluation};

/// Every configuration the search tries.
pub fn grid(orientations: &[Orientation]) -> Vec<AhcConfig> {
    let strides: Vec<f64> = (3..=12).map(|i| f64::from(i) / 10.0).collect();
    // Cut heights: metres for raw features, fractions of the frame's extent when normalised.
    let metric_cuts: Vec<f64> = (1..=30).map(|i| f64::from(i) / 10.0).collect();
    let unit_cuts: Vec<f64> = (1..=20).map(|i| f64::from(i) / 40.0).collect();
    let mut out = Vec::new();
    for linkage in Linkage::ALL {
        for features in [TopDownFeatures::Position, TopDownFeatures::OSpace, TopDownFeatures::Both] {
            let feature_strides: &[f64] =
                if features == TopDownFeatures::Position { &[0.6] } else { &strides };
            let feature_orientations: &[Orientation] =
                if features == TopDownFeatures::Position { &[Orientation::Body] } else { orientations };
            for normalise in [false, true] {
                let cuts = if normalise { &unit_cuts } else { &metric_cuts };
                let selections = [Selection::CalinskiHarabasz, Selection::DaviesBouldin]
                    .into_iter()
                    .chain(cuts.iter().map(|&d| Selection::Cut(d)));
                for selection in selections {
                    for &stride in feature_strides {
                        for &orientation in feature_orientations {
                            out.push(AhcConfig {
                                linkage,
                                selection,
                                features,
                                orientation,
                                stride,
                                normalise,
                                ..AhcConfig::default()
                            });
                        }
                    }
                }
            }
        }
    }
    out
}

/// The outcome of a search: the best configuration overall and the best using CH selection (the
/// thesis's own rule), each with its score: the mean over the training sets of (F1@2/3, GTM).
#[derive(Debug, Clone)]
pub struct Tuned {
    pub best: (AhcConfig, Score),
    pub best_ch: (AhcConfig, Score),
    pub tried: usize,
}

/// Mean F1@2/3 and mean GTM over the training sets; compared in that order.
#[derive(Debug, Clone, Copy, PartialEq, PartialOrd)]
pub struct Score {
    pub f1_t23: f64,
    pub gtm: f64,
}

/// Scores every configuration on each training set and keeps the best by mean F1@2/3, then mean GTM.
/// Each set weighs the same whatever its frame count, so one large dataset cannot decide alone.
pub fn tune(
    configs: &[AhcConfig],
    train_sets: &[Vec<&AnnotatedFrame>],
    progress: bool,
) -> anyhow::Result<Tuned> {
    let mut best: Option<(AhcConfig, Score)> = None;
    let mut best_ch: Option<(AhcConfig, Score)> = None;
    let better = |s: Score, old: &Option<(AhcConfig, Score)>| old.as_ref().is_none_or(|(_, o)| s > *o);
    score_grid("AHC", configs, train_sets, progress, run_ahc, |config, score| {
        if better(score, &best) {
            best = Some((*config, score));
        }
        if config.selection == Selection::CalinskiHarabasz && better(score, &best_ch) {
            best_ch = Some((*config, score));
        }
    })?;
    match (best, best_ch) {
        (Some(best), Some(best_ch)) => Ok(Tuned { best, best_ch, tried: configs.len() }),
        _ => anyhow::bail!("the tuning grid has no CH configuration"),
    }
}

/// One configuration's evaluation on annotated frames.
pub fn score_config(config: &AhcConfig, frames: &[&AnnotatedFrame]) -> anyhow::Result<GroupEvaluation> {
    Ok(evaluate_run(&run_ahc(config, frames)?, frames))
}

/// A detector run scored against the annotations of the frames it ran on.
fn evaluate_run(run: &DetectorRun, frames: &[&AnnotatedFrame]) -> GroupEvaluation {
    let pairs: Vec<FramePair> = run
        .groups
        .iter()
        .zip(frames)
        .filter_map(|(d, f)| f.groups.as_ref().map(|t| FramePair::new(d, t)))
        .collect();
    evaluate(&pairs)
}

/// Every o-space configuration the search tries at the given scales: strides, label costs
/// (squared units: a group explains votes to within 0.2-1.1 units) and visibility radii in the
/// scale's units (metres, or the frame's median nearest-neighbour distances).
pub fn ospace_grid(orientations: &[Orientation], scales: &[StrideScale]) -> Vec<OspaceConfig> {
    let mut out = Vec::new();
    for &scale in scales {
        // A metre-scale stride of 0.3-1.0 m; in spacings, the same span around SALSA's 0.7 m.
        let strides: Vec<f32> = match scale {
            StrideScale::Metric => (6..=20).map(|i| i as f32 * 0.05).collect(),
            StrideScale::Spacing => (8..=30).step_by(2).map(|i| i as f32 * 0.05).collect(),
        };
        let unit2 = match scale {
            StrideScale::Metric => 1.0,
            StrideScale::Spacing => 1.0 / (0.7f32 * 0.7),
        };
        let reach: [f32; 10] = [0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0, 1.2];
        let visibility: [f32; 3] = match scale {
            StrideScale::Metric => [0.0, 0.15, 0.3],
            StrideScale::Spacing => [0.0, 0.2, 0.4],
        };
        for &stride in &strides {
            for r in reach {
                for &v in &visibility {
                    for &orientation in orientations {
                        out.push(OspaceConfig {
                            stride,
                            scale,
                            label_cost: r * r * unit2,
                            visibility: v,
                            orientation,
                        });
                    }
                }
            }
        }
    }
    out
}

/// Scores every configuration with `run` on each training set and keeps the best by mean F1@2/3
/// over the sets, then mean GTM (each set weighs the same, as in [`tune`]). `run` sees only the
/// frames of `train_sets`.
pub fn search<C: Copy>(
    what: &str,
    configs: &[C],
    train_sets: &[Vec<&AnnotatedFrame>],
    progress: bool,
    run: impl FnMut(&C, &[&AnnotatedFrame]) -> anyhow::Result<DetectorRun>,
) -> anyhow::Result<(C, Score)> {
    let mut best: Option<(C, Score)> = None;
    score_grid(what, configs, train_sets, progress, run, |config, score| {
        if best.as_ref().is_none_or(|(_, o)| score > *o) {
            best = Some((*config, score));
        }
    })?;
    best.ok_or_else(|| anyhow::anyhow!("the {what} tuning grid is empty"))
}

/// Runs every configuration with `run` on each training set, with a progress bar, and hands each
/// configuration's mean (F1@2/3, GTM) over the sets to `keep`.
fn score_grid<C>(
    what: &str,
    configs: &[C],
    train_sets: &[Vec<&AnnotatedFrame>],
    progress: bool,
    mut run: impl FnMut(&C, &[&AnnotatedFrame]) -> anyhow::Result<DetectorRun>,
    mut keep: impl FnMut(&C, Score),
) -> anyhow::Result<()> {
    anyhow::ensure!(
        !train_sets.is_empty()
            && train_sets.iter().all(|s| !s.is_empty() && s.iter().all(|f| f.groups.is_some())),
        "tuning needs annotated frames in every training set"
    );
    let bar = if progress { ProgressBar::new(configs.len() as u64) } else { ProgressBar::hidden() };
    bar.set_style(
        ProgressStyle::with_template(&format!(
            "tuning {what} {{bar:40}} {{pos}}/{{len}} configs, eta {{eta}}"
        ))
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    for config in configs {
        let mut sum = Score { f1_t23: 0.0, gtm: 0.0 };
        for train in train_sets {
            let e = evaluate_run(&run(config, train)?, train);
            sum.f1_t23 += e.f1_t23;
            sum.gtm += e.gtm;
        }
        let n = train_sets.len() as f64;
        keep(config, Score { f1_t23: sum.f1_t23 / n, gtm: sum.gtm / n });
        bar.inc(1);
    }
    bar.finish_and_clear();
    Ok(())
}

/// The o-space configuration of `configs` that scores best on `train_sets`.
pub fn tune_ospace(
    configs: &[OspaceConfig],
    train_sets: &[Vec<&AnnotatedFrame>],
    progress: bool,
) -> anyhow::Result<(OspaceConfig, Score)> {
    search("o-space", configs, train_sets, progress, run_ospace)
}
