//! rt-hit: the skill layer. Skill policies (HIT: two camera images + joint angles → chunks of 50
//! joint targets at 25 Hz) run under a contract read from each ONNX model's metadata
//! ([`contract`]); scripted experts ([`scripted`]) stand in for learned skills on the sim's
//! privileged state. Both implement [`skill::Skill`]; one step function ([`layer::Layer::step`])
//! plays their chunks through the chunk executor ([`executor`]) in lockstep (inline) and in realtime
//! (an inference thread computes chunks while the 25 Hz loop keeps playing the chunk in hand);
//! q_ref goes to the tracker as a `MotionGoal` on `/hit/q_ref` ([`service`] wires it).
#![warn(missing_docs)]

pub mod contract;
pub mod executor;
pub mod frames;
pub mod inputs;
pub mod layer;
pub mod scripted;
pub mod service;
pub mod skill;
