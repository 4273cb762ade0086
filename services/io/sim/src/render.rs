//! Everything the sim renders offscreen: the head cameras (`[cameras]`, `crate::camera`) and the
//! chase-camera video (`[video]` with `video.out`, `crate::video`), behind one handle the physics loops
//! call (`lockstep_state`, `drain`, `offer`) so neither loop knows which are on.

use crate::camera::{CameraReport, Cameras};
use crate::video::{Video, VideoReport};
use crate::SimCore;
use rt_common::ServiceArgs;
use rt_pipeline::Pipeline;

/// The renderers of a running sim (at least one is on).
pub struct Renderers {
    cams: Option<Cameras>,
    video: Option<Video>,
    /// Largest number of states the recorder may lag in lockstep so camera frames are never overwritten.
    pub max_recorder_lag_states: u64,
}

impl Renderers {
    /// Starts the head cameras and the video that the pipeline asks for (None: neither); each render
    /// thread is spawned before the physics thread turns SCHED_FIFO and fails the start with its reason.
    pub fn start(p: &Pipeline, core: &SimCore, args: &ServiceArgs) -> anyhow::Result<Option<Self>> {
        let cams = Cameras::start(p, core, &args.run_id, args.epoch)?;
        let video = Video::start(p, core, &args.run_dir, args.epoch)?;
        if cams.is_none() && video.is_none() {
            return Ok(None);
        }
        let max_recorder_lag_states = cams.as_ref().map_or(u64::MAX, |c| c.max_recorder_lag_states);
        Ok(Some(Self { cams, video, max_recorder_lag_states }))
    }

    /// Realtime: the newest state for the render threads (every physics step; wait-free).
    #[inline]
    pub fn offer(&self, core: &SimCore, state_seq: u64) {
        if let Some(c) = &self.cams {
            c.offer(core, state_seq);
        }
        if let Some(v) = &self.video {
            v.offer(core, state_seq);
        }
    }

    /// Lockstep: with every state (frames of exactly the states at k / rate of sim time).
    pub fn lockstep_state(&mut self, core: &SimCore, state_seq: u64) {
        if let Some(c) = self.cams.as_mut() {
            c.lockstep_state(core, state_seq);
        }
        if let Some(v) = self.video.as_mut() {
            v.lockstep_state(core, state_seq);
        }
    }

    /// Lockstep: waits until every requested frame is out (before the END state).
    pub fn drain(&mut self) {
        if let Some(c) = self.cams.as_mut() {
            c.drain();
        }
        if let Some(v) = self.video.as_mut() {
            v.drain();
        }
    }

    /// Stops the render threads: (head cameras' report, video's report).
    pub fn finish(self) -> (Option<CameraReport>, Option<VideoReport>) {
        (self.cams.map(Cameras::finish), self.video.map(Video::finish))
    }
}
