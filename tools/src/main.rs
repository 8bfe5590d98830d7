//! `sang`: the command line of the sang stack (DESIGN.md, "Command line").

use clap::{Parser, Subcommand};
use sang_runtime::alloc_counter::CountingAllocator;
use sang_tools::cli::{
    bench_cmd, data_cmd, eval_groups, eval_nav, eval_perception, eval_robustness, groups_cmd, replay_cmd,
    teleop_cmd, train_cmd,
};

// Counts this thread's allocations so `sang run` and `sang bench` can report allocations per cycle
// per stage (a thread-local increment per allocation; no other cost).
#[global_allocator]
static ALLOC: CountingAllocator = CountingAllocator;

#[derive(Debug, Parser)]
#[command(name = "sang", version, about = "Socially-aware navigation among conversational groups")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run the onboard loop on a simulated episode (in-process, lockstep); `sang run --help`.
    Run(OnboardArgs),
    /// Re-run a recording's inputs through the stack; --verify compares every output bit for bit.
    Replay(replay_cmd::ReplayArgs),
    /// Benchmarks.
    #[command(subcommand)]
    Bench(bench_cmd::BenchCommand),
    /// One stage of the cycle as its own process (launched by `sang run --multiprocess`); `sang node --help`.
    Node(OnboardArgs),
    /// Detect groups in frames JSON lines and write groupings as JSON lines.
    Groups(groups_cmd::GroupsArgs),
    /// Evaluate against ground truth.
    #[command(subcommand)]
    Eval(EvalCommand),
    /// Convert datasets.
    #[command(subcommand)]
    Data(data_cmd::DataCommand),
    /// Pictures of navigation episodes.
    #[command(subcommand)]
    Render(RenderCommand),
    /// Train models (GROWL / iGROWL group detectors, navigation policies).
    #[command(subcommand)]
    Train(train_cmd::TrainCommand),
    /// Drive the simulated robot from the terminal (or a key file) and record the episode.
    Teleop(teleop_cmd::TeleopArgs),
}

/// The arguments of a command the onboard stack parses itself (`sang run` as `sang-robot`, `sang
/// node` as `sang-node`: one command line, one parser, in `sang_stack::args`).
#[derive(Debug, clap::Args)]
#[command(disable_help_flag = true)]
struct OnboardArgs {
    #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
    args: Vec<String>,
}

#[derive(Debug, Subcommand)]
enum RenderCommand {
    /// A top-down PNG and/or GIF animation of one episode (evaluation or episode file): robot
    /// path, people, group hulls, goal; --side-by-side for two episodes in one animation.
    Episode(eval_nav::RenderEpisodeArgs),
}

// Parsed once at start-up; the variants' size difference costs nothing worth a Box.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Subcommand)]
enum EvalCommand {
    /// Group detection: F1 at T = 2/3 and 1, GTM, count errors, per-size breakdown.
    Groups(eval_groups::EvalGroupsArgs),
    /// Navigation: success, collisions, smoothness, distances, o-space breaches (thesis Table 6.2).
    Nav(eval_nav::EvalNavArgs),
    /// People from the simulated depth camera: detection, orientation, latency, groups.
    Perception(eval_perception::EvalPerceptionArgs),
    /// Group F1@2/3 against added orientation and position noise (GROWL / iGROWL and AHC), as PNGs.
    Robustness(eval_robustness::EvalRobustnessArgs),
}

fn main() -> anyhow::Result<std::process::ExitCode> {
    let cli = Cli::parse();
    match &cli.command {
        Command::Run(a) => return Ok(sang_stack::run_main(a.args.clone())),
        Command::Node(a) => return Ok(sang_stack::node_main(a.args.clone())),
        Command::Replay(a) => replay_cmd::run(a),
        Command::Bench(b) => bench_cmd::run(b),
        Command::Groups(a) => groups_cmd::run(a),
        Command::Eval(EvalCommand::Groups(a)) => eval_groups::run(a),
        Command::Eval(EvalCommand::Nav(a)) => eval_nav::run(a),
        Command::Eval(EvalCommand::Perception(a)) => eval_perception::run(a),
        Command::Eval(EvalCommand::Robustness(a)) => eval_robustness::run(a),
        Command::Data(d) => data_cmd::run(d),
        Command::Train(t) => train_cmd::run(t),
        Command::Render(RenderCommand::Episode(a)) => eval_nav::run_render(a),
        Command::Teleop(a) => teleop_cmd::run(a),
    }?;
    Ok(std::process::ExitCode::SUCCESS)
}
