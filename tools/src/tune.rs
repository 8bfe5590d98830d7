//! Grid search of AHC's choices on a training split. Only training frames are ever scored here; the
//! chosen configuration is then reported on frames it never saw.

use indicatif::{ProgressBar, ProgressStyle};
use sang_perception::ahc::{AhcConfig, Linkage, Selection};
use sang_perception::features::{Orientation, TopDownFeatures};

use crate::data::AnnotatedFrame;
use crate::detect::run_ahc;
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
    anyhow::ensure!(
        !train_sets.is_empty()
            && train_sets.iter().all(|s| !s.is_empty() && s.iter().all(|f| f.groups.is_some())),
        "tuning needs annotated frames in every training set"
    );
    let bar = if progress { ProgressBar::new(configs.len() as u64) } else { ProgressBar::hidden() };
    bar.set_style(
        ProgressStyle::with_template("tuning AHC {bar:40} {pos}/{len} configs, eta {eta}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let mut best: Option<(AhcConfig, Score)> = None;
    let mut best_ch: Option<(AhcConfig, Score)> = None;
    let better = |s: Score, old: &Option<(AhcConfig, Score)>| old.as_ref().is_none_or(|(_, o)| s > *o);
    for config in configs {
        let mut sum = Score { f1_t23: 0.0, gtm: 0.0 };
        for train in train_sets {
            let e = score_config(config, train)?;
            sum.f1_t23 += e.f1_t23;
            sum.gtm += e.gtm;
        }
        let n = train_sets.len() as f64;
        let score = Score { f1_t23: sum.f1_t23 / n, gtm: sum.gtm / n };
        if better(score, &best) {
            best = Some((*config, score));
        }
        if config.selection == Selection::CalinskiHarabasz && better(score, &best_ch) {
            best_ch = Some((*config, score));
        }
        bar.inc(1);
    }
    bar.finish_and_clear();
    match (best, best_ch) {
        (Some(best), Some(best_ch)) => Ok(Tuned { best, best_ch, tried: configs.len() }),
        _ => anyhow::bail!("the tuning grid has no CH configuration"),
    }
}

/// One configuration's evaluation on annotated frames.
pub fn score_config(config: &AhcConfig, frames: &[&AnnotatedFrame]) -> anyhow::Result<GroupEvaluation> {
    let run = run_ahc(config, frames)?;
    let pairs: Vec<FramePair> = run
        .groups
        .iter()
        .zip(frames)
        .filter_map(|(d, f)| f.groups.as_ref().map(|t| FramePair::new(d, t)))
        .collect();
    Ok(evaluate(&pairs))
}
