//! The GROWL / iGROWL choices of `sang groups` and `sang eval groups`.

use std::path::PathBuf;

use clap::Args;
use sang_perception::growl::{Decoder, GraphSpec, GrowlModel};
use sang_perception::Orientation;

use crate::data::AnnotatedFrame;
use crate::detect::shipped_growl;
use crate::train::growl::{train_growl, GrowlTrainOptions, TrainingData};

#[derive(Debug, Clone, Args)]
pub struct GrowlArgs {
    /// GROWL weights (safetensors from `sang train growl`); default: the shipped model, trained on 60 %
    /// of SALSA-PS (seed 0).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// How groups are read from the predicted links: threshold (the thesis: p >= 0.5, connected
    /// components) or average-linkage (cannot chain two groups through one wrong link).
    #[arg(long, default_value = "average-linkage")]
    pub decoder: Decoder,
    /// Train a fresh model for every run instead of loading one (implied by --runs > 1): on the
    /// training part of --train-on with that run's split seed, with the shipped recipe.
    #[arg(long)]
    pub retrain: bool,
    /// Dataset the retrained models learn from (its training part only).
    #[arg(long, default_value = "salsa-ps")]
    pub train_on: String,
    /// Epochs per retrained model.
    #[arg(long, default_value_t = 100)]
    pub epochs: usize,
    /// Ensemble size k of retrained models (default: 1 for growl, 5 for igrowl); the thesis's
    /// Fig. 5.6 study tries 2, 3, 5 and 10.
    #[arg(long)]
    pub ensemble: Option<usize>,
    /// Retrained models drop random negatives until S_n - S_p < X (directed edge counts, the thesis's
    /// x in 25000, 50000, 60000, 65000).
    #[arg(long)]
    pub downsample: Option<i64>,
    /// Retrained models without negative injection (the thesis's ablation).
    #[arg(long)]
    pub no_negative_injection: bool,
    /// Retrained models without orientation (GROWL-O, the thesis's Table 5.2): position only.
    #[arg(long)]
    pub no_orientation: bool,
    /// Retrained models read the pair distance over the frame's median nearest-neighbour distance
    /// instead of over its RMS spread, which grows with the number of people (issue 20).
    #[arg(long)]
    pub spacing_normalised: bool,
    /// Retrained models also learn from every training frame stretched by a random factor in
    /// [1/S, S] about its centroid, fresh each epoch (scale augmentation; 1 = off).
    #[arg(long, default_value_t = 1.0)]
    pub augment_scale: f32,
    /// Training message graph of retrained models: `full` (the thesis text) or `truth` (ground-truth
    /// edges, as the authors' script trains, inferred). Default: `truth` under `--protocol
    /// thesis-code`, `full` otherwise.
    #[arg(long, value_parser = ["full", "truth"])]
    pub train_messages: Option<String>,
    /// Set by `sang eval groups` from --protocol (not a flag): the default of --train-messages.
    #[arg(skip)]
    pub truth_messages_default: bool,
}

impl GrowlArgs {
    /// The model to run: the given file, or the shipped GROWL / iGROWL.
    pub fn load(&self, ensemble: bool) -> anyhow::Result<GrowlModel> {
        match &self.model {
            Some(p) => Ok(GrowlModel::from_file(p)?),
            None => shipped_growl(ensemble),
        }
    }

    /// Whether retrained models pass training messages along ground-truth edges only.
    pub fn truth_messages(&self) -> bool {
        self.train_messages.as_deref().map_or(self.truth_messages_default, |m| m == "truth")
    }

    /// Members of a retrained model.
    pub fn members(&self, ensemble: bool) -> usize {
        self.ensemble.unwrap_or(if ensemble { 5 } else { 1 })
    }

    /// The training choices that differ from the shipped recipe, as flags (empty for the recipe).
    pub fn variant_flags(&self) -> String {
        let mut v = Vec::new();
        if let Some(k) = self.ensemble {
            v.push(format!("--ensemble {k}"));
        }
        if let Some(x) = self.downsample {
            v.push(format!("--downsample {x}"));
        }
        if self.no_negative_injection {
            v.push("--no-negative-injection".to_owned());
        }
        if self.no_orientation {
            v.push("--no-orientation".to_owned());
        }
        if let Some(m) = &self.train_messages {
            v.push(format!("--train-messages {m}"));
        }
        if self.spacing_normalised {
            v.push("--spacing-normalised".to_owned());
        }
        if self.augment_scale != 1.0 {
            v.push(format!("--augment-scale {}", self.augment_scale));
        }
        if self.epochs != 100 {
            v.push(format!("--epochs {}", self.epochs));
        }
        v.join(" ")
    }

    /// The shipped models' recipe (`models/README.md`), on `train` frames, with split seed `seed`.
    pub fn train(
        &self,
        ensemble: bool,
        train: &[&AnnotatedFrame],
        dataset: &str,
        fraction: f64,
        seed: u64,
        progress: bool,
    ) -> anyhow::Result<GrowlModel> {
        let opts = GrowlTrainOptions {
            epochs: self.epochs,
            seed,
            ensemble: self.members(ensemble),
            downsample: self.downsample,
            negative_injection: !self.no_negative_injection,
            truth_messages: self.truth_messages(),
            augment_rotation: true,
            augment_scale: self.augment_scale,
            spec: GraphSpec {
                orientation: Orientation::Head,
                use_orientation: !self.no_orientation,
                spacing_normalised: self.spacing_normalised,
                ..GraphSpec::default()
            },
            data: TrainingData {
                dataset: dataset.to_owned(),
                split_fraction: Some(fraction),
                split_seed: Some(seed),
            },
            ..GrowlTrainOptions::default()
        };
        train_growl(train, &opts, progress)?.model()
    }
}
