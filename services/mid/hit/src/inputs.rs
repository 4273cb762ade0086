//! The skill inputs from shared memory: the newest frame of each contract camera (converted straight
//! from the iceoryx2 sample into the skill's image tensor), the newest joint state and, for the
//! scripted skills, the sim's privileged object poses. [`LockstepInputs`] waits for the inputs due at
//! a lockstep step ([`crate::layer::StepInputs`]).

use crate::frames::frame_into_chw;
use crate::layer::StepInputs;
use crate::skill::CameraImage;
use anyhow::{bail, Context};
use rt_common::frames::FrameSub;
use rt_common::ipc::{self, Sub};
use rt_common::time::Backoff;
use rt_common::topics;
use shared_types::{ObjectStates, RobotState};
use std::time::{Duration, Instant};

/// How long to wait for the first frames and state.
pub const INPUT_WAIT: Duration = Duration::from_secs(30);

/// The newest frame of each contract camera and the newest joint state.
pub struct Inputs {
    cams: Vec<FrameSub>,
    /// Camera id of each contract slot.
    slot_camera: Vec<usize>,
    state: Sub<RobotState>,
    last_state: Option<RobotState>,
    /// Sim time of the newest frame used per slot, ns.
    pub frame_sim_ns: Vec<u64>,
    /// Frames converted.
    pub frames_used: u64,
}

impl Inputs {
    /// Subscribes to the cameras (ids `slot_camera`) and the state.
    pub fn new(node: &ipc::RtNode, run: &str, slot_camera: Vec<usize>, limit_bytes: usize) -> anyhow::Result<Self> {
        let mut cams = Vec::new();
        for &id in &slot_camera {
            cams.push(topics::CAMERA.subscriber(node, run, id as u32, 2, limit_bytes)?);
        }
        let state = topics::ROBOT_STATE.subscriber(node, run, 8)?;
        let n = slot_camera.len();
        Ok(Self { cams, slot_camera, state, last_state: None, frame_sim_ns: vec![0; n], frames_used: 0 })
    }

    /// Newest state (drains the queue).
    pub fn poll_state(&mut self) -> anyhow::Result<Option<&RobotState>> {
        while let Some(s) = self.state.recv()? {
            self.last_state = Some(s);
        }
        Ok(self.last_state.as_ref())
    }

    /// The newest state received.
    pub fn last_state(&self) -> Option<&RobotState> {
        self.last_state.as_ref()
    }

    /// Converts the newest frame of every camera straight from shared memory into `image` (the one
    /// copy; frames are drained and dropped without one) and polls the state. Returns the sim time of
    /// the newest state.
    pub fn fill(&mut self, mut image: Option<CameraImage<'_>>) -> anyhow::Result<Option<u64>> {
        for slot in 0..self.cams.len() {
            let mut newest = None;
            while let Some(f) = self.cams[slot].recv()? {
                newest = Some(f);
            }
            if let (Some(f), Some(img)) = (newest, image.as_mut()) {
                let (w, h) = (img.width_px, img.height_px);
                frame_into_chw(f.header(), f.data(), w, h, img.slot_mut(slot))
                    .with_context(|| format!("camera {}", self.slot_camera[slot]))?;
                self.frame_sim_ns[slot] = f.header().header.sim_time_ns;
                self.frames_used += 1;
            }
        }
        self.poll_state()?;
        Ok(self.last_state.as_ref().map(|s| s.header.sim_time_ns))
    }

    /// Frames received so far per slot (accepted), and rejected in all.
    pub fn frame_counts(&self) -> (Vec<u64>, u64) {
        (self.cams.iter().map(|c| c.stats().accepted).collect(), self.cams.iter().map(|c| c.stats().rejected.iter().sum::<u64>()).sum())
    }

    /// Whether every camera has delivered a frame.
    pub fn have_frames_since(&self) -> bool {
        self.frame_sim_ns.iter().all(|&t| t > 0)
    }

    /// The report's `inputs` entry (with the scripted skills' reports).
    pub fn report(&self, scripted: serde_json::Map<String, serde_json::Value>) -> serde_json::Value {
        let (acc, rej) = self.frame_counts();
        serde_json::json!({"accepted_per_camera": acc, "rejected": rej, "converted": self.frames_used, "scripted": scripted})
    }
}

/// Lockstep: waits for the inputs due at a step (the frame rendered for it, the objects published
/// right after its state), polling with `Backoff`, giving up after [`INPUT_WAIT`] with what is missing.
pub struct LockstepInputs {
    /// Frames and state.
    pub frames: Inputs,
    objects: Option<Sub<ObjectStates>>,
    last_objects: Option<ObjectStates>,
    backoff: Backoff,
}

impl LockstepInputs {
    /// `frames`, and `<run>/sim/objects` when a skill needs objects.
    pub fn new(node: &ipc::RtNode, run: &str, frames: Inputs, want_objects: bool) -> anyhow::Result<Self> {
        let objects = if want_objects { Some(topics::SIM_OBJECTS.subscriber(node, run, 16)?) } else { None };
        Ok(Self { frames, objects, last_objects: None, backoff: Backoff::new() })
    }
}

impl StepInputs for LockstepInputs {
    fn objects_for(&mut self, seq: u64) -> anyhow::Result<Option<ObjectStates>> {
        let Some(sub) = self.objects.as_ref() else {
            bail!("a skill needs the sim's objects but the pipeline's skills subscribed to none (no scripted skill loaded)");
        };
        let t0 = Instant::now();
        loop {
            if let Some(o) = sub.latest()? {
                self.last_objects = Some(o);
            }
            if self.last_objects.is_some_and(|o| o.header.source_seq >= seq) {
                self.backoff.reset();
                return Ok(self.last_objects);
            }
            if rt_common::signals::stop_requested() {
                return Ok(None);
            }
            if t0.elapsed() > INPUT_WAIT {
                bail!("lockstep: no ObjectStates for state {seq} on <run>/sim/objects after {} s: scripted skills need the sim's [scene] (tracked_bodies with bag, obstacle, table_b)", INPUT_WAIT.as_secs());
            }
            self.backoff.snooze();
        }
    }

    fn frames_due(&mut self, image: CameraImage<'_>, due_ns: u64) -> anyhow::Result<bool> {
        let t0 = Instant::now();
        loop {
            // Converts each newly arrived frame once, straight into the tensor.
            let img = CameraImage { width_px: image.width_px, height_px: image.height_px, data: &mut *image.data };
            self.frames.fill(Some(img))?;
            if self.frames.frame_sim_ns.iter().all(|&t| t >= due_ns && t > 0) {
                self.backoff.reset();
                return Ok(true);
            }
            if t0.elapsed() > INPUT_WAIT {
                bail!(
                    "lockstep: no frame for sim time {:.3} s from cameras {:?} after {} s (newest: {:?} ns): is the sim rendering [cameras]?",
                    due_ns as f64 * 1e-9,
                    self.frames.slot_camera,
                    INPUT_WAIT.as_secs(),
                    self.frames.frame_sim_ns
                );
            }
            if rt_common::signals::stop_requested() {
                return Ok(false);
            }
            self.backoff.snooze();
        }
    }
}
