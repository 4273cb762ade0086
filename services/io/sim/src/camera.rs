//! Binocular head cameras: offscreen MuJoCo rendering (EGL; Mesa llvmpipe on a CPU) on a thread
//! of its own, frames published as `[u8]` RGB8 slices written in place into iceoryx2 loans.
//!
//! * **Render model**: the pipeline's MJCF through `MjSpec`, with every mesh file replaced by its
//!   decimated copy from `cameras.render_meshes_dir` (made by `scripts/setup`), exact duplicate
//!   visual geoms hidden (holosoma's G1 lists most visual meshes twice), and the two cameras added
//!   to `cameras.mount_body` (±baseline/2 along its y axis, looking along +x, pitched down). Physics
//!   keeps the original model; the render model has the same joints, so qpos maps one to one.
//! * **State hand-over**: the physics thread writes qpos, sim time and the state seq into a
//!   seqlock ([`Snapshot`]) — wait-free, no allocation, never blocked by the reader.
//! * **Realtime**: the render thread runs at normal priority (SCHED_OTHER, while physics is FIFO)
//!   on absolute deadlines at `cameras.rate_hz`, rendering the newest snapshot; a frame that
//!   cannot keep up skips slots (counted as dropped) instead of delaying anybody.
//! * **Lockstep**: frames are due at sim times k / rate_hz; the physics thread hands the state over
//!   at the first step at or after each, waits only until the render thread has *taken* the
//!   previous snapshot (rendering overlaps the following physics steps), and waits for the last
//!   frame before the run's END. Frames are a function of qpos only: two runs render the same
//!   pixels.
//! * **Zero copy**: `mjr_readPixels` writes straight into the loaned shared memory, rows are
//!   flipped in place there (OpenGL reads bottom-up), then the sample is sent.

use crate::SimCore;
use mujoco_rs::mujoco_c;
use mujoco_rs::prelude::*;
use mujoco_rs::wrappers::mj_editing::MjSpec;
use rt_common::frames::FramePub;
use rt_common::time::{monotonic_ns, Backoff, Periodic};
use rt_io_config::CamerasConfig;
use rt_pipeline::Pipeline;
use serde::Serialize;
use shared_types::frame::{encoding, FrameHeader};
use std::path::{Path, PathBuf};
use std::sync::atomic::{fence, AtomicU64, Ordering};
use std::sync::Arc;

/// The state the renderer needs, handed from the physics thread through a seqlock.
pub struct Snapshot {
    seq: AtomicU64,
    time_ns: AtomicU64,
    state_seq: AtomicU64,
    wall_ns: AtomicU64,
    qpos: Box<[AtomicU64]>,
}

impl Snapshot {
    /// Room for `nq` positions.
    pub fn new(nq: usize) -> Self {
        Self {
            seq: AtomicU64::new(0),
            time_ns: AtomicU64::new(0),
            state_seq: AtomicU64::new(0),
            wall_ns: AtomicU64::new(0),
            qpos: (0..nq).map(|_| AtomicU64::new(0)).collect(),
        }
    }

    /// Writer (one thread): wait-free, no allocation.
    #[inline]
    pub fn write(&self, time_ns: u64, state_seq: u64, qpos: &[f64]) {
        let s = self.seq.load(Ordering::Relaxed);
        self.seq.store(s.wrapping_add(1), Ordering::Relaxed);
        fence(Ordering::Release);
        self.time_ns.store(time_ns, Ordering::Relaxed);
        self.state_seq.store(state_seq, Ordering::Relaxed);
        self.wall_ns.store(monotonic_ns(), Ordering::Relaxed);
        for (a, v) in self.qpos.iter().zip(qpos) {
            a.store(v.to_bits(), Ordering::Relaxed);
        }
        self.seq.store(s.wrapping_add(2), Ordering::Release);
    }

    /// Reader: a consistent copy (retries while a write is in progress). Returns
    /// (sim time ns, state seq, wall ns of the write), or None before the first write.
    pub fn read(&self, qpos: &mut [f64]) -> Option<(u64, u64, u64)> {
        loop {
            let s1 = self.seq.load(Ordering::Acquire);
            if s1 == 0 {
                return None;
            }
            if s1 & 1 == 1 {
                std::hint::spin_loop();
                continue;
            }
            let t = self.time_ns.load(Ordering::Relaxed);
            let n = self.state_seq.load(Ordering::Relaxed);
            let w = self.wall_ns.load(Ordering::Relaxed);
            for (q, a) in qpos.iter_mut().zip(self.qpos.iter()) {
                *q = f64::from_bits(a.load(Ordering::Relaxed));
            }
            fence(Ordering::Acquire);
            if self.seq.load(Ordering::Relaxed) == s1 {
                return Some((t, n, w));
            }
        }
    }

    /// Writes so far (even = none in progress).
    pub fn writes(&self) -> u64 {
        self.seq.load(Ordering::Relaxed) / 2
    }
}

struct Shared {
    snap: Snapshot,
    gate: crate::frame_gate::FrameGate,
}

/// What the camera thread reports (merged into the sim report and the run summary).
#[derive(Debug, Default, Clone, Serialize)]
pub struct CameraReport {
    /// Camera names (id order).
    pub names: Vec<String>,
    /// Frame size, px.
    pub width_px: u32,
    /// Frame size, px.
    pub height_px: u32,
    /// Configured rate per camera, Hz.
    pub rate_hz_target: f64,
    /// Achieved rate per camera (realtime: frames / wall time of the rendering window; lockstep:
    /// frames / sim time), Hz.
    pub rate_hz: f64,
    /// Frames published per camera.
    pub frames: Vec<u64>,
    /// Render time of one camera frame (scene update, draw, read-back into the loan, send), ms.
    pub render_ms_p50: f64,
    /// 99th percentile, ms.
    pub render_ms_p99: f64,
    /// Maximum, ms.
    pub render_ms_max: f64,
    /// Both cameras of one frame slot, ms.
    pub pair_ms_p50: f64,
    /// 99th percentile, ms.
    pub pair_ms_p99: f64,
    /// Realtime: frame slots skipped because rendering had not kept up.
    pub frames_dropped: u64,
    /// Realtime: frame pairs that finished after the next slot's deadline.
    pub frames_late: u64,
    /// Realtime: mean age of the state rendered (snapshot write → frame sent), ms.
    pub state_age_ms_mean: f64,
    /// Lockstep: wall time the physics thread waited for the renderer, s.
    pub physics_wait_s: f64,
    /// Triangles of the render model's meshes that are drawn.
    pub render_triangles: u64,
    /// Meshes replaced by decimated copies / left at full resolution.
    pub decimated_meshes: u32,
    /// Meshes without a decimated copy (rendered at full resolution).
    pub full_res_meshes: u32,
    /// Duplicate visual geoms hidden.
    pub duplicate_geoms_hidden: u32,
    /// Seconds to build the render model and the GL context.
    pub init_s: f64,
    /// Scheduling of the render thread.
    pub sched: String,
    /// The error that stopped rendering, if any.
    pub error: Option<String>,
}

/// The camera pair of a running sim.
pub struct Cameras {
    shared: Arc<Shared>,
    thread: Option<std::thread::JoinHandle<CameraReport>>,
    period_ns: u64,
    next_frame_ns: u64,
    wait_ns: u64,
    /// Largest number of states the recorder may lag in lockstep so frames are never overwritten.
    pub max_recorder_lag_states: u64,
}

/// Rotation matrix (columns = camera x, y, z in the body frame) → quaternion (w, x, y, z).
fn mat_to_quat(m: [[f64; 3]; 3]) -> [f64; 4] {
    // m[r][c]
    let tr = m[0][0] + m[1][1] + m[2][2];
    let q = if tr > 0.0 {
        let s = (tr + 1.0).sqrt() * 2.0;
        [0.25 * s, (m[2][1] - m[1][2]) / s, (m[0][2] - m[2][0]) / s, (m[1][0] - m[0][1]) / s]
    } else if m[0][0] > m[1][1] && m[0][0] > m[2][2] {
        let s = (1.0 + m[0][0] - m[1][1] - m[2][2]).sqrt() * 2.0;
        [(m[2][1] - m[1][2]) / s, 0.25 * s, (m[0][1] + m[1][0]) / s, (m[0][2] + m[2][0]) / s]
    } else if m[1][1] > m[2][2] {
        let s = (1.0 + m[1][1] - m[0][0] - m[2][2]).sqrt() * 2.0;
        [(m[0][2] - m[2][0]) / s, (m[0][1] + m[1][0]) / s, 0.25 * s, (m[1][2] + m[2][1]) / s]
    } else {
        let s = (1.0 + m[2][2] - m[0][0] - m[1][1]).sqrt() * 2.0;
        [(m[1][0] - m[0][1]) / s, (m[0][2] + m[2][0]) / s, (m[1][2] + m[2][1]) / s, 0.25 * s]
    };
    let n = q.iter().map(|x| x * x).sum::<f64>().sqrt();
    [q[0] / n, q[1] / n, q[2] / n, q[3] / n]
}

/// Orientation of a camera looking along the body's +x, pitched down by `pitch_down_deg`, image
/// right = body −y (MuJoCo cameras look along their −z with +y up).
pub fn camera_quat(pitch_down_deg: f64) -> [f64; 4] {
    let (s, c) = pitch_down_deg.to_radians().sin_cos();
    let x = [0.0, -1.0, 0.0];
    let y = [s, 0.0, c];
    let z = [-c, 0.0, s];
    mat_to_quat([[x[0], y[0], z[0]], [x[1], y[1], z[1]], [x[2], y[2], z[2]]])
}

/// Counts of what [`render_model`] changed.
#[derive(Debug, Default, Clone, Copy)]
pub struct RenderModelInfo {
    /// Meshes replaced by decimated copies.
    pub decimated: u32,
    /// Meshes left at full resolution.
    pub full_res: u32,
    /// Duplicate visual geoms hidden.
    pub duplicates_hidden: u32,
    /// Model ids of the two cameras.
    pub cam_ids: [usize; 2],
}

/// Geom group the render model moves duplicate visual geoms to (not drawn: MuJoCo draws groups 0–2).
pub const HIDDEN_GROUP: i32 = 5;

/// What makes two visual geoms duplicates: mesh name, position (m), orientation quaternion (w, x, y, z), material, group.
type GeomKey = (String, [f64; 3], [f64; 4], String, i32);

/// Builds the render-only model: decimated meshes, duplicates hidden, the two cameras added.
pub fn render_model(mjcf: &Path, c: &CamerasConfig) -> anyhow::Result<(MjModel, RenderModelInfo)> {
    let mut spec = MjSpec::from_xml(mjcf).map_err(|e| anyhow::anyhow!("cameras: MuJoCo could not parse {}: {e}", mjcf.display()))?;
    let mut info = RenderModelInfo::default();
    if c.decimated_meshes {
        let dir = std::fs::canonicalize(&c.render_meshes_dir).map_err(|e| {
            anyhow::anyhow!(
                "cameras: no decimated render meshes in {} ({e}): run scripts/setup, or set cameras.decimated_meshes=false (full-resolution meshes cost several hundred ms per frame on a CPU)",
                c.render_meshes_dir.display()
            )
        })?;
        for mesh in spec.mesh_iter_mut() {
            let file = mesh.file().to_string();
            let Some(name) = Path::new(&file).file_name() else { continue };
            let dst = dir.join(name);
            if dst.exists() {
                mesh.set_file(&dst.to_string_lossy());
                info.decimated += 1;
            } else {
                info.full_res += 1;
            }
        }
        if info.decimated == 0 && info.full_res > 0 {
            anyhow::bail!(
                "cameras: {} holds none of the model's {} mesh files: run scripts/setup (it decimates the robot's meshes there), or set cameras.render_meshes_dir",
                dir.display(),
                info.full_res
            );
        }
    }
    // Hide exact duplicates (same mesh, pose, material, group) among the last few geoms seen.
    let mut recent: Vec<GeomKey> = Vec::new();
    for g in spec.geom_iter_mut() {
        let key = (g.meshname().to_string(), *g.pos(), *g.quat(), g.material().to_string(), g.group());
        if key.0.is_empty() || key.4 >= 3 {
            continue;
        }
        if recent.contains(&key) {
            g.set_group(HIDDEN_GROUP);
            info.duplicates_hidden += 1;
        } else {
            recent.push(key);
            if recent.len() > 4 {
                recent.remove(0);
            }
        }
    }
    let quat = camera_quat(c.pitch_down_deg);
    // No names: the render model without head cameras (the chase-camera video, `crate::video`).
    if !c.names.is_empty() {
        let body = spec
            .body_mut(&c.mount_body)
            .ok_or_else(|| anyhow::anyhow!("cameras: the model {} has no body '{}' (cameras.mount_body)", mjcf.display(), c.mount_body))?;
        for (i, name) in c.names.iter().enumerate() {
            let side = if i == 0 { 0.5 } else { -0.5 };
            let cam = body.add_camera();
            cam.set_name(name).map_err(|e| anyhow::anyhow!("cameras: camera name '{name}': {e}"))?;
            *cam.pos_mut() = [c.pos_in_body_m[0], c.pos_in_body_m[1] + side * c.baseline_m, c.pos_in_body_m[2]];
            *cam.quat_mut() = quat;
            cam.set_fovy(c.fovy_deg);
        }
    }
    let mut model = spec.compile().map_err(|e| anyhow::anyhow!("cameras: the render model of {} does not compile: {e}", mjcf.display()))?;
    for (i, name) in c.names.iter().enumerate() {
        info.cam_ids[i] = model
            .name_to_id(MjtObjBase::mjOBJ_CAMERA, name)
            .ok_or_else(|| anyhow::anyhow!("cameras: camera '{name}' missing after compile"))?;
    }
    {
        let vis = model.vis_mut();
        vis.global.offwidth = vis.global.offwidth.max(c.width_px as i32);
        vis.global.offheight = vis.global.offheight.max(c.height_px as i32);
        vis.quality.offsamples = c.msaa_samples as i32;
    }
    Ok((model, info))
}

/// Triangles of the meshes of drawn geoms (groups 0–2).
pub fn drawn_triangles(m: &MjModel) -> u64 {
    let ngeom = m.ffi().ngeom as usize;
    let (gtype, gdata, ggroup, facenum) = (m.geom_type(), m.geom_dataid(), m.geom_group(), m.mesh_facenum());
    (0..ngeom)
        .filter(|&g| gtype[g] as i32 == MjtGeom::mjGEOM_MESH as i32 && ggroup[g] < 3 && gdata[g] >= 0)
        .map(|g| facenum[gdata[g] as usize] as u64)
        .sum()
}

pub(crate) struct Gl {
    _surface: glutin::api::egl::surface::Surface<glutin::surface::PbufferSurface>,
    _context: glutin::api::egl::context::PossiblyCurrentContext,
}

/// An offscreen OpenGL context through EGL on the first device that yields one (Mesa's software
/// device on a machine without a GPU), current on the calling thread.
pub(crate) fn egl_context() -> anyhow::Result<Gl> {
    use glutin::api::egl::{device::Device, display::Display};
    use glutin::config::{ConfigSurfaceTypes, ConfigTemplateBuilder};
    use glutin::context::{ContextApi, ContextAttributesBuilder, GlProfile, Version};
    use glutin::prelude::*;
    use glutin::surface::{PbufferSurface, SurfaceAttributesBuilder};
    let hint = "install libegl1 libegl-mesa0 libgl1-mesa-dri (scripts/setup does), or remove [cameras] / set cameras.enabled=false";
    let devices = Device::query_devices().map_err(|e| anyhow::anyhow!("EGL not available ({e}): {hint}"))?;
    let mut errors = Vec::new();
    for device in devices {
        let r = (|| -> Result<Gl, glutin::error::Error> {
            // SAFETY: `device` comes from query_devices.
            let display = unsafe { Display::with_device(&device, None)? };
            let template = ConfigTemplateBuilder::new()
                .with_surface_type(ConfigSurfaceTypes::PBUFFER)
                .with_alpha_size(0)
                .with_depth_size(24)
                .with_stencil_size(8)
                .build();
            // SAFETY: a valid display and template.
            let config = unsafe { display.find_configs(template)?.next() }
                .ok_or(glutin::error::ErrorKind::NotSupported("no EGL config with a pbuffer"))?;
            let attrs = ContextAttributesBuilder::new()
                .with_profile(GlProfile::Compatibility)
                .with_context_api(ContextApi::OpenGl(Some(Version::new(2, 0))))
                .build(None);
            // SAFETY: display and config are valid.
            let ctx = unsafe { display.create_context(&config, &attrs)? };
            let one = std::num::NonZeroU32::new(16).expect("16");
            // The pbuffer only makes the context current: MuJoCo renders into its own offscreen FBO.
            let sattrs = SurfaceAttributesBuilder::<PbufferSurface>::new().build(one, one);
            // SAFETY: display and config are valid; non-zero size.
            let surface = unsafe { display.create_pbuffer_surface(&config, &sattrs)? };
            let context = ctx.make_current(&surface)?;
            Ok(Gl { _surface: surface, _context: context })
        })();
        match r {
            Ok(gl) => return Ok(gl),
            Err(e) => errors.push(e.to_string()),
        }
    }
    anyhow::bail!(
        "EGL not available: no EGL device opened an OpenGL context ({}): {hint}",
        if errors.is_empty() { "no devices".into() } else { errors.join("; ") }
    )
}

struct Renderer {
    data: MjData<Box<MjModel>>,
    scene: MjvScene,
    ctx: MjrContext,
    opt: MjvOption,
    cams: [MjvCamera; 2],
    vp: MjrRectangle,
    pubs: Vec<FramePub>,
    width: u32,
    height: u32,
    qpos: Vec<f64>,
    _gl: Gl,
}

impl Renderer {
    fn new(
        mjcf: &Path,
        statics: &[crate::scene::StaticPose],
        c: &CamerasConfig,
        run_id: &str,
        epoch: u32,
        node: Option<&rt_common::ipc::RtNode>,
    ) -> anyhow::Result<(Self, RenderModelInfo, u64)> {
        let (mut model, info) = render_model(mjcf, c)?;
        // A scene's static bodies where the seeded randomization put them in the physics model.
        crate::scene::apply_static(&mut model, statics);
        let tris = drawn_triangles(&model);
        let gl = egl_context()?;
        let data = MjData::new(Box::new(model));
        // SAFETY: the EGL context made current above stays current on this thread for the
        // renderer's lifetime (it is dropped after the MuJoCo context: field order).
        let mut ctx = unsafe { MjrContext::new(data.model()) };
        ctx.offscreen();
        if (ctx.ffi().offWidth as i64) < c.width_px as i64 || (ctx.ffi().offHeight as i64) < c.height_px as i64 {
            anyhow::bail!(
                "cameras: the offscreen buffer is {}×{} px, smaller than {}×{}",
                ctx.ffi().offWidth,
                ctx.ffi().offHeight,
                c.width_px,
                c.height_px
            );
        }
        let mut scene = MjvScene::new(data.model(), data.model().ffi().ngeom as usize + 100);
        // SAFETY: plain flag bytes of the scene.
        unsafe {
            let f = &mut scene.ffi_mut().flags;
            f[MjtRndFlag::mjRND_SHADOW as usize] = c.shadows as u8;
            f[MjtRndFlag::mjRND_REFLECTION as usize] = c.reflection as u8;
            f[MjtRndFlag::mjRND_SKYBOX as usize] = c.skybox as u8;
        }
        let bytes = (c.width_px * c.height_px * 3) as usize;
        let mut pubs = Vec::new();
        if let Some(node) = node {
            for id in 0..2u32 {
                pubs.push(rt_common::topics::CAMERA.publisher(node, run_id, id, bytes, epoch)?);
            }
        }
        let nq = data.model().ffi().nq as usize;
        let cams = [MjvCamera::new_fixed(info.cam_ids[0]), MjvCamera::new_fixed(info.cam_ids[1])];
        Ok((
            Self {
                data,
                scene,
                ctx,
                opt: MjvOption::default(),
                cams,
                vp: MjrRectangle::new(0, 0, c.width_px as i32, c.height_px as i32),
                pubs,
                width: c.width_px,
                height: c.height_px,
                qpos: vec![0.0; nq],
                _gl: gl,
            },
            info,
            tris,
        ))
    }

    /// Positions from the snapshot → kinematics (the only state drawing needs).
    fn set_state(&mut self) {
        self.data.qpos_mut().copy_from_slice(&self.qpos);
        self.data.kinematics();
        self.data.camlight();
    }

    /// Draws camera `i` into the offscreen buffer.
    fn draw(&mut self, i: usize) {
        self.scene.update(&mut self.data, &self.opt, &MjvPerturb::default(), &mut self.cams[i]);
        self.scene.render(&self.vp, &self.ctx);
    }

    /// Renders camera `i` into a loan of its publisher and sends it. Returns the frame's ms.
    fn frame(&mut self, i: usize, sim_ns: u64, state_seq: u64, snap_wall_ns: u64) -> anyhow::Result<f64> {
        let t0 = monotonic_ns();
        self.draw(i);
        let mut hdr = FrameHeader::raw(i as u32, self.width, self.height, encoding::RGB8);
        hdr.header.sim_time_ns = sim_ns;
        hdr.header.source_seq = state_seq;
        hdr.header.source_wall_ns = snap_wall_ns;
        let (vp, stride) = (self.vp, (self.width * 3) as usize);
        let ctx = &self.ctx;
        // SAFETY: mjr_readPixels writes width × height × 3 bytes (= data_bytes) through the loan's
        // pointer (no reference to uninitialised bytes is made before that).
        let r = unsafe {
            self.pubs[i].send_uninit(hdr, |buf, h| {
                if buf.len() < stride * vp.height as usize {
                    return Err(anyhow::anyhow!("loan of {} bytes is smaller than the frame", buf.len()));
                }
                mujoco_c::mjr_readPixels(buf.as_mut_ptr().cast::<u8>(), std::ptr::null_mut(), vp, ctx.ffi());
                let px = std::slice::from_raw_parts_mut(buf.as_mut_ptr().cast::<u8>(), buf.len());
                flip_rows(px, stride);
                h.header.wall_time_ns = monotonic_ns();
                Ok(())
            })
        };
        r??;
        Ok((monotonic_ns() - t0) as f64 * 1e-6)
    }
}

/// Renders both cameras of `p` at the state `qpos` (None: the pipeline's initial state) into
/// RGB8 images, top row first (for `rt-camera-snapshot` and tests). Returns the images and the
/// mean render time per camera, ms.
pub fn snapshot(p: &Pipeline, qpos: Option<&[f64]>, repeats: u32) -> anyhow::Result<(Vec<Vec<u8>>, f64, CameraReport)> {
    let c = p.cameras.clone().ok_or_else(|| anyhow::anyhow!("pipeline '{}' has no [cameras] section", p.name))?;
    let core = SimCore::from_pipeline(p)?;
    let robot = p.robot()?;
    let statics = core.scene.as_ref().map(|s| s.statics.clone()).unwrap_or_default();
    let (mut r, info, tris) = Renderer::new(&SimCore::model_mjcf(p, &robot)?, &statics, &c, "snapshot", 1, None)?;
    match qpos {
        Some(q) => r.qpos.copy_from_slice(q),
        None => r.qpos.copy_from_slice(core.data.qpos()),
    }
    r.set_state();
    let stride = (c.width_px * 3) as usize;
    let mut out = vec![vec![0u8; stride * c.height_px as usize]; 2];
    r.draw(0);
    let t0 = monotonic_ns();
    for _ in 0..repeats.max(1) {
        for (i, img) in out.iter_mut().enumerate() {
            r.draw(i);
            r.ctx.read_pixels(Some(img.as_mut_slice()), None, &r.vp).map_err(|e| anyhow::anyhow!("read_pixels: {e:?}"))?;
            flip_rows(img, stride);
        }
    }
    let ms = (monotonic_ns() - t0) as f64 * 1e-6 / (2 * repeats.max(1)) as f64;
    let rep = CameraReport {
        render_triangles: tris,
        decimated_meshes: info.decimated,
        full_res_meshes: info.full_res,
        duplicate_geoms_hidden: info.duplicates_hidden,
        ..Default::default()
    };
    Ok((out, ms, rep))
}

/// Flips an image upside down in place (OpenGL's rows are bottom-up).
pub fn flip_rows(px: &mut [u8], stride: usize) {
    let h = px.len() / stride;
    for r in 0..h / 2 {
        let (top, bottom) = px.split_at_mut((h - 1 - r) * stride);
        top[r * stride..(r + 1) * stride].swap_with_slice(&mut bottom[..stride]);
    }
}

pub(crate) fn ms_hist() -> hdrhistogram::Histogram<u64> {
    hdrhistogram::Histogram::new_with_bounds(1, 60_000_000, 3).expect("bounds")
}

pub(crate) fn q_ms(h: &hdrhistogram::Histogram<u64>, q: f64) -> f64 {
    if h.is_empty() {
        0.0
    } else {
        h.value_at_quantile(q) as f64 * 1e-3
    }
}

impl Cameras {
    /// Builds the render model, the EGL context and the frame publishers on a new thread (normal
    /// priority) and waits until it is ready, so a missing EGL or mesh folder fails the sim's start.
    pub fn start(p: &Pipeline, core: &SimCore, run_id: &str, epoch: u32) -> anyhow::Result<Option<Self>> {
        let Some(c) = p.cameras.clone().filter(|c| c.enabled) else { return Ok(None) };
        let robot = p.robot()?;
        let mjcf: PathBuf = SimCore::model_mjcf(p, &robot)?;
        let statics = core.scene.as_ref().map(|s| s.statics.clone()).unwrap_or_default();
        let lockstep = p.mode == rt_common::config::Mode::Lockstep;
        let nq = core.data.qpos().len();
        let shared = Arc::new(Shared { snap: Snapshot::new(nq), gate: Default::default() });
        let (ready_tx, ready_rx) = std::sync::mpsc::sync_channel::<Result<(), String>>(1);
        let sh = shared.clone();
        let job = RenderJob { c: c.clone(), mjcf, statics, run_id: run_id.to_string(), epoch, lockstep, nq };
        let thread = std::thread::Builder::new()
            .name("sim-cameras".into())
            .spawn(move || render_thread(sh, job, ready_tx))
            .map_err(|e| anyhow::anyhow!("cameras: cannot spawn the render thread: {e}"))?;
        match ready_rx.recv() {
            Ok(Ok(())) => {}
            Ok(Err(e)) => {
                let _ = thread.join();
                anyhow::bail!("{e}");
            }
            Err(_) => {
                let r = thread.join();
                anyhow::bail!("cameras: the render thread ended during start-up ({})", if r.is_err() { "panicked" } else { "no reason" });
            }
        }
        let period_ns = (1e9 / c.rate_hz).round() as u64;
        let spf = (period_ns as f64 / (p.sim().timestep_s * 1e9)).floor().max(1.0) as u64;
        Ok(Some(Self {
            shared,
            thread: Some(thread),
            period_ns,
            next_frame_ns: 0,
            wait_ns: 0,
            max_recorder_lag_states: (rt_common::ipc::Qos::FRAMES.max_buffer as u64 - 3) * spf,
        }))
    }

    /// Realtime: the newest state for the render thread (every physics step; wait-free).
    #[inline]
    pub fn offer(&self, core: &SimCore, state_seq: u64) {
        let d = &core.data;
        self.shared.snap.write((d.ffi().time * 1e9).round() as u64, state_seq, d.qpos());
    }

    /// Lockstep: called with every state; at the first state at or after each frame time it waits
    /// until the previous frame's state was taken, then hands this one over.
    pub fn lockstep_state(&mut self, core: &SimCore, state_seq: u64) {
        let t_ns = (core.data.ffi().time * 1e9).round() as u64;
        if t_ns + self.period_ns <= self.next_frame_ns {
            // The sim was reset: time went back.
            self.next_frame_ns = t_ns;
        }
        if t_ns + 500 < self.next_frame_ns || self.shared.gate.failed.load(Ordering::Relaxed) {
            return;
        }
        while self.next_frame_ns <= t_ns + 500 {
            self.next_frame_ns += self.period_ns;
        }
        let Some(req) = self.shared.gate.wait_for_taken(&mut self.wait_ns) else { return };
        self.offer(core, state_seq);
        self.shared.gate.request(req);
    }

    /// Lockstep: waits until every requested frame is published (before the END state).
    pub fn drain(&mut self) {
        self.shared.gate.drain(&mut self.wait_ns);
    }

    /// Stops the render thread and returns its report.
    pub fn finish(mut self) -> CameraReport {
        self.shared.gate.stop.store(true, Ordering::Release);
        let mut r = self
            .thread
            .take()
            .and_then(|t| t.join().ok())
            .unwrap_or_else(|| CameraReport { error: Some("render thread panicked".into()), ..Default::default() });
        r.physics_wait_s = self.wait_ns as f64 * 1e-9;
        r
    }
}

/// What the render thread needs from the sim's start-up (moved into the thread).
struct RenderJob {
    c: CamerasConfig,
    mjcf: PathBuf,
    statics: Vec<crate::scene::StaticPose>,
    run_id: String,
    epoch: u32,
    lockstep: bool,
    /// Physics model's nq (the render model must match it).
    nq: usize,
}

/// Frame-time figures of the render loops.
struct RenderFigures {
    h_frame: hdrhistogram::Histogram<u64>,
    h_pair: hdrhistogram::Histogram<u64>,
}

/// The render thread: set up (reporting success or the reason on `ready`), then render until told to stop.
fn render_thread(sh: Arc<Shared>, job: RenderJob, ready: std::sync::mpsc::SyncSender<Result<(), String>>) -> CameraReport {
    // Normal priority whatever the spawning thread had (physics runs SCHED_FIFO).
    rt_common::time::sched_other();
    let t0 = monotonic_ns();
    let c = &job.c;
    let mut rep = CameraReport {
        names: c.names.clone(),
        width_px: c.width_px,
        height_px: c.height_px,
        rate_hz_target: c.rate_hz,
        frames: vec![0, 0],
        sched: "other".into(),
        ..Default::default()
    };
    // The node outlives the renderer (its frame publishers are ports of it).
    let node = match rt_common::ipc::node(&job.run_id, "sim_cameras") {
        Ok(n) => n,
        Err(e) => {
            let _ = ready.send(Err(format!("cameras: {e}")));
            return rep;
        }
    };
    let mut r = match init_renderer(&job, &node, &mut rep, t0) {
        Ok(r) => r,
        Err(e) => {
            let _ = ready.send(Err(e));
            return rep;
        }
    };
    let _ = ready.send(Ok(()));
    let mut fig = RenderFigures { h_frame: ms_hist(), h_pair: ms_hist() };
    if job.lockstep {
        render_lockstep(&sh, &mut r, &mut rep, &mut fig);
    } else {
        render_realtime(&sh, &mut r, &mut rep, &mut fig, (1e9 / c.rate_hz).round() as u64);
    }
    rep.render_ms_p50 = q_ms(&fig.h_frame, 0.5);
    rep.render_ms_p99 = q_ms(&fig.h_frame, 0.99);
    rep.render_ms_max = if fig.h_frame.is_empty() { 0.0 } else { fig.h_frame.max() as f64 * 1e-3 };
    rep.pair_ms_p50 = q_ms(&fig.h_pair, 0.5);
    rep.pair_ms_p99 = q_ms(&fig.h_pair, 0.99);
    rep
}

/// Builds the renderer (render model, GL context, publishers), checks it against physics, and warms it up
/// (one frame of each camera: shader compilation, texture upload, outside the figures). `init_s` counts from
/// `t0_ns`, the thread's start.
fn init_renderer(job: &RenderJob, node: &rt_common::ipc::RtNode, rep: &mut CameraReport, t0_ns: u64) -> Result<Renderer, String> {
    let c = &job.c;
    let (mut r, info, tris) =
        Renderer::new(&job.mjcf, &job.statics, c, &job.run_id, job.epoch, Some(node)).map_err(|e| format!("{e:#}"))?;
    if r.qpos.len() != job.nq {
        return Err(format!("cameras: the render model has nq {} but physics has {}", r.qpos.len(), job.nq));
    }
    rep.render_triangles = tris;
    rep.decimated_meshes = info.decimated;
    rep.full_res_meshes = info.full_res;
    rep.duplicate_geoms_hidden = info.duplicates_hidden;
    r.data.forward();
    for i in 0..2 {
        r.draw(i);
    }
    rep.init_s = (monotonic_ns() - t0_ns) as f64 * 1e-9;
    eprintln!(
        "sim: cameras {}×{} px at {} Hz on '{}': {} meshes decimated, {} at full resolution, {} duplicate geoms hidden, {} triangles drawn; ready in {:.2} s",
        c.width_px, c.height_px, c.rate_hz, c.mount_body, info.decimated, info.full_res, info.duplicates_hidden, tris, rep.init_s
    );
    Ok(r)
}

/// Renders and sends both cameras of the state in `r.qpos`; false (and the report's error set, the shared
/// `failed` flag raised) when a frame failed.
fn render_pair(sh: &Shared, r: &mut Renderer, rep: &mut CameraReport, fig: &mut RenderFigures, stamp: (u64, u64, u64)) -> bool {
    let (sim_ns, state_seq, wall) = stamp;
    for i in 0..2 {
        match r.frame(i, sim_ns, state_seq, wall) {
            Ok(ms) => {
                let _ = fig.h_frame.record((ms * 1e3).max(1.0) as u64);
                rep.frames[i] += 1;
            }
            Err(e) => {
                eprintln!("sim: cameras stopped: {e:#}");
                rep.error = Some(format!("{e:#}"));
                sh.gate.failed.store(true, Ordering::Release);
                return false;
            }
        }
    }
    true
}

/// Lockstep: one frame pair per state the physics thread requests, marked taken as soon as its snapshot is
/// copied (physics goes on while it renders) and done once sent.
fn render_lockstep(sh: &Shared, r: &mut Renderer, rep: &mut CameraReport, fig: &mut RenderFigures) {
    let mut b = Backoff::new();
    let mut done = 0u64;
    let mut first_sim = u64::MAX;
    let mut last_sim = 0u64;
    loop {
        if sh.gate.requested.load(Ordering::Acquire) > done {
            b = Backoff::new();
            let Some(stamp) = sh.snap.read(&mut r.qpos) else { continue };
            sh.gate.taken.store(done + 1, Ordering::Release);
            r.set_state();
            let p0 = monotonic_ns();
            let ok = render_pair(sh, r, rep, fig, stamp);
            let _ = fig.h_pair.record(((monotonic_ns() - p0) / 1000).max(1));
            first_sim = first_sim.min(stamp.0);
            last_sim = last_sim.max(stamp.0);
            done += 1;
            sh.gate.done.store(done, Ordering::Release);
            if !ok {
                break;
            }
        } else if sh.gate.stop.load(Ordering::Acquire) {
            break;
        } else {
            b.snooze();
        }
    }
    let frames = rep.frames[0];
    rep.rate_hz = if frames > 1 && last_sim > first_sim { (frames - 1) as f64 / ((last_sim - first_sim) as f64 * 1e-9) } else { 0.0 };
}

/// Realtime: wait for the first state (GO), then render the newest snapshot on absolute deadlines every
/// `period_ns`; a pair that overruns skips slots (counted as dropped).
fn render_realtime(sh: &Shared, r: &mut Renderer, rep: &mut CameraReport, fig: &mut RenderFigures, period_ns: u64) {
    while sh.snap.writes() == 0 && !sh.gate.stop.load(Ordering::Acquire) {
        std::thread::sleep(std::time::Duration::from_millis(1));
    }
    let mut age_sum_ns = 0f64;
    let mut pairs = 0u64;
    let mut first_ns = 0u64;
    let mut last_ns = 0u64;
    let mut clock = Periodic::new(period_ns, monotonic_ns());
    while !sh.gate.stop.load(Ordering::Acquire) {
        let (now, _) = clock.wait();
        if sh.gate.stop.load(Ordering::Acquire) {
            break;
        }
        let Some(stamp) = sh.snap.read(&mut r.qpos) else { continue };
        r.set_state();
        let p0 = monotonic_ns();
        if !render_pair(sh, r, rep, fig, stamp) {
            break;
        }
        let end = monotonic_ns();
        let _ = fig.h_pair.record(((end - p0) / 1000).max(1));
        age_sum_ns += end.saturating_sub(stamp.2) as f64;
        pairs += 1;
        if first_ns == 0 {
            first_ns = now;
        }
        last_ns = now;
        if end > clock.next_ns {
            rep.frames_late += 1;
        }
    }
    let frames = rep.frames[0];
    rep.rate_hz = if frames > 1 && last_ns > first_ns { (frames - 1) as f64 / ((last_ns - first_ns) as f64 * 1e-9) } else { 0.0 };
    let slots = if last_ns > first_ns { (last_ns - first_ns) / period_ns + 1 } else { frames };
    rep.frames_dropped = slots.saturating_sub(frames);
    rep.state_age_ms_mean = if pairs > 0 { age_sum_ns / pairs as f64 * 1e-6 } else { 0.0 };
}

impl Drop for Cameras {
    fn drop(&mut self) {
        self.shared.gate.stop.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn camera_looks_along_x_pitched_down() {
        // The camera's −z axis (view direction) in the body frame.
        let q = camera_quat(30.0);
        let (w, x, y, z) = (q[0], q[1], q[2], q[3]);
        // Third column of R(q), negated.
        let fwd = [-(2.0 * (x * z + w * y)), -(2.0 * (y * z - w * x)), -(1.0 - 2.0 * (x * x + y * y))];
        let (s, c) = 30f64.to_radians().sin_cos();
        assert!((fwd[0] - c).abs() < 1e-9 && fwd[1].abs() < 1e-9 && (fwd[2] + s).abs() < 1e-9, "{fwd:?}");
    }

    #[test]
    fn flip_rows_in_place() {
        let mut px: Vec<u8> = (0..12).collect();
        flip_rows(&mut px, 4);
        assert_eq!(px, vec![8, 9, 10, 11, 4, 5, 6, 7, 0, 1, 2, 3]);
    }

    #[test]
    fn snapshot_reads_what_was_written() {
        let s = Snapshot::new(3);
        let mut q = [0.0; 3];
        assert!(s.read(&mut q).is_none());
        s.write(5, 7, &[1.0, 2.0, 3.0]);
        let (t, n, _) = s.read(&mut q).unwrap();
        assert_eq!((t, n, q), (5, 7, [1.0, 2.0, 3.0]));
    }
}
