//! The MCAP writer: Foxglove protobuf schemas through the `foxglove` crate's [`McapWriter`](foxglove::McapWriter), one
//! private [`Context`] per file (so two writers in one process never see each other's channels).
//!
//! Every message gets `log_time` = wall time (`CLOCK_REALTIME`, ns) and its own `timestamp` = sim
//! time. Joint messages reuse one prebuilt [`JointStates`] per topic (names filled once), so the hot
//! path only overwrites numbers and encodes.

use foxglove::messages::{
    Color, CubePrimitive, FrameTransforms, JointState, JointStates, KeyValuePair, Log, Odometry, Pose, PoseInFrame, Quaternion, RawImage,
    SceneEntity, SceneUpdate, SpherePrimitive, Timestamp, Vector3,
};
use foxglove::{Channel, Context, McapCompression, McapWriteOptions, McapWriterHandle};
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

/// Topic names (see `/work/shared/reference/interfaces.md`).
pub mod topics {
    /// Pelvis pose in world.
    pub const BASE_POSE: &str = "/sim/base_pose";
    /// Measured joints.
    pub const JOINT_STATES: &str = "/robot/joint_states";
    /// Tracker's targets.
    pub const TARGETS: &str = "/tracker/targets";
    /// Tracker's motion goal.
    pub const MOTION_GOAL: &str = "/tracker/motion_goal";
    /// Applied torques.
    pub const TORQUES: &str = "/pd/torques";
    /// Human log lines.
    pub const LOG: &str = "/supervisor/log";
    /// Event JSON lines.
    pub const EVENTS: &str = "/supervisor/events";
    /// Camera frames by camera id (0 = left, 1 = right), foxglove.RawImage.
    pub const CAMERAS: [&str; 2] = ["/camera/left", "/camera/right"];
    /// Task scene object states (pipelines with `[scene]`): foxglove.SceneUpdate.
    pub const OBJECTS: &str = "/sim/objects";
    /// The skill layer's q_ref (pipelines with `[hit]`), 25 Hz.
    pub const HIT_Q_REF: &str = "/hit/q_ref";
    /// The pelvis IMU (foxglove.Odometry: orientation and angular velocity in the IMU frame; no
    /// position or linear velocity — the IMU measures neither), with every `/robot/joint_states`.
    pub const IMU: &str = "/robot/imu";
    /// The skill layer's root motion goal (foxglove.Odometry in `pelvis`: linear velocity (vx, vy, 0)
    /// m/s, angular velocity (0, 0, yaw rate) rad/s), 25 Hz with `/hit/q_ref`.
    pub const HIT_ROOT_COMMAND: &str = "/hit/root_command";
    /// Every body's pose (MuJoCo pipelines): foxglove.FrameTransforms, `world` → body name, policy rate.
    pub const TF: &str = "/tf";
    /// The bodies' visual geoms with the decimated meshes embedded (MuJoCo pipelines): foxglove.SceneUpdate,
    /// one entity per body in the body's frame, written once at the start.
    pub const SCENE_MESHES: &str = "/scene/meshes";
    /// Every topic the recorder writes, in a fixed order (plus [`CAMERAS`] when the pipeline has cameras).
    pub const ALL: [&str; 10] = [BASE_POSE, JOINT_STATES, TARGETS, MOTION_GOAL, TORQUES, LOG, EVENTS, HIT_Q_REF, IMU, HIT_ROOT_COMMAND];
}

/// Foxglove log levels.
pub mod level {
    /// Debug.
    pub const DEBUG: u32 = 1;
    /// Info.
    pub const INFO: u32 = 2;
    /// Warning.
    pub const WARNING: u32 = 3;
    /// Error.
    pub const ERROR: u32 = 4;
}

/// `CLOCK_REALTIME` now, ns (the conventional MCAP `log_time`).
pub fn realtime_ns() -> u64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: ts is a valid timespec to write into.
    unsafe { libc::clock_gettime(libc::CLOCK_REALTIME, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Converts `CLOCK_MONOTONIC` stamps (the payload headers' `wall_time_ns`) to `CLOCK_REALTIME`.
#[derive(Debug, Clone, Copy)]
pub struct WallClock {
    offset_ns: i128,
}

impl WallClock {
    /// Measures the offset now.
    pub fn now() -> Self {
        let m = rt_common::time::monotonic_ns() as i128;
        let r = realtime_ns() as i128;
        Self { offset_ns: r - m }
    }
    /// Realtime ns of a monotonic stamp; 0 (not stamped) → realtime now.
    pub fn to_realtime(&self, monotonic_ns: u64) -> u64 {
        if monotonic_ns == 0 {
            return realtime_ns();
        }
        (monotonic_ns as i128 + self.offset_ns).max(0) as u64
    }
}

/// A foxglove timestamp from sim-time ns.
pub fn ts(sim_ns: u64) -> Timestamp {
    let sec = (sim_ns / 1_000_000_000).min(u32::MAX as u64) as u32;
    Timestamp::new(sec, (sim_ns % 1_000_000_000) as u32)
}

/// `PoseInFrame` in `world` from a position and a (w, x, y, z) quaternion (foxglove stores x, y, z, w).
pub fn pose_in_frame(sim_ns: u64, pos_m: [f64; 3], quat_wxyz: [f64; 4]) -> PoseInFrame {
    PoseInFrame {
        timestamp: Some(ts(sim_ns)),
        frame_id: "world".into(),
        pose: Some(Pose {
            position: Some(Vector3 { x: pos_m[0], y: pos_m[1], z: pos_m[2] }),
            orientation: Some(Quaternion { x: quat_wxyz[1], y: quat_wxyz[2], z: quat_wxyz[3], w: quat_wxyz[0] }),
        }),
    }
}

/// Which fields of a [`JointStates`] a topic fills.
#[derive(Debug, Clone, Copy, Default)]
pub struct JointValues<'a> {
    /// Positions.
    pub position: Option<&'a [f64]>,
    /// Velocities.
    pub velocity: Option<&'a [f64]>,
    /// Efforts.
    pub effort: Option<&'a [f64]>,
    /// Per joint: include the position only where the mask is non-zero (absent elsewhere).
    pub position_mask: Option<&'a [u8]>,
}

/// A reusable `JointStates` message with the names filled in.
struct JointTemplate {
    msg: JointStates,
}

impl JointTemplate {
    fn new() -> Self {
        Self { msg: JointStates { timestamp: None, joints: Vec::new() } }
    }

    /// Resizes to `n` joints, naming them from `names` (fallback `joint_<i>`).
    fn prepare(&mut self, names: &[String], n: usize) {
        if self.msg.joints.len() != n || self.msg.joints.iter().zip(names).any(|(j, name)| &j.name != name) {
            self.msg.joints = (0..n)
                .map(|i| JointState { name: names.get(i).cloned().unwrap_or_else(|| format!("joint_{i}")), ..Default::default() })
                .collect();
        }
    }

    fn fill(&mut self, sim_ns: u64, v: &JointValues<'_>) -> &JointStates {
        self.msg.timestamp = Some(ts(sim_ns));
        for (i, j) in self.msg.joints.iter_mut().enumerate() {
            let masked_out = v.position_mask.is_some_and(|m| m.get(i).copied().unwrap_or(0) == 0);
            j.position = if masked_out { None } else { v.position.and_then(|p| p.get(i).copied()) };
            j.velocity = v.velocity.and_then(|p| p.get(i).copied());
            j.effort = v.effort.and_then(|p| p.get(i).copied());
            j.acceleration = None;
        }
        &self.msg
    }
}

/// What a finished (or abandoned) file holds.
#[derive(Debug, Clone, serde::Serialize)]
pub struct WriterStats {
    /// File.
    pub path: PathBuf,
    /// Messages per topic.
    pub topics: BTreeMap<String, u64>,
    /// Messages in all.
    pub messages: u64,
    /// Flushes done.
    pub flushes: u64,
    /// Longest flush, ms.
    pub flush_ms_max: f64,
    /// Mean flush, ms.
    pub flush_ms_mean: f64,
    /// File size, bytes (after finish, or at the last flush).
    pub bytes: u64,
}

/// Metadata written at the start of every file.
#[derive(Debug, Clone, Default)]
pub struct RunMetadata {
    /// `git rev-parse HEAD` (or `G1RT_GIT`).
    pub git_commit: String,
    /// MuJoCo version.
    pub mujoco_version: String,
    /// ONNX Runtime version.
    pub onnxruntime_version: String,
    /// The resolved pipeline file's path.
    pub pipeline_path: String,
    /// Its text.
    pub pipeline_toml: String,
    /// Extra keys of the `run` record (run id, pipeline name, mode...).
    pub extra: BTreeMap<String, String>,
}

impl RunMetadata {
    /// Metadata from the environment: `G1RT_GIT` or `git rev-parse HEAD`, `G1RT_MUJOCO_VERSION`
    /// (default 3.17.0), `G1RT_ORT_VERSION` (default 1.31.1), and the pipeline file's text.
    pub fn gather(pipeline_path: &Path) -> Self {
        let git_commit = std::env::var("G1RT_GIT").ok().filter(|s| !s.is_empty()).unwrap_or_else(|| {
            let mut cmd = std::process::Command::new("git");
            cmd.args(["rev-parse", "HEAD"]);
            if let Ok(root) = std::env::var("G1RT_ROOT") {
                cmd.current_dir(root);
            }
            cmd.stderr(std::process::Stdio::null());
            match cmd.output() {
                Ok(o) if o.status.success() => String::from_utf8_lossy(&o.stdout).trim().to_string(),
                _ => "unknown".into(),
            }
        });
        let env_or = |k: &str, d: &str| std::env::var(k).ok().filter(|s| !s.is_empty()).unwrap_or_else(|| d.to_string());
        Self {
            git_commit,
            mujoco_version: env_or("G1RT_MUJOCO_VERSION", "3.17.0"),
            onnxruntime_version: env_or("G1RT_ORT_VERSION", "1.31.1"),
            pipeline_path: pipeline_path.display().to_string(),
            pipeline_toml: std::fs::read_to_string(pipeline_path).unwrap_or_default(),
            extra: BTreeMap::new(),
        }
    }
}

/// Names of the metadata records.
pub mod metadata_names {
    /// `git_commit`, `mujoco_version`, `onnxruntime_version`, `recorder_version` and the extras.
    pub const RUN: &str = "run";
    /// `path` and `toml` (the resolved pipeline text).
    pub const PIPELINE: &str = "pipeline";
}

/// The output file is being written by another live recorder (it holds the file's `flock`).
#[derive(Debug, thiserror::Error)]
#[error("{0} is being written by another recorder")]
pub struct FileBusy(pub PathBuf);

/// Opens `path` for writing under an exclusive `flock` (held until the file is closed, released by
/// the kernel when the process dies), then truncates it. A second recorder on the same path (a swap
/// starts the new instance before stopping the old) gets [`FileBusy`] instead of clobbering the file.
fn open_locked(path: &Path) -> anyhow::Result<File> {
    use std::os::fd::AsRawFd;
    let file = std::fs::OpenOptions::new()
        .write(true)
        .create(true)
        .truncate(false)
        .open(path)
        .map_err(|e| anyhow::anyhow!("cannot create {}: {e}", path.display()))?;
    // SAFETY: flock on a valid open descriptor.
    if unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } != 0 {
        return Err(FileBusy(path.to_path_buf()).into());
    }
    file.set_len(0).map_err(|e| anyhow::anyhow!("cannot truncate {}: {e}", path.display()))?;
    Ok(file)
}

/// An open MCAP recording.
pub struct McapFile {
    path: PathBuf,
    _ctx: Arc<Context>,
    handle: Option<McapWriterHandle<BufWriter<File>>>,
    base_pose: Channel<PoseInFrame>,
    /// `/robot/imu`, `/hit/root_command`.
    odometry: [Channel<Odometry>; 2],
    joints: [Channel<JointStates>; 5],
    templates: [JointTemplate; 5],
    log: Channel<Log>,
    events: Channel<Log>,
    cameras: Option<[Channel<RawImage>; 2]>,
    camera_counts: [u64; 2],
    objects: Option<Channel<SceneUpdate>>,
    objects_count: u64,
    /// `/tf` and `/scene/meshes` with the frame names (MuJoCo pipelines).
    bodies: Option<(Channel<FrameTransforms>, Channel<SceneUpdate>, Vec<String>)>,
    bodies_counts: [u64; 2],
    counts: [u64; 10],
    names: Vec<String>,
    flushes: u64,
    flush_ns_total: u64,
    flush_ns_max: u64,
    bytes: u64,
}

/// The four `JointStates` topics.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JointTopic {
    /// `/robot/joint_states`.
    Measured = 0,
    /// `/tracker/targets`.
    Targets = 1,
    /// `/tracker/motion_goal`.
    MotionGoal = 2,
    /// `/pd/torques`.
    Torques = 3,
    /// `/hit/q_ref`.
    HitQRef = 4,
}

impl JointTopic {
    /// Topic name.
    pub fn topic(self) -> &'static str {
        match self {
            JointTopic::Measured => topics::JOINT_STATES,
            JointTopic::Targets => topics::TARGETS,
            JointTopic::MotionGoal => topics::MOTION_GOAL,
            JointTopic::Torques => topics::TORQUES,
            JointTopic::HitQRef => topics::HIT_Q_REF,
        }
    }
    /// Index of the topic in [`topics::ALL`] (the message counters), a constant per topic.
    fn count_index(self) -> usize {
        match self {
            JointTopic::Measured => 1,
            JointTopic::Targets => 2,
            JointTopic::MotionGoal => 3,
            JointTopic::Torques => 4,
            JointTopic::HitQRef => 7,
        }
    }
}

impl McapFile {
    /// Creates (truncates) `path` and writes the metadata records.
    pub fn create(path: &Path, meta: &RunMetadata) -> anyhow::Result<Self> {
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|e| anyhow::anyhow!("cannot create {}: {e}", dir.display()))?;
        }
        let file = open_locked(path)?;
        let ctx = Context::new();
        // zstd at its default level; chunks close at 768 KiB or at every flush.
        let opts = McapWriteOptions::new().compression(Some(McapCompression::Zstd)).profile("");
        let handle = ctx
            .mcap_writer_with_options(opts)
            .create(BufWriter::with_capacity(1 << 16, file))
            .map_err(|e| anyhow::anyhow!("cannot start MCAP {}: {e}", path.display()))?;
        let jb = |t: &str| ctx.channel_builder(t).build::<JointStates>();
        let mut f = Self {
            path: path.to_path_buf(),
            base_pose: ctx.channel_builder(topics::BASE_POSE).build::<PoseInFrame>(),
            odometry: [
                ctx.channel_builder(topics::IMU).build::<Odometry>(),
                ctx.channel_builder(topics::HIT_ROOT_COMMAND).build::<Odometry>(),
            ],
            joints: [jb(topics::JOINT_STATES), jb(topics::TARGETS), jb(topics::MOTION_GOAL), jb(topics::TORQUES), jb(topics::HIT_Q_REF)],
            templates: [JointTemplate::new(), JointTemplate::new(), JointTemplate::new(), JointTemplate::new(), JointTemplate::new()],
            log: ctx.channel_builder(topics::LOG).build::<Log>(),
            events: ctx.channel_builder(topics::EVENTS).build::<Log>(),
            cameras: None,
            camera_counts: [0; 2],
            objects: None,
            objects_count: 0,
            bodies: None,
            bodies_counts: [0; 2],
            _ctx: ctx,
            handle: Some(handle),
            counts: [0; 10],
            names: Vec::new(),
            flushes: 0,
            flush_ns_total: 0,
            flush_ns_max: 0,
            bytes: 0,
        };
        f.write_metadata(meta)?;
        Ok(f)
    }

    fn write_metadata(&mut self, meta: &RunMetadata) -> anyhow::Result<()> {
        let h = self.handle.as_ref().expect("open");
        let mut run = meta.extra.clone();
        run.insert("git_commit".into(), meta.git_commit.clone());
        run.insert("mujoco_version".into(), meta.mujoco_version.clone());
        run.insert("onnxruntime_version".into(), meta.onnxruntime_version.clone());
        run.insert("recorder_version".into(), env!("CARGO_PKG_VERSION").into());
        h.write_metadata(metadata_names::RUN, run).map_err(|e| anyhow::anyhow!("MCAP metadata: {e}"))?;
        let mut p = BTreeMap::new();
        p.insert("path".to_string(), meta.pipeline_path.clone());
        p.insert("toml".to_string(), meta.pipeline_toml.clone());
        h.write_metadata(metadata_names::PIPELINE, p).map_err(|e| anyhow::anyhow!("MCAP metadata: {e}"))?;
        Ok(())
    }

    /// Sets the joint names (robot order) used from now on.
    pub fn set_joint_names(&mut self, names: Vec<String>) {
        self.names = names;
    }

    /// Joint names in use.
    pub fn joint_names(&self) -> &[String] {
        &self.names
    }

    /// `/sim/base_pose`.
    pub fn base_pose(&mut self, sim_ns: u64, log_ns: u64, pos_m: [f64; 3], quat_wxyz: [f64; 4]) {
        self.base_pose.log_with_time(&pose_in_frame(sim_ns, pos_m, quat_wxyz), log_ns);
        self.counts[0] += 1;
    }

    /// `/robot/imu`: the IMU orientation (w, x, y, z) and angular velocity (IMU frame, rad/s).
    pub fn imu(&mut self, sim_ns: u64, log_ns: u64, quat_wxyz: [f64; 4], gyro_rad_s: [f64; 3]) {
        let q = quat_wxyz;
        let msg = Odometry {
            timestamp: Some(ts(sim_ns)),
            frame_id: "world".into(),
            body_frame_id: "imu".into(),
            pose: Some(Pose { position: None, orientation: Some(Quaternion { x: q[1], y: q[2], z: q[3], w: q[0] }) }),
            angular_velocity: Some(Vector3 { x: gyro_rad_s[0], y: gyro_rad_s[1], z: gyro_rad_s[2] }),
            ..Default::default()
        };
        self.odometry[0].log_with_time(&msg, log_ns);
        self.counts[8] += 1;
    }

    /// `/hit/root_command`: (vx m/s, vy m/s, yaw rate rad/s) in the pelvis frame.
    pub fn root_command(&mut self, sim_ns: u64, log_ns: u64, command: [f64; 3]) {
        let msg = Odometry {
            timestamp: Some(ts(sim_ns)),
            frame_id: "pelvis".into(),
            body_frame_id: "pelvis".into(),
            linear_velocity: Some(Vector3 { x: command[0], y: command[1], z: 0.0 }),
            angular_velocity: Some(Vector3 { x: 0.0, y: 0.0, z: command[2] }),
            ..Default::default()
        };
        self.odometry[1].log_with_time(&msg, log_ns);
        self.counts[9] += 1;
    }

    /// One of the `JointStates` topics, `n` joints.
    pub fn joints(&mut self, topic: JointTopic, sim_ns: u64, log_ns: u64, n: usize, v: JointValues<'_>) {
        let i = topic as usize;
        self.templates[i].prepare(&self.names, n);
        let msg = self.templates[i].fill(sim_ns, &v);
        self.joints[i].log_with_time(msg, log_ns);
        self.counts[topic.count_index()] += 1;
    }

    /// `/supervisor/log` (`event == false`) or `/supervisor/events`.
    pub fn log_line(&mut self, event: bool, sim_ns: u64, log_ns: u64, level: u32, name: &str, text: &str) {
        let msg = Log {
            timestamp: Some(ts(sim_ns)),
            level: level.min(5) as i32,
            message: text.to_string(),
            name: name.to_string(),
            file: String::new(),
            line: 0,
        };
        if event {
            self.events.log_with_time(&msg, log_ns);
            self.counts[6] += 1;
        } else {
            self.log.log_with_time(&msg, log_ns);
            self.counts[5] += 1;
        }
    }

    /// Adds the `/camera/left` and `/camera/right` channels (pipelines with cameras).
    pub fn enable_cameras(&mut self) {
        if self.cameras.is_none() {
            let b = |t: &str| self._ctx.channel_builder(t).build::<RawImage>();
            self.cameras = Some([b(topics::CAMERAS[0]), b(topics::CAMERAS[1])]);
        }
    }

    /// A camera frame as foxglove.RawImage (`timestamp` = sim time, `step` = stride). Copies the
    /// pixels once, into the message being encoded.
    #[allow(
        clippy::too_many_arguments,
        reason = "one argument per part of the frame the IPC header carries (camera, times, size, encoding, stride, pixels): a struct would only rename them"
    )]
    pub fn camera_frame(
        &mut self,
        camera_id: u32,
        sim_ns: u64,
        log_ns: u64,
        width: u32,
        height: u32,
        encoding: &str,
        step: u32,
        data: &[u8],
    ) {
        let Some(ch) = self.cameras.as_ref().and_then(|c| c.get(camera_id as usize)) else { return };
        let msg = RawImage {
            timestamp: Some(ts(sim_ns)),
            frame_id: topics::CAMERAS[camera_id as usize].trim_start_matches('/').replace('/', "_"),
            width,
            height,
            encoding: encoding.to_string(),
            step,
            data: foxglove::bytes::Bytes::copy_from_slice(data),
        };
        ch.log_with_time(&msg, log_ns);
        self.camera_counts[camera_id as usize] += 1;
    }

    /// Adds the `/sim/objects` channel (pipelines with `[scene]`).
    pub fn enable_objects(&mut self) {
        if self.objects.is_none() {
            self.objects = Some(self._ctx.channel_builder(topics::OBJECTS).build::<SceneUpdate>());
        }
    }

    /// The scene's object states as one foxglove.SceneUpdate in the `world` frame: an entity per
    /// tracked body (id = body name; a cube of the body's first box geom when it has one, else a 3 cm sphere at its origin; metadata
    /// `lin_vel_m_s`), and an entity `contacts` whose metadata holds each pair's normal force
    /// (`"a|b"` → N).
    pub fn objects(&mut self, o: &shared_types::ObjectStates, log_ns: u64) {
        let Some(ch) = self.objects.as_ref() else { return };
        let t = Some(ts(o.header.sim_time_ns));
        let n = (o.n_objects as usize).min(shared_types::MAX_OBJECTS);
        let mut entities = Vec::with_capacity(n + 1);
        for i in 0..n {
            let (p, q, h, g) = (o.pos_in_world_m[i], o.quat_wxyz[i], o.half_extents_m[i], o.geom_offset_m[i]);
            let mut e = SceneEntity { timestamp: t, frame_id: "world".into(), id: o.object_name(i).to_string(), ..Default::default() };
            let v = o.lin_vel_in_world_m_s[i];
            e.metadata.push(KeyValuePair { key: "lin_vel_m_s".into(), value: format!("{:.6} {:.6} {:.6}", v[0], v[1], v[2]) });
            if h.iter().any(|x| *x > 0.0) {
                // The box centre: body origin + R(q)·offset.
                let r = rotate(q, g);
                let c = [p[0] + r[0], p[1] + r[1], p[2] + r[2]];
                e.cubes.push(CubePrimitive {
                    pose: Some(Pose {
                        position: Some(Vector3 { x: c[0], y: c[1], z: c[2] }),
                        orientation: Some(Quaternion { x: q[1], y: q[2], z: q[3], w: q[0] }),
                    }),
                    size: Some(Vector3 { x: 2.0 * h[0], y: 2.0 * h[1], z: 2.0 * h[2] }),
                    color: Some(Color { r: 0.6, g: 0.6, b: 0.6, a: 0.8 }),
                });
            } else {
                // A body without a box (pelvis, a wrist): a 3 cm sphere at its origin, so its pose is in the file.
                e.spheres.push(SpherePrimitive {
                    pose: Some(Pose {
                        position: Some(Vector3 { x: p[0], y: p[1], z: p[2] }),
                        orientation: Some(Quaternion { x: q[1], y: q[2], z: q[3], w: q[0] }),
                    }),
                    size: Some(Vector3 { x: 0.03, y: 0.03, z: 0.03 }),
                    color: Some(Color { r: 0.9, g: 0.5, b: 0.1, a: 0.9 }),
                });
            }
            entities.push(e);
        }
        let mut c = SceneEntity { timestamp: t, frame_id: "world".into(), id: "contacts".into(), ..Default::default() };
        for k in 0..(o.n_pairs as usize).min(shared_types::MAX_CONTACT_PAIRS) {
            let (a, b) = o.pair_name(k);
            c.metadata.push(KeyValuePair { key: format!("{a}|{b}"), value: format!("{:.6}", o.contact_force_n[k]) });
        }
        entities.push(c);
        ch.log_with_time(&SceneUpdate { deletions: vec![], entities }, log_ns);
        self.objects_count += 1;
    }

    /// Adds `/tf` and `/scene/meshes` and writes the scene once (at sim time 0): the robot and the task
    /// scene in Foxglove's 3D panel.
    pub fn enable_bodies(&mut self, g: &rt_sim::bodies::SceneGeometry) {
        let tf = self._ctx.channel_builder(topics::TF).build::<FrameTransforms>();
        let scene = self._ctx.channel_builder(topics::SCENE_MESHES).build::<SceneUpdate>();
        scene.log_with_time(&crate::scene3d::scene_update(g), realtime_ns());
        self.bodies = Some((tf, scene, crate::scene3d::frame_names(g)));
        self.bodies_counts = [0, 1];
    }

    /// `/tf`: every body's world pose.
    pub fn body_poses(&mut self, p: &shared_types::BodyPoses, log_ns: u64) {
        let Some((tf, _, names)) = self.bodies.as_ref() else { return };
        tf.log_with_time(&crate::scene3d::frame_transforms(names, p), log_ns);
        self.bodies_counts[0] += 1;
    }

    /// Messages written so far.
    pub fn messages(&self) -> u64 {
        self.counts.iter().sum::<u64>()
            + self.camera_counts.iter().sum::<u64>()
            + self.objects_count
            + self.bodies_counts.iter().sum::<u64>()
    }

    /// Closes the current chunk and writes it out (a reader of the file then sees everything so far).
    pub fn flush(&mut self) -> anyhow::Result<u64> {
        let t = Instant::now();
        if let Some(h) = &self.handle {
            h.flush().map_err(|e| anyhow::anyhow!("MCAP flush {}: {e}", self.path.display()))?;
        }
        let ns = t.elapsed().as_nanos() as u64;
        self.flushes += 1;
        self.flush_ns_total += ns;
        self.flush_ns_max = self.flush_ns_max.max(ns);
        self.bytes = std::fs::metadata(&self.path).map(|m| m.len()).unwrap_or(self.bytes);
        Ok(ns)
    }

    /// Writes the summary section and closes the file.
    pub fn finish(&mut self) -> anyhow::Result<()> {
        if let Some(h) = self.handle.take() {
            let w = h.close().map_err(|e| anyhow::anyhow!("MCAP finish {}: {e}", self.path.display()))?;
            let f = w.into_inner().map_err(|e| anyhow::anyhow!("MCAP finish {}: {e}", self.path.display()))?;
            f.sync_all().ok();
        }
        self.bytes = std::fs::metadata(&self.path).map(|m| m.len()).unwrap_or(self.bytes);
        Ok(())
    }

    /// Counts and sizes.
    pub fn stats(&self) -> WriterStats {
        WriterStats {
            path: self.path.clone(),
            topics: topics::ALL
                .iter()
                .zip(self.counts)
                .chain(if self.cameras.is_some() { topics::CAMERAS.iter().zip(self.camera_counts).collect::<Vec<_>>() } else { vec![] })
                .chain(self.objects.is_some().then_some((&topics::OBJECTS, self.objects_count)))
                .chain(if self.bodies.is_some() {
                    vec![(&topics::TF, self.bodies_counts[0]), (&topics::SCENE_MESHES, self.bodies_counts[1])]
                } else {
                    vec![]
                })
                .map(|(t, c)| (t.to_string(), c))
                .collect(),
            messages: self.messages(),
            flushes: self.flushes,
            flush_ms_max: self.flush_ns_max as f64 / 1e6,
            flush_ms_mean: if self.flushes > 0 { self.flush_ns_total as f64 / self.flushes as f64 / 1e6 } else { 0.0 },
            bytes: self.bytes,
        }
    }

    /// File path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Creates `path`, or, when another live recorder holds it, `<stem>.e<epoch>.mcap` beside it (then
    /// `<stem>.e<epoch>-<pid>.mcap`).
    pub fn create_unclobbered(path: &Path, epoch: u32, meta: &RunMetadata) -> anyhow::Result<Self> {
        let stem = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "recording".into());
        let ext = path.extension().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "mcap".into());
        // A later instance (restart after a crash, swap) never reuses the first instance's path: after
        // a kill -9 the lock is gone but the file holds the run so far and must stay readable.
        let mut candidates = vec![
            path.with_file_name(format!("{stem}.e{epoch}.{ext}")),
            path.with_file_name(format!("{stem}.e{epoch}-{}.{ext}", std::process::id())),
        ];
        if epoch <= 1 {
            candidates.insert(0, path.to_path_buf());
        }
        let mut last = None;
        for c in candidates {
            match Self::create(&c, meta) {
                Ok(f) => return Ok(f),
                Err(e) if e.downcast_ref::<FileBusy>().is_some() => last = Some(e),
                Err(e) => return Err(e),
            }
        }
        Err(last.expect("tried a path"))
    }

    /// Leaves the file as a kill -9 would (no summary, nothing more written): for tests.
    pub fn abandon(mut self) {
        if let Some(h) = self.handle.take() {
            // Dropping the handle would finish the file; leak it instead so the bytes stay as they are.
            std::mem::forget(h);
        }
    }
}

impl Drop for McapFile {
    fn drop(&mut self) {
        let _ = self.finish();
    }
}

/// Rotates `v` by the unit quaternion `q` (w, x, y, z).
fn rotate(q: [f64; 4], v: [f64; 3]) -> [f64; 3] {
    let (w, x, y, z) = (q[0], q[1], q[2], q[3]);
    // v + 2 w (u × v) + 2 u × (u × v), u = (x, y, z)
    let t = [2.0 * (y * v[2] - z * v[1]), 2.0 * (z * v[0] - x * v[2]), 2.0 * (x * v[1] - y * v[0])];
    [v[0] + w * t[0] + (y * t[2] - z * t[1]), v[1] + w * t[1] + (z * t[0] - x * t[2]), v[2] + w * t[2] + (x * t[1] - y * t[0])]
}

#[cfg(test)]
mod joint_topic_tests {
    use super::*;

    #[test]
    fn count_index_is_the_topics_place_in_all() {
        for t in [JointTopic::Measured, JointTopic::Targets, JointTopic::MotionGoal, JointTopic::Torques, JointTopic::HitQRef] {
            assert_eq!(topics::ALL[t.count_index()], t.topic());
        }
    }
}
