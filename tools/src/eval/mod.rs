//! Off-board evaluation: group-detection scores, dataset splits, running a detector over a dataset,
//! the GROWL epoch search ([`growl_search`]) and navigation ([`nav`]).

pub mod episode_log;
pub mod groups;
pub mod growl_search;
pub mod lovo;
pub mod nav;
pub mod perception;
pub mod render;
pub mod split;
