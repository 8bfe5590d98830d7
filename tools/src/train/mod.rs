//! Off-board training (candle lives here and nowhere else): [`growl`] trains GROWL / iGROWL link
//! predictors and writes safetensors weights for `sang_perception::growl`; [`plot`] draws loss curves.

pub mod growl;
pub mod plot;
pub mod policy;

pub use growl::{
    forward_logits, forward_probabilities, train_growl, GrowlTrainOptions, SampleCounts, TrainedGrowl,
    TrainingData,
};
