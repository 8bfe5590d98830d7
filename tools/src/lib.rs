//! sang-tools: the off-board side of sang — dataset readers, evaluation, tuning and the `sang` command
//! line. Data flow: [`data`] (read datasets) -> [`detect`] (run a detector) -> [`eval`] (score) ->
//! [`cli`] (report); [`tune`] searches a detector's choices on training frames.

pub mod cli;
pub mod data;
pub mod detect;
pub mod eval;
pub mod governed;
pub mod teleop;
pub mod train;
pub mod tune;
