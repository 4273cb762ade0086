//! The recorder: MCAP files with Foxglove protobuf schemas (`foxglove.JointStates`,
//! `foxglove.PoseInFrame`, `foxglove.Log`), written through the `foxglove` crate.
//!
//! * [`writer`] — the file: topics, metadata, periodic flush, finish.
//! * [`record`] — what each payload becomes (decimation, stage-change events), free of IPC.
//! * [`flow`] — the lockstep ack (`RecorderAck::taken_through_seq`).
//! * [`service`] — the `rt-recorder` process loop over iceoryx2.
//! * [`scene3d`] — `/tf` and `/scene/meshes` (the robot in Foxglove's 3D panel).
//! * [`reader`] — reading files back (also unfinished ones), used by `rt-mcap` and the tests.

#![warn(missing_docs)]

pub mod flow;
pub mod reader;
pub mod record;
pub mod scene3d;
pub mod service;
pub mod writer;
