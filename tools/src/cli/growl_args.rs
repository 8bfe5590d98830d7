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
}

impl GrowlArgs {
    /// The model to run: the given file, or the shipped GROWL / iGROWL.
    pub fn load(&self, ensemble: bool) -> anyhow::Result<GrowlModel> {
        match &self.model {
            Some(p) => Ok(GrowlModel::from_file(p)?),
            None => shipped_growl(ensemble),
        }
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
            ensemble: if ensemble { 5 } else { 1 },
            augment_rotation: true,
            spec: GraphSpec { orientation: Orientation::Head, ..GraphSpec::default() },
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
