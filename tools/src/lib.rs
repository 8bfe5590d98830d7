//! sang-tools: the off-board side of sang — dataset readers, evaluation and the `sang` command line.

pub mod data;
