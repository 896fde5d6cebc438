//! `hoi robot`: one process per robot, sharing perception over Zenoh.
//!
//! Each robot reads canonical rows; its own (`robot` = its id) are what it sees,
//! and every (sample, frame) of the input is a tick of its clock, so a replay of
//! one shared file keeps the robots in step (a robot fed only its own rows ticks
//! at its own frames). At each tick it builds the star graph of its view,
//! computes the GCN embedding and publishes it (or "nothing seen") on
//! `hoi/<scene>/embedding/<robot>`. It
//! subscribes to `hoi/<scene>/**`, and for each of its frames fuses the other
//! robots' embeddings of the window's frames, runs the GRU, publishes its
//! prediction on `hoi/<scene>/prediction/<robot>`, and prints one JSON line
//! with its prediction and the consensus (`consensus.rs`).
//!
//! Waiting. Streams are in frame order, so a robot that has sent frame f of a
//! sample (or `Done`) has said all it will about earlier frames. Before
//! predicting frame f a robot waits until every other robot has reached f, for
//! at most `--timeout-ms`; a robot silent that long is missing (masked as in
//! training) and is not waited for until it is heard again. Each robot sends
//! before it waits, so waits end without timeouts when every robot is up. With
//! no message lost, a robot's answers are those of `hoi infer` on the same
//! input.
//!
//! The wire format and the consensus rule have no Zenoh in them and are always
//! built (the fuzzers decode the wire format); the runtime needs the `robot`
//! feature, on by default.

#[cfg(feature = "robot")]
pub mod certs;
pub mod consensus;
#[cfg(feature = "robot")]
mod inbox;
#[cfg(feature = "robot")]
mod runtime;
pub mod wire;

#[cfg(feature = "robot")]
#[doc(hidden)]
pub use runtime::expect;
#[cfg(feature = "robot")]
pub use runtime::{Mode, RobotOptions, run};
