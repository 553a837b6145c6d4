//! The records the rig writes: its output folders and their files.

pub mod folder;
