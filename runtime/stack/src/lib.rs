//! The sang onboard stack: the cycle declared once ([`graph`]), the stack assembled from the four
//! onboard crates for simulation and replay ([`stack`], [`robot`], [`replay`]), the recorder's
//! Foxglove views ([`foxglove`]), fault injection from outside the stages ([`faults`]), the
//! multi-process launcher and node ([`launcher`], [`node`]) and the run the robot binaries make
//! ([`run`]). Binaries: `sang-robot` (in-process, or launcher of the nodes) and `sang-node` (one
//! stage per process, building only that stage). Nothing here links training, plotting, terminal
//! UI or a command-line framework (`tests/onboard_tree.rs`).

pub mod args;
pub mod base;
pub mod config;
pub mod faults;
pub mod foxglove;
pub mod graph;
pub mod launcher;
pub mod messages;
pub mod node;
pub mod replay;
pub mod report;
pub mod robot;
pub mod run;
pub mod run_info;
pub mod stack;
mod transport;

pub use faults::Faults;
pub use graph::{stage, PeopleSource, PUBLISH_ORDER};
pub use replay::ReplaySource;
pub use robot::{GroupsMethod, LoadedPolicy, DEFAULT_POLICY};
pub use run_info::{RunInfo, RUN_METADATA};
pub use stack::{executor_config, Source, Stack};

/// A name that is not one of the choices (a people source, a groups method).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum Error {
    /// `name` is no `what`.
    #[error("unknown {what} {name:?} ({choices})")]
    UnknownName {
        /// What was named.
        what: &'static str,
        /// The name given.
        name: String,
        /// The names there are.
        choices: &'static str,
    },
}

/// `sang-node`'s (and `sang node`'s) main: one stage of the cycle as its own process.
pub fn node_main(args: impl IntoIterator<Item = String>) -> std::process::ExitCode {
    let mut args = args.into_iter().peekable();
    if args.peek().is_some_and(|a| a == "--fingerprint") {
        // What the launcher asks before it runs this binary as its nodes.
        println!("{}", launcher::ONBOARD_FINGERPRINT);
        return std::process::ExitCode::SUCCESS;
    }
    args::exit_code(node::NodeArgs::parse(args), node::NodeArgs::USAGE, |a| node::run_node(&a))
}

/// `sang-robot`'s (and `sang run`'s) main: a run, in-process or as a launcher of nodes; `node
/// <STAGE> ...` runs one node (the launcher's fallback when no `sang-node` is beside it).
pub fn robot_main(args: impl IntoIterator<Item = String>) -> std::process::ExitCode {
    let mut args = args.into_iter().peekable();
    if args.peek().is_some_and(|a| a == "node") {
        args.next();
        return node_main(args);
    }
    run_main(args)
}

/// `sang run`'s main: a run, in-process or as a launcher of nodes.
pub fn run_main(args: impl IntoIterator<Item = String>) -> std::process::ExitCode {
    args::exit_code(run::RunArgs::parse(args), run::RunArgs::USAGE, |a| run::run(&a))
}
