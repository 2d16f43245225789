//! Subcommands with enough logic to deserve their own file.

pub mod depth;
pub mod track;
