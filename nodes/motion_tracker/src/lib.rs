//! The motion tracker (report §3.1): a resident runner that turns a reference clip into joint
//! targets at 50 Hz.

pub mod flow;
pub mod metrics;
pub mod observation;
#[cfg(feature = "node")]
pub mod params;
pub mod tracker;

pub use abot_motions::{authoring, library, procedural, Clip, Frame, Library, LibraryError};
