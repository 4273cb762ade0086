//! What the recorder does with each payload, free of IPC: the service loop feeds received samples in,
//! tests feed made-up ones. Decimation, stage-change events, gap counting and the ack bookkeeping
//! live here.

use crate::flow::AckTracker;
use crate::writer::{level, JointTopic, JointValues, McapFile, WallClock};
use rt_io_config::RecorderConfig;
use shared_types::{state_flags, JointTargets, LogKind, LogLine, MotionGoal, MotorCommand, PdStage, PdStatus, RobotInfo, RobotState};

/// Counts the recorder reports.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct Counts {
    /// States taken.
    pub states: u64,
    /// Commands taken.
    pub commands: u64,
    /// Targets taken.
    pub targets: u64,
    /// Motion goals taken.
    pub motion_goals: u64,
    /// Skill-layer q_ref samples taken.
    pub hit_q_refs: u64,
    /// PD status samples taken.
    pub pd_status: u64,
    /// Log lines taken.
    pub log_lines: u64,
    /// Robot infos taken.
    pub robot_infos: u64,
    /// Holes in the states' sequence numbers (samples lost; must stay 0 in lockstep).
    pub state_gaps: u64,
    /// Holes in the commands' sequence numbers.
    pub command_gaps: u64,
    /// Watchdog stage changes written as events.
    pub stage_events: u64,
    /// Camera frames taken (both cameras).
    pub frames: u64,
    /// Camera frames written (`cameras.record_rate_hz`).
    pub frames_recorded: u64,
    /// Holes in a camera's frame sequence (frames lost; must stay 0 in lockstep).
    pub frame_gaps: u64,
    /// Frames refused by header validation (malformed or oversized).
    pub frames_rejected: u64,
    /// Object states taken (and written: every one).
    pub objects: u64,
    /// Body poses taken (written to `/tf`: every one).
    pub body_poses: u64,
}

/// The recorder's state around one open file.
pub struct Recorder {
    /// The file.
    pub file: McapFile,
    cfg: RecorderConfig,
    clock: WallClock,
    /// Ack bookkeeping.
    pub flow: AckTracker,
    /// Counts.
    pub counts: Counts,
    last_state: Option<(u32, u64)>,
    last_cmd: Option<(u32, u64)>,
    last_stage: Option<u32>,
    have_names: bool,
    /// The END state was taken.
    pub end_seen: bool,
    /// Sim time of the newest state, ns.
    pub sim_ns: u64,
    last_frame: [Option<(u32, u64)>; 2],
    next_frame_ns: [u64; 2],
    frame_period_ns: u64,
}

impl Recorder {
    /// Wraps an open file; logs the decimation used (to `/supervisor/log` and stderr).
    pub fn new(file: McapFile, cfg: RecorderConfig) -> Self {
        let mut r = Self {
            file,
            cfg: RecorderConfig { torques_every: cfg.torques_every.max(1), base_pose_every: cfg.base_pose_every.max(1), ..cfg },
            clock: WallClock::now(),
            flow: AckTracker::default(),
            counts: Counts::default(),
            last_state: None,
            last_cmd: None,
            last_stage: None,
            have_names: false,
            end_seen: false,
            sim_ns: 0,
            last_frame: [None; 2],
            next_frame_ns: [0; 2],
            frame_period_ns: 0,
        };
        let js = if r.cfg.joint_states_every == 0 {
            "at every policy tick".to_string()
        } else {
            format!("every {} states", r.cfg.joint_states_every)
        };
        let line = format!(
            "recorder: /pd/torques every {} PD command(s) (decimation {}), /sim/base_pose every {} state(s), /robot/joint_states {}, flush every {} ms",
            r.cfg.torques_every, r.cfg.torques_every, r.cfg.base_pose_every, js, r.cfg.flush_ms
        );
        r.own_log(level::INFO, &line);
        r
    }

    /// The config in use.
    pub fn config(&self) -> &RecorderConfig {
        &self.cfg
    }

    /// A line of the recorder's own: `/supervisor/log` (name "recorder") and stderr.
    pub fn own_log(&mut self, lvl: u32, text: &str) {
        eprintln!("{text}");
        let now = crate::writer::realtime_ns();
        self.file.log_line(false, self.sim_ns, now, lvl, "recorder", text);
    }

    /// Joint names are known.
    pub fn has_names(&self) -> bool {
        self.have_names
    }

    /// Takes the joint names from the sim's description.
    pub fn on_robot_info(&mut self, info: &RobotInfo) {
        self.counts.robot_infos += 1;
        let n = (info.n_joints as usize).min(shared_types::MAX_JOINTS);
        self.file.set_joint_names((0..n).map(|i| info.joint_name(i).to_string()).collect());
        self.have_names = true;
    }

    /// No description came: names `joint_<i>` from now on.
    pub fn fallback_names(&mut self) {
        self.have_names = true;
        self.own_log(level::WARNING, "recorder: no robot info received; joint names are joint_<i>");
    }

    fn gap(last: &mut Option<(u32, u64)>, epoch: u32, seq: u64) -> bool {
        let gap = matches!(*last, Some((e, s)) if e == epoch && seq > s + 1);
        *last = Some((epoch, seq));
        gap
    }

    /// A robot state.
    pub fn on_state(&mut self, s: &RobotState) {
        let h = &s.header;
        self.counts.states += 1;
        if Self::gap(&mut self.last_state, h.epoch, h.seq) {
            self.counts.state_gaps += 1;
        }
        self.flow.on_state(h.seq, s.flags & state_flags::PD_TICK != 0);
        self.sim_ns = h.sim_time_ns;
        let log_ns = self.clock.to_realtime(h.wall_time_ns);
        if h.seq % self.cfg.base_pose_every as u64 == 0 {
            self.file.base_pose(h.sim_time_ns, log_ns, s.base_pos_in_world_m, s.base_quat_wxyz_in_world);
        }
        let js = match self.cfg.joint_states_every {
            0 => s.flags & state_flags::POLICY_TICK != 0,
            n => h.seq % n as u64 == 0,
        };
        if js {
            let n = (s.n_joints as usize).min(shared_types::MAX_JOINTS);
            self.file.joints(
                JointTopic::Measured,
                h.sim_time_ns,
                log_ns,
                n,
                JointValues {
                    position: Some(&s.q_rad[..n]),
                    velocity: Some(&s.dq_rad_s[..n]),
                    effort: Some(&s.tau_est_nm[..n]),
                    position_mask: None,
                },
            );
            self.file.imu(h.sim_time_ns, log_ns, s.imu_quat_wxyz, s.imu_gyro_rad_s);
        }
        if s.flags & state_flags::END != 0 {
            self.end_seen = true;
        }
    }

    /// A motor command.
    pub fn on_command(&mut self, c: &MotorCommand) {
        let h = &c.header;
        let k = self.counts.commands;
        self.counts.commands += 1;
        if Self::gap(&mut self.last_cmd, h.epoch, h.seq) {
            self.counts.command_gaps += 1;
        }
        self.flow.on_command(h.source_seq);
        if k % self.cfg.torques_every as u64 == 0 {
            let n = (c.n_joints as usize).min(shared_types::MAX_JOINTS);
            let log_ns = self.clock.to_realtime(h.wall_time_ns);
            self.file.joints(
                JointTopic::Torques,
                h.sim_time_ns,
                log_ns,
                n,
                JointValues { effort: Some(&c.tau_nm[..n]), ..Default::default() },
            );
        }
    }

    /// Joint targets (those of a standby policy — another one drives — are not written: `/tracker/targets`
    /// is what the driving policy asked for).
    pub fn on_targets(&mut self, t: &JointTargets) {
        if t.flags & JointTargets::STANDBY != 0 {
            return;
        }
        self.counts.targets += 1;
        let n = (t.n_joints as usize).min(shared_types::MAX_JOINTS);
        let log_ns = self.clock.to_realtime(t.header.wall_time_ns);
        self.file.joints(
            JointTopic::Targets,
            t.header.sim_time_ns,
            log_ns,
            n,
            JointValues { position: Some(&t.q_rad[..n]), velocity: Some(&t.dq_rad_s[..n]), ..Default::default() },
        );
    }

    /// Every body's pose (`/tf`).
    pub fn on_body_poses(&mut self, p: &shared_types::BodyPoses) {
        self.counts.body_poses += 1;
        let log_ns = self.clock.to_realtime(p.header.wall_time_ns);
        self.file.body_poses(p, log_ns);
    }

    /// The scene's object states (`/sim/objects`).
    pub fn on_objects(&mut self, o: &shared_types::ObjectStates) {
        self.counts.objects += 1;
        let log_ns = self.clock.to_realtime(o.header.wall_time_ns);
        self.file.objects(o, log_ns);
    }

    /// A motion goal (written only when it carries joint references).
    pub fn on_motion_goal(&mut self, g: &MotionGoal) {
        self.counts.motion_goals += 1;
        self.goal(JointTopic::MotionGoal, g);
    }

    /// The skill layer's q_ref (`/hit/q_ref`): the expert's or the learned skill's actions, and its
    /// root motion goal (`/hit/root_command`).
    pub fn on_hit_q_ref(&mut self, g: &MotionGoal) {
        self.counts.hit_q_refs += 1;
        self.goal(JointTopic::HitQRef, g);
        let log_ns = self.clock.to_realtime(g.header.wall_time_ns);
        self.file.root_command(g.header.sim_time_ns, log_ns, [g.vx_m_s, g.vy_m_s, g.yaw_rate_rad_s]);
    }

    fn goal(&mut self, topic: JointTopic, g: &MotionGoal) {
        let n = (g.n_joints as usize).min(shared_types::MAX_JOINTS);
        if n == 0 {
            return;
        }
        let log_ns = self.clock.to_realtime(g.header.wall_time_ns);
        self.file.joints(
            topic,
            g.header.sim_time_ns,
            log_ns,
            n,
            JointValues {
                position: Some(&g.q_ref_rad[..n]),
                velocity: Some(&g.dq_ref_rad_s[..n]),
                effort: None,
                position_mask: Some(&g.q_ref_mask[..n]),
            },
        );
    }

    /// PD status: a stage change becomes a `watchdog_stage` event.
    pub fn on_pd_status(&mut self, p: &PdStatus) {
        self.counts.pd_status += 1;
        if self.last_stage == Some(p.stage) {
            return;
        }
        let prev = self.last_stage.map(PdStage::name_of);
        self.last_stage = Some(p.stage);
        let ev = serde_json::json!({
            "event": "watchdog_stage",
            "stage": PdStage::name_of(p.stage),
            "prev": prev,
            "sim_time_s": p.header.sim_time_ns as f64 / 1e9,
            "pd_epoch": p.header.epoch,
            "target_age_ms": p.target_age_ns as f64 / 1e6,
            "source": "recorder",
        });
        let log_ns = self.clock.to_realtime(p.header.wall_time_ns);
        let lvl = if matches!(p.stage(), Ok(PdStage::Damp | PdStage::Hold)) { level::WARNING } else { level::INFO };
        self.file.log_line(true, p.header.sim_time_ns, log_ns, lvl, "pd", &ev.to_string());
        self.counts.stage_events += 1;
    }

    /// Records camera frames at `record_rate_hz` of sim time (0 = every frame) on `/camera/left`
    /// and `/camera/right`.
    pub fn enable_cameras(&mut self, record_rate_hz: f64) {
        self.file.enable_cameras();
        self.frame_period_ns = if record_rate_hz > 0.0 { (1e9 / record_rate_hz).round() as u64 } else { 0 };
        let every = if record_rate_hz > 0.0 { format!("{record_rate_hz} Hz of sim time") } else { "every frame".into() };
        self.own_log(level::INFO, &format!("recorder: /camera/left, /camera/right as foxglove.RawImage at {every}"));
    }

    /// A validated camera frame (bytes borrowed from shared memory). Which frames are written
    /// depends on sim time only, so two lockstep runs record the same frames.
    pub fn on_frame(&mut self, h: &shared_types::frame::FrameHeader, data: &[u8]) {
        let cam = h.camera_id as usize;
        if cam >= 2 {
            return;
        }
        self.counts.frames += 1;
        if Self::gap(&mut self.last_frame[cam], h.header.epoch, h.header.seq) {
            self.counts.frame_gaps += 1;
        }
        let t = h.header.sim_time_ns;
        let p = self.frame_period_ns;
        if p > 0 {
            if t + p <= self.next_frame_ns[cam] {
                // The sim was reset (time went back).
                self.next_frame_ns[cam] = 0;
            }
            if t + 500 < self.next_frame_ns[cam] {
                return;
            }
            self.next_frame_ns[cam] = ((t + 500) / p + 1) * p;
        }
        let enc = shared_types::frame::encoding::name(h.encoding).unwrap_or("unknown");
        let log_ns = self.clock.to_realtime(h.header.wall_time_ns);
        self.file.camera_frame(h.camera_id, t, log_ns, h.width_px, h.height_px, enc, h.stride_bytes, data);
        self.counts.frames_recorded += 1;
    }

    /// A supervisor log line or event.
    pub fn on_log_line(&mut self, l: &LogLine) {
        self.counts.log_lines += 1;
        let log_ns = self.clock.to_realtime(l.header.wall_time_ns);
        let lvl = if l.level == 0 { level::INFO } else { l.level };
        self.file.log_line(l.kind() == Ok(LogKind::Event), l.header.sim_time_ns, log_ns, lvl, "supervisor", l.text());
    }
}
