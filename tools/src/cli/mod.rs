//! The `sang` subcommands. Each module parses its flags and calls the library; none holds logic that
//! another command would need.

pub mod ahc_args;
pub mod bench_cmd;
pub mod bench_render;
pub mod data_cmd;
pub mod eval_groups;
pub mod eval_nav;
pub mod eval_perception;
pub mod eval_robustness;
pub mod faults_cmd;
pub mod faults_mp;
pub mod groups_cmd;
pub mod growl_args;
pub mod ospace_args;
pub mod replay_cmd;
pub mod teleop_cmd;
pub mod train_cmd;
pub mod train_perception;
pub mod train_policy_args;

/// `--groups`: a [`sang_stack::GroupsMethod`] name.
pub fn groups_method(s: &str) -> Result<sang_stack::GroupsMethod, sang_stack::Error> {
    sang_stack::GroupsMethod::parse(s)
}

/// `--people`: a [`sang_stack::PeopleSource`] name.
pub fn people_source(s: &str) -> Result<sang_stack::PeopleSource, sang_stack::Error> {
    sang_stack::PeopleSource::parse(s)
}
