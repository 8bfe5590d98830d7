//! sang-perception: from people seen top-down to the conversational groups they stand in.
//!
//! Data flow: [`scene`] (people, frames, groupings) -> [`features`] (what a detector clusters on) ->
//! [`ahc`] (agglomerative clustering and the choice of the number of groups).
#![cfg_attr(not(test), deny(clippy::unwrap_used, clippy::expect_used))]

pub mod ahc;
pub mod features;
pub mod group_space;
pub mod growl;
pub mod ospace;
pub mod people;
pub mod scene;
pub mod stage;

pub use ahc::{
    calinski_harabasz, davies_bouldin, AhcConfig, AhcDetector, AhcError, Decision, Dendrogram, Linkage,
    Merge, ScoreError, Selection, DEFAULT_FALLBACK_CUT_M,
};
pub use features::{
    BoxObservation, FeatureError, FeatureMatrix, ImageFeatures, Orientation, ParseChoiceError,
    TopDownFeatures, MAX_FEATURES,
};
pub use ospace::{OspaceConfig, OspaceDetector, OspaceError, OspaceReport, StrideScale};
pub use scene::{wrap_angle, CapacityExceeded, Frame, Grouping, Person, MAX_PEOPLE};
