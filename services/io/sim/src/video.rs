//! Chase-camera video (`scripts/start … --video FILE.mp4`, `[video]`): an offscreen camera that follows a
//! body (the pelvis) from a fixed world direction, rendered on a thread of its own (EGL, as the head
//! cameras: `crate::camera`) from the render-only model with decimated meshes, piped as raw RGB to
//! `ffmpeg … -c:v libx264` (H.264 MP4).
//!
//! * **Lockstep**: frame k shows exactly the state at the first step at or after k / fps of sim time. The
//!   physics thread hands the state over through the seqlock (`camera::Snapshot`) and waits only until the
//!   render thread has *taken* the previous frame's state (and for the last frame before END). Frames are a
//!   function of qpos only, and nothing flows back into physics: the trajectory is that of a run without
//!   `--video`, and two runs render the same pixels.
//! * **Realtime**: frames on absolute deadlines at `fps` of wall time from the newest state; physics never
//!   waits (a frame that overruns skips slots, counted in `frames_dropped`).
//! * **Output**: the MP4, `video_frames.csv` in the run folder (frame, state seq, sim time, FNV-1a 64 of the
//!   frame's RGB bytes: two runs compare frame by frame), `video_frame.png` (the frame in the middle of the
//!   run) and the report's `frames_fnv1a64` (FNV-1a 64 over every frame's hash).

use crate::camera::{egl_context, ms_hist, q_ms, render_model, Snapshot};
use crate::SimCore;
use mujoco_rs::prelude::*;
use rt_common::time::{monotonic_ns, Backoff, Periodic};
use rt_io_config::{CamerasConfig, VideoConfig};
use rt_pipeline::Pipeline;
use serde::Serialize;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::Ordering;
use std::sync::Arc;

/// File names in the run folder.
pub const FRAMES_CSV: &str = "video_frames.csv";
/// The frame saved as PNG.
pub const FRAME_PNG: &str = "video_frame.png";
/// ffmpeg's messages.
pub const FFMPEG_LOG: &str = "video.ffmpeg.log";

/// What the video thread reports (`sim.<epoch>.json` → `video`, and the run summary's `video`).
#[derive(Debug, Default, Clone, Serialize)]
pub struct VideoReport {
    /// The MP4 written.
    pub out: String,
    /// Frame size, px.
    pub width_px: u32,
    /// Frame size, px.
    pub height_px: u32,
    /// Configured frames per second.
    pub fps: f64,
    /// Frames rendered and handed to ffmpeg.
    pub frames: u64,
    /// Sim time of the first and the last frame, s.
    pub first_frame_s: f64,
    /// Sim time of the last frame, s.
    pub last_frame_s: f64,
    /// FNV-1a 64 over every frame's FNV-1a 64 (hex): equal in two runs iff every frame is.
    pub frames_fnv1a64: String,
    /// Per-frame hashes (frame, state seq, sim time, hash).
    pub frames_csv: String,
    /// The frame saved as PNG (the middle one).
    pub png: String,
    /// Its frame index.
    pub png_frame: u64,
    /// Render time of one frame (scene update, draw, read-back), ms.
    pub render_ms_p50: f64,
    /// 99th percentile, ms.
    pub render_ms_p99: f64,
    /// Writing one frame to ffmpeg's pipe (blocks while the encoder is behind), ms, median.
    pub encode_ms_p50: f64,
    /// 99th percentile, ms.
    pub encode_ms_p99: f64,
    /// Realtime: frame slots skipped because rendering had not kept up.
    pub frames_dropped: u64,
    /// Lockstep: wall time the physics thread waited for the renderer, s.
    pub physics_wait_s: f64,
    /// Seconds to build the render model, the GL context and start ffmpeg.
    pub init_s: f64,
    /// Seconds from the end of rendering to ffmpeg's exit (flushing the encoder).
    pub finish_s: f64,
    /// The error that stopped the video, if any.
    pub error: Option<String>,
}

/// FNV-1a, 64 bit.
pub fn fnv1a64(bytes: &[u8]) -> u64 {
    let mut h = 0xcbf2_9ce4_8422_2325u64;
    for &b in bytes {
        h ^= b as u64;
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}

/// When lockstep frames are due: at sim times k · period (the first state at or after each, 0.5 µs slack
/// for the rounding of `time`).
#[derive(Debug, Clone, Copy)]
pub struct FrameClock {
    /// Frame period, ns of sim time.
    pub period_ns: u64,
    /// Sim time of the next frame, ns.
    pub next_ns: u64,
}

impl FrameClock {
    /// Frames every `period_ns`, the first at 0.
    pub fn new(period_ns: u64) -> Self {
        Self { period_ns, next_ns: 0 }
    }

    /// True when the state at `t_ns` is the one of the next frame (and moves on to the one after).
    pub fn due(&mut self, t_ns: u64) -> bool {
        if t_ns + self.period_ns <= self.next_ns {
            // The sim was reset: time went back.
            self.next_ns = t_ns;
        }
        if t_ns + 500 < self.next_ns {
            return false;
        }
        while self.next_ns <= t_ns + 500 {
            self.next_ns += self.period_ns;
        }
        true
    }
}

/// The frame saved as PNG: the middle one of a run of `duration_s` at `fps`.
pub fn png_frame(duration_s: f64, fps: f64) -> u64 {
    ((duration_s * fps).floor() as u64) / 2
}

/// ffmpeg's arguments: raw RGB24 frames of `w`×`h` at `fps` on stdin → H.264 (libx264, yuv420p) MP4.
pub fn ffmpeg_args(c: &VideoConfig, out: &Path) -> Vec<String> {
    let s = |x: &str| x.to_string();
    vec![
        s("-hide_banner"),
        s("-loglevel"),
        s("error"),
        s("-y"),
        s("-f"),
        s("rawvideo"),
        s("-pix_fmt"),
        s("rgb24"),
        s("-s"),
        format!("{}x{}", c.width_px, c.height_px),
        s("-r"),
        format!("{}", c.fps),
        s("-i"),
        s("-"),
        s("-an"),
        s("-c:v"),
        s("libx264"),
        s("-preset"),
        s("veryfast"),
        s("-crf"),
        c.crf.to_string(),
        s("-pix_fmt"),
        s("yuv420p"),
        // One encoder thread: the machine's cores belong to the run.
        s("-threads"),
        s("1"),
        s("-movflags"),
        s("+faststart"),
        out.display().to_string(),
    ]
}

/// A restarted sim (epoch > 1) writes `NAME.epochN.mp4` beside the first instance's video.
pub fn out_for_epoch(out: &Path, epoch: u32) -> PathBuf {
    if epoch <= 1 {
        return out.to_path_buf();
    }
    let stem = out.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "video".into());
    out.with_file_name(format!("{stem}.epoch{epoch}.mp4"))
}

/// The ffmpeg child, fed raw frames on its stdin.
struct Encoder {
    child: std::process::Child,
    stdin: Option<std::process::ChildStdin>,
}

impl Encoder {
    fn spawn(c: &VideoConfig, out: &Path, log: &Path) -> Result<Self, String> {
        if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|e| format!("video: cannot create the folder {} ({e})", dir.display()))?;
        }
        let log_file = std::fs::File::create(log).map_err(|e| format!("video: cannot create {} ({e})", log.display()))?;
        let mut child = std::process::Command::new(&c.ffmpeg)
            .args(ffmpeg_args(c, out))
            .stdin(std::process::Stdio::piped())
            .stdout(std::process::Stdio::null())
            .stderr(log_file)
            .spawn()
            .map_err(|e| {
                format!(
                    "video: cannot start '{}' ({e}): install ffmpeg (scripts/setup does: apt-get install ffmpeg) or set video.ffmpeg",
                    c.ffmpeg.display()
                )
            })?;
        let stdin = child.stdin.take();
        Ok(Self { child, stdin })
    }

    fn write(&mut self, px: &[u8]) -> Result<(), String> {
        let Some(s) = self.stdin.as_mut() else { return Err("video: ffmpeg's input is closed".into()) };
        s.write_all(px).map_err(|e| format!("video: ffmpeg stopped taking frames ({e}); see {FFMPEG_LOG} in the run folder"))
    }

    fn finish(mut self) -> Result<(), String> {
        drop(self.stdin.take());
        let st = self.child.wait().map_err(|e| format!("video: waiting for ffmpeg: {e}"))?;
        if st.success() {
            Ok(())
        } else {
            Err(format!("video: ffmpeg exited with {st}; see {FFMPEG_LOG} in the run folder"))
        }
    }
}

/// The chase camera's renderer (render thread only).
struct Chase {
    data: MjData<Box<MjModel>>,
    scene: MjvScene,
    ctx: MjrContext,
    opt: MjvOption,
    cam: MjvCamera,
    vp: MjrRectangle,
    follow: usize,
    qpos: Vec<f64>,
    px: Vec<u8>,
    _gl: crate::camera::Gl,
}

impl Chase {
    fn new(job: &VideoJob) -> anyhow::Result<Self> {
        let v = &job.cfg;
        // The head cameras' render model (decimated meshes, duplicates hidden) without cameras.
        let mut cc: CamerasConfig = serde_json::from_str("{}").expect("every [cameras] key has a default");
        cc.names.clear();
        cc.width_px = v.width_px;
        cc.height_px = v.height_px;
        cc.decimated_meshes = v.decimated_meshes;
        cc.render_meshes_dir = v.render_meshes_dir.clone();
        let (mut model, _) =
            render_model(&job.mjcf, &cc).map_err(|e| anyhow::anyhow!("video: {}", e.to_string().replace("cameras:", "").trim()))?;
        crate::scene::apply_static(&mut model, &job.statics);
        model.vis_mut().global.fovy = v.fovy_deg as f32;
        let follow = model.name_to_id(MjtObjBase::mjOBJ_BODY, &v.follow_body).ok_or_else(|| {
            anyhow::anyhow!("video: the model {} has no body '{}' (video.follow_body)", job.mjcf.display(), v.follow_body)
        })?;
        let gl = egl_context()?;
        let data = MjData::new(Box::new(model));
        if data.model().ffi().nq as usize != job.nq {
            anyhow::bail!("video: the render model has nq {} but physics has {}", data.model().ffi().nq, job.nq);
        }
        // SAFETY: the EGL context made current above stays current on this thread for the renderer's
        // lifetime (dropped after the MuJoCo context: field order).
        let mut ctx = unsafe { MjrContext::new(data.model()) };
        ctx.offscreen();
        let mut scene = MjvScene::new(data.model(), data.model().ffi().ngeom as usize + 100);
        // SAFETY: plain flag bytes of the scene.
        unsafe {
            let f = &mut scene.ffi_mut().flags;
            f[MjtRndFlag::mjRND_SHADOW as usize] = v.shadows as u8;
            f[MjtRndFlag::mjRND_REFLECTION as usize] = 0;
            f[MjtRndFlag::mjRND_SKYBOX as usize] = 0;
        }
        let mut cam = MjvCamera::new_free(data.model());
        cam.distance = v.distance_m;
        cam.azimuth = v.azimuth_deg;
        cam.elevation = v.elevation_deg;
        let nq = job.nq;
        Ok(Self {
            data,
            scene,
            ctx,
            opt: MjvOption::default(),
            cam,
            vp: MjrRectangle::new(0, 0, v.width_px as i32, v.height_px as i32),
            follow,
            qpos: vec![0.0; nq],
            px: vec![0; (v.width_px * v.height_px * 3) as usize],
            _gl: gl,
        })
    }

    /// Renders the state in `self.qpos` into `self.px` (RGB8, top row first).
    fn render(&mut self) -> anyhow::Result<()> {
        self.data.qpos_mut().copy_from_slice(&self.qpos);
        self.data.kinematics();
        self.data.camlight();
        self.cam.lookat = self.data.xpos()[self.follow];
        self.scene.update(&mut self.data, &self.opt, &MjvPerturb::default(), &mut self.cam);
        self.scene.render(&self.vp, &self.ctx);
        self.ctx.read_pixels(Some(self.px.as_mut_slice()), None, &self.vp).map_err(|e| anyhow::anyhow!("video: read_pixels: {e:?}"))?;
        crate::camera::flip_rows(&mut self.px, (self.vp.width * 3) as usize);
        Ok(())
    }
}

/// What the render thread needs (moved into it).
struct VideoJob {
    cfg: VideoConfig,
    out: PathBuf,
    mjcf: PathBuf,
    statics: Vec<crate::scene::StaticPose>,
    run_dir: PathBuf,
    lockstep: bool,
    nq: usize,
    png_frame: u64,
}

struct Shared {
    snap: Snapshot,
    gate: crate::frame_gate::FrameGate,
}

/// The video of a running sim.
pub struct Video {
    shared: Arc<Shared>,
    thread: Option<std::thread::JoinHandle<VideoReport>>,
    clock: FrameClock,
    wait_ns: u64,
}

impl Video {
    /// Starts the render thread and ffmpeg (None without `video.out`), and waits until both are ready so a
    /// missing EGL, mesh folder, body or ffmpeg fails the sim's start with its reason.
    pub fn start(p: &Pipeline, core: &SimCore, run_dir: &Path, epoch: u32) -> anyhow::Result<Option<Self>> {
        let Some(out) = p.video.out.as_ref() else { return Ok(None) };
        let robot = p.robot()?;
        let job = VideoJob {
            cfg: p.video.clone(),
            out: out_for_epoch(out, epoch),
            mjcf: SimCore::model_mjcf(p, &robot)?,
            statics: core.scene.as_ref().map(|s| s.statics.clone()).unwrap_or_default(),
            run_dir: run_dir.to_path_buf(),
            lockstep: p.mode == rt_common::config::Mode::Lockstep,
            nq: core.data.qpos().len(),
            png_frame: png_frame(p.duration_s, p.video.fps),
        };
        let shared = Arc::new(Shared { snap: Snapshot::new(job.nq), gate: Default::default() });
        let (ready_tx, ready_rx) = std::sync::mpsc::sync_channel::<Result<(), String>>(1);
        let sh = shared.clone();
        let thread = std::thread::Builder::new()
            .name("sim-video".into())
            .spawn(move || video_thread(sh, job, ready_tx))
            .map_err(|e| anyhow::anyhow!("video: cannot spawn the render thread: {e}"))?;
        match ready_rx.recv() {
            Ok(Ok(())) => {}
            Ok(Err(e)) => {
                let _ = thread.join();
                anyhow::bail!("{e}");
            }
            Err(_) => {
                let _ = thread.join();
                anyhow::bail!("video: the render thread ended during start-up");
            }
        }
        let period_ns = (1e9 / p.video.fps).round() as u64;
        Ok(Some(Self { shared, thread: Some(thread), clock: FrameClock::new(period_ns), wait_ns: 0 }))
    }

    /// Realtime: the newest state (every physics step; wait-free).
    #[inline]
    pub fn offer(&self, core: &SimCore, state_seq: u64) {
        self.shared.snap.write((core.data.ffi().time * 1e9).round() as u64, state_seq, core.data.qpos());
    }

    /// Lockstep: called with every state; at each frame's state it waits until the previous frame's state
    /// was taken, then hands this one over.
    pub fn lockstep_state(&mut self, core: &SimCore, state_seq: u64) {
        if self.shared.gate.failed.load(Ordering::Relaxed) || !self.clock.due((core.data.ffi().time * 1e9).round() as u64) {
            return;
        }
        let Some(req) = self.shared.gate.wait_for_taken(&mut self.wait_ns) else { return };
        self.offer(core, state_seq);
        self.shared.gate.request(req);
    }

    /// Lockstep: waits until every requested frame went to ffmpeg (before the END state).
    pub fn drain(&mut self) {
        self.shared.gate.drain(&mut self.wait_ns);
    }

    /// Stops the render thread (ffmpeg finishes the MP4) and returns its report.
    pub fn finish(mut self) -> VideoReport {
        self.shared.gate.stop.store(true, Ordering::Release);
        let mut r = self
            .thread
            .take()
            .and_then(|t| t.join().ok())
            .unwrap_or_else(|| VideoReport { error: Some("video: render thread panicked".into()), ..Default::default() });
        r.physics_wait_s = self.wait_ns as f64 * 1e-9;
        r
    }
}

impl Drop for Video {
    fn drop(&mut self) {
        self.shared.gate.stop.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// The render thread's state while frames go out.
struct Sink {
    enc: Encoder,
    csv: std::io::BufWriter<std::fs::File>,
    combined: u64,
    png_done: bool,
    h_render: hdrhistogram::Histogram<u64>,
    h_encode: hdrhistogram::Histogram<u64>,
}

impl Sink {
    /// Renders the state in `r.qpos`, hashes it, logs the hash, saves the PNG frame, feeds ffmpeg.
    fn frame(&mut self, r: &mut Chase, job: &VideoJob, rep: &mut VideoReport, stamp: (u64, u64, u64)) -> anyhow::Result<()> {
        let t0 = monotonic_ns();
        r.render()?;
        let t1 = monotonic_ns();
        let h = fnv1a64(&r.px);
        self.combined = fnv1a64_step(self.combined, h);
        let k = rep.frames;
        writeln!(self.csv, "{k},{},{:.6},{h:016x}", stamp.1, stamp.0 as f64 * 1e-9)?;
        if !self.png_done && k >= job.png_frame {
            write_png(&job.run_dir.join(FRAME_PNG), &r.px, job.cfg.width_px, job.cfg.height_px)?;
            rep.png_frame = k;
            self.png_done = true;
        }
        self.enc.write(&r.px).map_err(|e| anyhow::anyhow!(e))?;
        let t2 = monotonic_ns();
        let _ = self.h_render.record(((t1 - t0) / 1000).max(1));
        let _ = self.h_encode.record(((t2 - t1) / 1000).max(1));
        if k == 0 {
            rep.first_frame_s = stamp.0 as f64 * 1e-9;
        }
        rep.last_frame_s = stamp.0 as f64 * 1e-9;
        rep.frames += 1;
        Ok(())
    }
}

/// Folds one frame hash into the combined hash (FNV-1a over its 8 little-endian bytes).
pub fn fnv1a64_step(mut acc: u64, h: u64) -> u64 {
    if acc == 0 {
        acc = 0xcbf2_9ce4_8422_2325;
    }
    for b in h.to_le_bytes() {
        acc ^= b as u64;
        acc = acc.wrapping_mul(0x0100_0000_01b3);
    }
    acc
}

/// Writes an RGB8 image (top row first) as PNG.
pub fn write_png(path: &Path, px: &[u8], w: u32, h: u32) -> anyhow::Result<()> {
    use mujoco_rs::renderer::png;
    let f = std::fs::File::create(path).map_err(|e| anyhow::anyhow!("video: cannot create {}: {e}", path.display()))?;
    let mut enc = png::Encoder::new(std::io::BufWriter::new(f), w, h);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    enc.write_header()?.write_image_data(px)?;
    Ok(())
}

/// Builds the renderer, ffmpeg and the hash file; the error names what is missing.
fn init_sink(job: &VideoJob, rep: &mut VideoReport) -> Result<(Chase, Sink), String> {
    let r = Chase::new(job).map_err(|e| format!("{e:#}"))?;
    let csv_path = job.run_dir.join(FRAMES_CSV);
    let mut csv = std::io::BufWriter::new(
        std::fs::File::create(&csv_path).map_err(|e| format!("video: cannot create {} ({e})", csv_path.display()))?,
    );
    writeln!(csv, "frame,state_seq,sim_time_s,fnv1a64").map_err(|e| format!("video: {e}"))?;
    let enc = Encoder::spawn(&job.cfg, &job.out, &job.run_dir.join(FFMPEG_LOG))?;
    rep.frames_csv = csv_path.display().to_string();
    Ok((r, Sink { enc, csv, combined: 0, png_done: false, h_render: ms_hist(), h_encode: ms_hist() }))
}

/// The render thread: set up (reporting success or the reason on `ready`), render until told to stop,
/// then let ffmpeg finish the file.
fn video_thread(sh: Arc<Shared>, job: VideoJob, ready: std::sync::mpsc::SyncSender<Result<(), String>>) -> VideoReport {
    rt_common::time::sched_other();
    let t0 = monotonic_ns();
    let c = &job.cfg;
    let mut rep =
        VideoReport { out: job.out.display().to_string(), width_px: c.width_px, height_px: c.height_px, fps: c.fps, ..Default::default() };
    let (mut r, mut sink) = match init_sink(&job, &mut rep) {
        Ok(x) => x,
        Err(e) => {
            let _ = ready.send(Err(e));
            return rep;
        }
    };
    rep.init_s = (monotonic_ns() - t0) as f64 * 1e-9;
    eprintln!(
        "sim: video {}×{} px at {} fps following '{}' → {} (ready in {:.2} s)",
        c.width_px, c.height_px, c.fps, c.follow_body, rep.out, rep.init_s
    );
    let _ = ready.send(Ok(()));
    let res = if job.lockstep {
        video_lockstep(&sh, &mut r, &mut sink, &job, &mut rep)
    } else {
        video_realtime(&sh, &mut r, &mut sink, &job, &mut rep)
    };
    if let Err(e) = res {
        eprintln!("sim: video stopped: {e:#}");
        rep.error = Some(format!("{e:#}"));
        sh.gate.failed.store(true, Ordering::Release);
    }
    let t_end = monotonic_ns();
    let _ = sink.csv.flush();
    if let Err(e) = sink.enc.finish() {
        rep.error.get_or_insert(e);
    }
    rep.finish_s = (monotonic_ns() - t_end) as f64 * 1e-9;
    rep.frames_fnv1a64 = format!("{:016x}", sink.combined);
    rep.png = if sink.png_done { job.run_dir.join(FRAME_PNG).display().to_string() } else { String::new() };
    rep.render_ms_p50 = q_ms(&sink.h_render, 0.5);
    rep.render_ms_p99 = q_ms(&sink.h_render, 0.99);
    rep.encode_ms_p50 = q_ms(&sink.h_encode, 0.5);
    rep.encode_ms_p99 = q_ms(&sink.h_encode, 0.99);
    rep
}

/// Lockstep: one frame per state the physics thread requests, marked taken as soon as its snapshot is
/// copied (physics goes on meanwhile) and done once written to ffmpeg.
fn video_lockstep(sh: &Shared, r: &mut Chase, sink: &mut Sink, job: &VideoJob, rep: &mut VideoReport) -> anyhow::Result<()> {
    let mut b = Backoff::new();
    let mut done = 0u64;
    loop {
        if sh.gate.requested.load(Ordering::Acquire) > done {
            b = Backoff::new();
            let Some(stamp) = sh.snap.read(&mut r.qpos) else { continue };
            sh.gate.taken.store(done + 1, Ordering::Release);
            let res = sink.frame(r, job, rep, stamp);
            done += 1;
            sh.gate.done.store(done, Ordering::Release);
            res?;
        } else if sh.gate.stop.load(Ordering::Acquire) {
            return Ok(());
        } else {
            b.snooze();
        }
    }
}

/// Realtime: after the first state, the newest snapshot on absolute deadlines at `fps`; overruns skip slots.
fn video_realtime(sh: &Shared, r: &mut Chase, sink: &mut Sink, job: &VideoJob, rep: &mut VideoReport) -> anyhow::Result<()> {
    while sh.snap.writes() == 0 && !sh.gate.stop.load(Ordering::Acquire) {
        std::thread::sleep(std::time::Duration::from_millis(1));
    }
    let period_ns = (1e9 / job.cfg.fps).round() as u64;
    let mut clock = Periodic::new(period_ns, monotonic_ns());
    let (mut first_ns, mut last_ns) = (0u64, 0u64);
    while !sh.gate.stop.load(Ordering::Acquire) {
        let (now, _) = clock.wait();
        let Some(stamp) = sh.snap.read(&mut r.qpos) else { continue };
        sink.frame(r, job, rep, stamp)?;
        if first_ns == 0 {
            first_ns = now;
        }
        last_ns = now;
    }
    let slots = if last_ns > first_ns { (last_ns - first_ns) / period_ns + 1 } else { rep.frames };
    rep.frames_dropped = slots.saturating_sub(rep.frames);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fnv1a64_matches_the_reference_vectors() {
        assert_eq!(fnv1a64(b""), 0xcbf2_9ce4_8422_2325);
        assert_eq!(fnv1a64(b"a"), 0xaf63_dc4c_8601_ec8c);
        assert_eq!(fnv1a64(b"foobar"), 0x8594_4171_f739_67e8);
    }

    #[test]
    fn frames_fall_on_k_over_fps_of_sim_time() {
        // 30 fps on a 5 ms physics step: the first state at or after each k / 30 s.
        let mut c = FrameClock::new((1e9f64 / 30.0).round() as u64);
        let due: Vec<u64> = (0..=40u64).map(|n| n * 5_000_000).filter(|&t| c.due(t)).collect();
        assert_eq!(due, vec![0, 35_000_000, 70_000_000, 100_000_000, 135_000_000, 170_000_000, 200_000_000]);
        // A reset (time back to 0) starts over.
        assert!(c.due(0));
    }

    #[test]
    fn ffmpeg_reads_raw_rgb_of_the_configured_size_and_writes_h264() {
        let c = VideoConfig::default();
        let a = ffmpeg_args(&c, Path::new("/tmp/x.mp4")).join(" ");
        assert!(a.contains("-f rawvideo -pix_fmt rgb24 -s 640x360 -r 30 -i -"), "{a}");
        assert!(a.contains("-c:v libx264") && a.contains("-pix_fmt yuv420p") && a.ends_with("/tmp/x.mp4"), "{a}");
    }

    #[test]
    fn png_is_the_middle_frame_and_restarts_get_their_own_file() {
        assert_eq!(png_frame(15.0, 30.0), 225);
        assert_eq!(out_for_epoch(Path::new("/v/run.mp4"), 1), PathBuf::from("/v/run.mp4"));
        assert_eq!(out_for_epoch(Path::new("/v/run.mp4"), 2), PathBuf::from("/v/run.epoch2.mp4"));
    }

    #[test]
    fn combined_hash_depends_on_every_frame_and_its_order() {
        let a = fnv1a64_step(fnv1a64_step(0, 1), 2);
        assert_eq!(a, fnv1a64_step(fnv1a64_step(0, 1), 2));
        assert_ne!(a, fnv1a64_step(fnv1a64_step(0, 2), 1));
    }
}
