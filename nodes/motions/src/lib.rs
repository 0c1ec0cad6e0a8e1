//! The motion library (`motions/`) and what checks a motion against the robot: the library's clips,
//! references generated at run time (`ik_reference`, an outside text-to-motion model) by the same
//! rules, and the project's own clip authoring. No DDS, no inference: the arbiter checks what it is
//! asked to play with it, the motion tracker plays it.

pub mod authoring;
pub mod library;
pub mod procedural;

pub use library::{Clip, Frame, Library, LibraryError};
