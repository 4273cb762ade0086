//! rt-hit: the skill layer. Skill policies (HIT: two camera images + joint angles → chunks of 50
//! joint targets at 25 Hz) run under a contract read from each ONNX model's metadata
//! ([`contract`]); an inference thread computes chunks while the 25 Hz loop keeps playing the chunk
//! in hand ([`executor`]); q_ref goes to the tracker as a `MotionGoal` on `/hit/q_ref`.
#![warn(missing_docs)]

pub mod contract;
pub mod executor;
pub mod frames;
pub mod scripted;
pub mod service;
pub mod skill;
