//! People from raw sensors (thesis chapters 4 and 5): detect people in the depth image, estimate
//! their body orientation from depth crops, compute the thesis's weighted depth feature and project
//! them to the top-down frame the group detectors use.
//!
//! - [`boxes`]: pixel boxes, IoU, fixed-capacity detections and greedy NMS.
//! - [`encode`]: the fixed-size network inputs and outputs: depth image to detector input, detector
//!   output grid to boxes (top-K, NMS), depth crop to orientation input. Training (in `tools/`) uses
//!   the very same functions, so what the networks see onboard is what they learnt from.
//! - [`depth`]: the weighted-average depth of a box (Eq. 4.1-4.2) and a robust box depth.
//! - [`place`]: detections placed on the floor, fragments of one person merged.
//! - [`project`]: the thesis's top-down projection and the metric one through the camera.
//! - [`onnx`]: the detector and the orientation network run with tract at a fixed input size.
//! - [`worker`]: a network run on a dedicated thread, so the cycle thread allocates nothing.
//! - [`geometric`]: the model-free fallback detector from LiDAR leg clusters.
//! - [`stage`]: the people stage of the cycle: depth image and scan -> people.

pub mod boxes;
pub mod depth;
pub mod encode;
pub mod geometric;
pub mod onnx;
pub mod place;
pub mod project;
pub mod stage;
pub mod worker;

pub use boxes::{Detections, PixelBox};
pub use project::{CameraModel, Pose2};
