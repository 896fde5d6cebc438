//! Generated datasets (`hoi synth`): homecare scenes after the homecare
//! seed's Table 1, with a body (`--skeleton`) or as wide-format recordings,
//! and the factory floor after the industrial seed.
//!
//! | file | what it holds |
//! |---|---|
//! | `scenarios.rs` | Table 1 as data: activities, scenarios, where objects go |
//! | `homecare.rs` | drawing scenes from it: [`homecare`], [`homecare_of`], [`add_clutter`] |
//! | `wide.rs` | recordings in the seed's wide format: [`wide_recordings`], [`wide_id_map`] |
//! | [`skeleton`] | the scenes with COCO-17 keypoints, pairs only the body tells apart |
//! | [`factory`] | a worker walking to a station while robots watch |

pub mod factory;
mod homecare;
mod scenarios;
pub mod skeleton;
mod wide;

pub use homecare::{add_clutter, homecare, homecare_of};
pub use scenarios::TABLE_ONE;
pub use wide::{Recording, wide_id_map, wide_recordings};
