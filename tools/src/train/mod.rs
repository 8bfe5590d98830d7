//! Off-board training (candle lives here and nowhere else): [`growl`] trains GROWL / iGROWL link
//! predictors and writes safetensors weights for `sang_perception::growl`; [`perception`] trains the
//! person detector and orientation network ([`cnn`]) and writes ONNX for `sang_perception::people`;
//! [`plot`] draws loss curves.

pub mod cnn;
pub mod growl;
pub mod perception;
pub mod plot;
pub mod policy;

pub use growl::{
    forward_logits, forward_probabilities, train_growl, GrowlTrainOptions, SampleCounts, TrainedGrowl,
    TrainingData,
};
