//! The subcommands that are more than a few lines, one file each.

pub mod bench;
pub mod eval;
