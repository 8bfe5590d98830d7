//! `sang data`: dataset conversion.

use std::path::PathBuf;

use clap::Subcommand;

#[derive(Debug, Subcommand)]
pub enum DataCommand {
    /// Write any supported dataset (name, folder, file, synthetic[:SEED[:N]]) as frames JSON lines.
    Convert {
        /// Dataset argument to read.
        input: String,
        /// Frames JSON-lines file to write.
        output: PathBuf,
    },
}

pub fn run(cmd: &DataCommand) -> anyhow::Result<()> {
    match cmd {
        DataCommand::Convert { input, output } => {
            let n = crate::data::convert(input, output)?;
            eprintln!("wrote {n} frames to {}", output.display());
            Ok(())
        }
    }
}
