//! Chunk execution: turns action chunks (50 steps at 25 Hz, each made from the observation of the
//! step it was queried at) into one q_ref per output step. Pure logic, no I/O, no allocation after
//! construction: the 25 Hz loop calls [`Executor::output`] every step and [`Executor::push`] when the
//! inference thread hands over a chunk.
//!
//! Steps are absolute output-step indices (step k is at k × 40 ms). A chunk queried at step q holds
//! the actions for steps q, q+1, …, q+L−1; when it arrives late (inference slower than a step), its
//! first entries are simply in the past and are skipped, so the chunk stays aligned in time.
//!
//! Modes ([`ChunkMode`]):
//! - `open_loop` (the seed paper): play a chunk to its end, then the next one (from the entry for the
//!   current step). The jump at the boundary is the "positional reset" the paper reports.
//! - `temporal_ensemble` (ACT): for each step, the weighted mean of every stored prediction for it,
//!   weights exp(−k·i), i = 0 the oldest. With slow inference there are simply fewer predictions.
//! - `blend`: each new chunk takes over at once, but the difference between what was being output
//!   and the new chunk at that step fades out linearly over `blend_steps` (a crossfade from the old
//!   trajectory to the new one; a chunk arriving mid-fade starts from the blended output, so there
//!   is never a step).
//!
//! Skill switches ([`Executor::switch_skill`]) drop the old skill's chunks, hold the current q_ref
//! until the new skill's first chunk arrives, then fade from the held q_ref over
//! `switch_blend_steps` in every mode.

pub use rt_mid_config::ChunkMode;

/// Executor settings.
#[derive(Debug, Clone, Copy)]
pub struct ExecConfig {
    /// Mode.
    pub mode: ChunkMode,
    /// Steps per chunk.
    pub chunk_len: usize,
    /// Values per step (action dims).
    pub dim: usize,
    /// Temporal-ensemble weight decay.
    pub ensemble_k: f64,
    /// Blend length, steps.
    pub blend_steps: u32,
    /// Skill-switch fade, steps.
    pub switch_blend_steps: u32,
}

/// Where an output came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Source {
    /// No chunk yet: the hold pose (start pose or the q_ref at a skill switch).
    #[default]
    Hold,
    /// From a chunk (or the ensemble of `n` chunks).
    Chunk {
        /// Predictions averaged (1 outside `temporal_ensemble`).
        n: u32,
    },
    /// Every chunk ran out (inference slower than a whole chunk): the last entry holds.
    Starved,
}

struct Slot {
    query_step: u64,
    data: Vec<f64>,
    used: bool,
}

/// The executor. See the module docs.
pub struct Executor {
    cfg: ExecConfig,
    /// Ring of stored chunks, oldest first (`temporal_ensemble` keeps up to `chunk_len`, the others 2).
    slots: Vec<Slot>,
    /// Live slots, oldest first (indices into `slots`).
    order: Vec<usize>,
    /// open_loop: index into `order` of the chunk being played.
    playing: usize,
    hold: Vec<f64>,
    last: Vec<f64>,
    have_last: bool,
    fade: Vec<f64>,
    fade_start: u64,
    fade_steps: u32,
    pending_switch_fade: bool,
    tmp: Vec<f64>,
}

impl Executor {
    /// An executor holding `hold` (the start pose, action order) until the first chunk.
    pub fn new(cfg: ExecConfig, hold: &[f64]) -> Self {
        assert_eq!(hold.len(), cfg.dim, "hold pose length");
        assert!(cfg.chunk_len > 0 && cfg.dim > 0);
        let cap = match cfg.mode {
            ChunkMode::TemporalEnsemble => cfg.chunk_len + 1,
            _ => 3,
        };
        Self {
            slots: (0..cap).map(|_| Slot { query_step: 0, data: vec![0.0; cfg.chunk_len * cfg.dim], used: false }).collect(),
            order: Vec::with_capacity(cap),
            playing: 0,
            hold: hold.to_vec(),
            last: hold.to_vec(),
            have_last: false,
            fade: vec![0.0; cfg.dim],
            fade_start: 0,
            fade_steps: 0,
            pending_switch_fade: false,
            tmp: vec![0.0; cfg.dim],
            cfg,
        }
    }

    /// Settings.
    pub fn config(&self) -> &ExecConfig {
        &self.cfg
    }

    /// Chunks stored.
    pub fn stored(&self) -> usize {
        self.order.len()
    }

    /// The last output (the hold pose before the first).
    pub fn last(&self) -> &[f64] {
        &self.last
    }

    /// Whether the 25 Hz loop should start a query at `step`, given the expected inference latency in
    /// steps. `temporal_ensemble` and `blend` query as often as inference allows; `open_loop` queries
    /// once per chunk, early enough that the next chunk is in hand when the current one ends.
    pub fn wants_query(&self, step: u64, latency_steps: u64) -> bool {
        match self.cfg.mode {
            ChunkMode::OpenLoop => {
                if self.order.is_empty() {
                    return true;
                }
                // A chunk newer than the one playing is already in hand: no query.
                if self.playing + 1 < self.order.len() {
                    return false;
                }
                let cur = &self.slots[self.order[self.playing]];
                let end = cur.query_step + self.cfg.chunk_len as u64;
                step + latency_steps + 1 >= end
            }
            _ => true,
        }
    }

    /// Stores a chunk queried at `query_step` (`chunk_len × dim` values, step-major) that arrived
    /// before output step `now_step`.
    pub fn push(&mut self, query_step: u64, chunk: &[f64], now_step: u64) {
        assert_eq!(chunk.len(), self.cfg.chunk_len * self.cfg.dim, "chunk size");
        // Output before this chunk (what the fade starts from).
        let before_ok = self.have_last || !self.order.is_empty();
        if before_ok {
            let mut t = std::mem::take(&mut self.tmp);
            self.eval(now_step, &mut t);
            self.tmp = t;
        }
        // Drop chunks that can no longer contribute, then take a free slot (the oldest if full).
        let l = self.cfg.chunk_len as u64;
        match self.cfg.mode {
            ChunkMode::TemporalEnsemble => {
                let mut i = 0;
                while i < self.order.len() {
                    if self.slots[self.order[i]].query_step + l <= now_step {
                        self.slots[self.order[i]].used = false;
                        self.order.remove(i);
                    } else {
                        i += 1;
                    }
                }
            }
            ChunkMode::OpenLoop => {
                // Keep the one playing (and drop anything queued before this newer chunk).
                while self.order.len() > self.playing + 1 {
                    let k = self.order.pop().expect("non-empty");
                    self.slots[k].used = false;
                }
                while self.playing > 0 {
                    let k = self.order.remove(0);
                    self.slots[k].used = false;
                    self.playing -= 1;
                }
            }
            ChunkMode::Blend => {
                while !self.order.is_empty() {
                    let k = self.order.remove(0);
                    self.slots[k].used = false;
                }
            }
        }
        if self.order.len() == self.slots.len() {
            let k = self.order.remove(0);
            self.slots[k].used = false;
            self.playing = self.playing.saturating_sub(1);
        }
        let free = self.slots.iter().position(|s| !s.used).expect("a free slot");
        let s = &mut self.slots[free];
        s.used = true;
        s.query_step = query_step;
        s.data.copy_from_slice(chunk);
        self.order.push(free);
        if self.cfg.mode == ChunkMode::OpenLoop && self.order.len() == 1 {
            self.playing = 0;
        }
        let fade_steps = if self.pending_switch_fade {
            self.pending_switch_fade = false;
            self.cfg.switch_blend_steps
        } else if self.cfg.mode == ChunkMode::Blend {
            self.cfg.blend_steps
        } else {
            0
        };
        if before_ok && fade_steps > 0 {
            // Offset between the output just before and the new source at `now_step`, faded out.
            let mut base = std::mem::take(&mut self.fade);
            self.fade_steps = 0;
            self.eval_base(now_step, &mut base);
            for (b, t) in base.iter_mut().zip(&self.tmp) {
                *b = *t - *b;
            }
            self.fade = base;
            self.fade_start = now_step;
            self.fade_steps = fade_steps;
        } else if fade_steps == 0 && self.fade_steps > 0 && self.cfg.mode != ChunkMode::Blend {
            // A running switch fade keeps going (ensemble/open-loop chunks don't restart it).
        }
    }

    /// Skill switch at `step`: drop the chunks, hold the current q_ref, fade into the new skill's
    /// first chunk.
    pub fn switch_skill(&mut self, step: u64) {
        if self.have_last {
            // Hold the q_ref being output now.
            self.hold.copy_from_slice(&self.last);
        } else {
            let mut t = std::mem::take(&mut self.tmp);
            self.eval(step, &mut t);
            self.hold.copy_from_slice(&t);
            self.tmp = t;
        }
        for k in self.order.drain(..) {
            self.slots[k].used = false;
        }
        self.playing = 0;
        self.fade_steps = 0;
        self.pending_switch_fade = true;
    }

    /// The source output at `step` without the fade, into `out`.
    fn eval_base(&self, step: u64, out: &mut [f64]) -> Source {
        let l = self.cfg.chunk_len as u64;
        let d = self.cfg.dim;
        if self.order.is_empty() {
            out.copy_from_slice(&self.hold);
            return Source::Hold;
        }
        let entry = |s: &Slot, step: u64| -> (usize, bool) {
            let i = step.saturating_sub(s.query_step);
            if i >= l {
                (l as usize - 1, true)
            } else {
                (i as usize, false)
            }
        };
        match self.cfg.mode {
            ChunkMode::OpenLoop => {
                // Advance to the newest chunk once the one playing has ended (read-only here: the
                // index moves in `output`).
                let mut p = self.playing;
                while p + 1 < self.order.len() && step >= self.slots[self.order[p]].query_step + l {
                    p += 1;
                }
                let s = &self.slots[self.order[p]];
                let (i, past) = entry(s, step);
                out.copy_from_slice(&s.data[i * d..(i + 1) * d]);
                if past {
                    Source::Starved
                } else {
                    Source::Chunk { n: 1 }
                }
            }
            ChunkMode::Blend => {
                let s = &self.slots[*self.order.last().expect("non-empty")];
                let (i, past) = entry(s, step);
                out.copy_from_slice(&s.data[i * d..(i + 1) * d]);
                if past {
                    Source::Starved
                } else {
                    Source::Chunk { n: 1 }
                }
            }
            ChunkMode::TemporalEnsemble => {
                out.iter_mut().for_each(|x| *x = 0.0);
                let mut wsum = 0.0;
                let mut n = 0u32;
                for &k in &self.order {
                    let s = &self.slots[k];
                    if step < s.query_step || step >= s.query_step + l {
                        continue;
                    }
                    let w = (-self.cfg.ensemble_k * n as f64).exp();
                    let i = (step - s.query_step) as usize;
                    for (o, v) in out.iter_mut().zip(&s.data[i * d..(i + 1) * d]) {
                        *o += w * v;
                    }
                    wsum += w;
                    n += 1;
                }
                if n == 0 {
                    // Every prediction for this step is gone: hold the newest chunk's last entry.
                    let s = &self.slots[*self.order.last().expect("non-empty")];
                    let (i, _) = entry(s, step);
                    out.copy_from_slice(&s.data[i * d..(i + 1) * d]);
                    return Source::Starved;
                }
                out.iter_mut().for_each(|x| *x /= wsum);
                Source::Chunk { n }
            }
        }
    }

    /// The output at `step` (source + fade), into `out`, without changing state.
    pub fn eval(&self, step: u64, out: &mut [f64]) -> Source {
        let src = self.eval_base(step, out);
        if self.fade_steps > 0 && step >= self.fade_start {
            let i = (step - self.fade_start) as f64;
            let w = 1.0 - (i / self.fade_steps as f64);
            if w > 0.0 {
                for (o, f) in out.iter_mut().zip(&self.fade) {
                    *o += w * f;
                }
            }
        }
        src
    }

    /// The output for `step` (call once per step, increasing), into `out`.
    pub fn output(&mut self, step: u64, out: &mut [f64]) -> Source {
        if self.cfg.mode == ChunkMode::OpenLoop {
            let l = self.cfg.chunk_len as u64;
            while self.playing + 1 < self.order.len() && step >= self.slots[self.order[self.playing]].query_step + l {
                self.playing += 1;
            }
        }
        let src = self.eval(step, out);
        if self.fade_steps > 0 && step >= self.fade_start + self.fade_steps as u64 {
            self.fade_steps = 0;
        }
        self.last.copy_from_slice(out);
        self.have_last = true;
        src
    }
}

/// A test skill whose consecutive chunks disagree by construction, and the boundary-jump figure
/// measured with it (used by the tests and by `scripts/bench --only hit`).
pub mod testing {
    use super::*;

    /// Output step, s.
    pub const DT_S: f64 = 0.04;

    fn splitmix(mut x: u64) -> u64 {
        x = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
        x = (x ^ (x >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        x = (x ^ (x >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        x ^ (x >> 31)
    }

    /// The smooth part: joint j follows 0.3·sin(2π·0.1·t + j), rad.
    pub fn smooth(t_s: f64, j: usize) -> f64 {
        0.3 * (2.0 * std::f64::consts::PI * 0.1 * t_s + j as f64).sin()
    }

    /// Chunk queried at step `q`: the smooth trajectory plus one seeded random offset per query and
    /// joint, uniform in ±`offset_rad`.
    pub fn synthetic_chunk(seed: u64, q: u64, chunk_len: usize, dim: usize, offset_rad: f64, out: &mut [f64]) {
        for j in 0..dim {
            let r = splitmix(seed ^ splitmix(q.wrapping_mul(1000) + j as u64));
            let off = offset_rad * (2.0 * (r >> 11) as f64 / (1u64 << 53) as f64 - 1.0);
            for i in 0..chunk_len {
                out[i * dim + j] = smooth((q + i as u64) as f64 * DT_S, j) + off;
            }
        }
    }

    /// Figures of one simulated run.
    #[derive(Debug, Clone, Copy, PartialEq)]
    pub struct JumpFigures {
        /// Largest |Δq_ref| between consecutive output steps over all joints, rad.
        pub max_step_jump_rad: f64,
        /// The same for the smooth trajectory alone (the floor any mode has), rad.
        pub smooth_step_rad: f64,
        /// Chunks taken.
        pub chunks: u64,
    }

    /// Plays `steps` output steps with inference taking `latency_steps` steps (slower than one tick
    /// when > 1), the same seeded chunks for every mode.
    pub fn boundary_jump(mode: ChunkMode, latency_steps: u64, steps: u64, seed: u64) -> JumpFigures {
        let (l, d) = (50usize, 7usize);
        let cfg = ExecConfig { mode, chunk_len: l, dim: d, ensemble_k: 0.01, blend_steps: 10, switch_blend_steps: 10 };
        let hold: Vec<f64> = (0..d).map(|j| smooth(0.0, j)).collect();
        let mut e = Executor::new(cfg, &hold);
        let mut buf = vec![0.0; l * d];
        let (mut out, mut prev) = (vec![0.0; d], vec![0.0; d]);
        let mut pending: Option<(u64, u64)> = None;
        let (mut max_jump, mut max_smooth, mut chunks) = (0.0f64, 0.0f64, 0u64);
        for k in 0..steps {
            if let Some((q, done)) = pending {
                if k >= done {
                    synthetic_chunk(seed, q, l, d, 0.1, &mut buf);
                    e.push(q, &buf, k);
                    chunks += 1;
                    pending = None;
                }
            }
            if pending.is_none() && e.wants_query(k, latency_steps) {
                pending = Some((k, k + latency_steps.max(1)));
            }
            e.output(k, &mut out);
            // Skip the start (hold → first chunk) and measure in steady state.
            if k > 2 * l as u64 {
                for j in 0..d {
                    max_jump = max_jump.max((out[j] - prev[j]).abs());
                    max_smooth = max_smooth.max((smooth(k as f64 * DT_S, j) - smooth((k - 1) as f64 * DT_S, j)).abs());
                }
            }
            prev.copy_from_slice(&out);
        }
        JumpFigures { max_step_jump_rad: max_jump, smooth_step_rad: max_smooth, chunks }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg(mode: ChunkMode) -> ExecConfig {
        ExecConfig { mode, chunk_len: 50, dim: 2, ensemble_k: 0.01, blend_steps: 10, switch_blend_steps: 10 }
    }

    /// Chunk queried at `q`: a smooth ramp plus a per-query offset.
    fn chunk(q: u64, offset: f64) -> Vec<f64> {
        (0..50)
            .flat_map(|i| {
                let t = (q + i) as f64 * 0.04;
                [t.sin() + offset, 0.5 * t + offset]
            })
            .collect()
    }

    #[test]
    fn ensemble_and_blend_cut_the_boundary_jump_to_a_fifth_of_open_loop() {
        // Inference 3 steps (120 ms, slower than one 40 ms tick); same seeded chunks for each mode.
        let ol = testing::boundary_jump(ChunkMode::OpenLoop, 3, 3000, 7);
        let te = testing::boundary_jump(ChunkMode::TemporalEnsemble, 3, 3000, 7);
        let bl = testing::boundary_jump(ChunkMode::Blend, 3, 3000, 7);
        eprintln!(
            "boundary jump: open_loop {:.4} rad, temporal_ensemble {:.4}, blend {:.4} (smooth floor {:.4}; chunks {} / {} / {})",
            ol.max_step_jump_rad, te.max_step_jump_rad, bl.max_step_jump_rad, ol.smooth_step_rad, ol.chunks, te.chunks, bl.chunks
        );
        assert!(ol.max_step_jump_rad > 5.0 * ol.smooth_step_rad, "the test skill's chunks must disagree: {ol:?}");
        assert!(te.max_step_jump_rad <= ol.max_step_jump_rad / 5.0, "{te:?} vs {ol:?}");
        assert!(bl.max_step_jump_rad <= ol.max_step_jump_rad / 5.0, "{bl:?} vs {ol:?}");
    }

    #[test]
    fn holds_the_start_pose_until_the_first_chunk() {
        let mut e = Executor::new(cfg(ChunkMode::OpenLoop), &[0.1, 0.2]);
        let mut out = [0.0; 2];
        assert_eq!(e.output(0, &mut out), Source::Hold);
        assert_eq!(out, [0.1, 0.2]);
    }

    #[test]
    fn open_loop_plays_a_chunk_aligned_in_time_then_the_next() {
        let mut e = Executor::new(cfg(ChunkMode::OpenLoop), &[0.0, 0.0]);
        let c0 = chunk(0, 0.0);
        // Arrives at step 3 (inference took 3 steps): step 3 plays entry 3.
        e.push(0, &c0, 3);
        let mut out = [0.0; 2];
        e.output(3, &mut out);
        assert_eq!(out, [c0[6], c0[7]]);
        assert!(!e.wants_query(10, 3));
        assert!(e.wants_query(46, 3));
        let c1 = chunk(46, 1.0);
        e.push(46, &c1, 49);
        e.output(49, &mut out);
        assert_eq!(out, [c0[98], c0[99]], "the old chunk plays to its end");
        e.output(50, &mut out);
        assert_eq!(out, [c1[8], c1[9]], "then the new one from the entry for step 50");
        // Starved: no chunk after the end of c1.
        assert_eq!(e.output(200, &mut out), Source::Starved);
        assert_eq!(out, [c1[98], c1[99]]);
    }

    #[test]
    fn temporal_ensemble_is_the_weighted_mean_oldest_heaviest() {
        let mut e = Executor::new(cfg(ChunkMode::TemporalEnsemble), &[0.0, 0.0]);
        e.push(0, &chunk(0, 0.0), 0);
        e.push(1, &chunk(1, 1.0), 1);
        e.push(2, &chunk(2, 2.0), 2);
        let mut out = [0.0; 2];
        assert_eq!(e.output(2, &mut out), Source::Chunk { n: 3 });
        let w: Vec<f64> = (0..3).map(|i| (-0.01 * i as f64).exp()).collect();
        let t: f64 = 2.0 * 0.04;
        let expect = t.sin() + (w[1] * 1.0 + w[2] * 2.0) / w.iter().sum::<f64>();
        assert!((out[0] - expect).abs() < 1e-12, "{} vs {expect}", out[0]);
    }

    #[test]
    fn blend_fades_the_offset_linearly() {
        let mut e = Executor::new(cfg(ChunkMode::Blend), &[0.0, 0.0]);
        let mut out = [0.0; 2];
        e.push(0, &chunk(0, 0.0), 0);
        for k in 0..5 {
            e.output(k, &mut out);
        }
        e.push(4, &chunk(4, 1.0), 5);
        // At step 5 the output equals what the old chunk gives (the full offset −1 still applied).
        e.output(5, &mut out);
        let t: f64 = 5.0 * 0.04;
        assert!((out[0] - t.sin()).abs() < 1e-12);
        e.output(10, &mut out);
        assert!((out[0] - (t + 0.2).sin() - 0.5).abs() < 1e-12, "half-way at 5 of 10 steps");
        e.output(15, &mut out);
        assert!((out[0] - (15.0_f64 * 0.04).sin() - 1.0).abs() < 1e-12, "faded out");
    }

    #[test]
    fn skill_switch_holds_then_fades_from_the_held_q_ref() {
        let mut e = Executor::new(cfg(ChunkMode::OpenLoop), &[0.0, 0.0]);
        let mut out = [0.0; 2];
        e.push(0, &chunk(0, 0.0), 0);
        e.output(7, &mut out);
        let held = out;
        e.switch_skill(8);
        assert_eq!(e.output(8, &mut out), Source::Hold);
        assert_eq!(out, held);
        e.push(9, &chunk(9, 5.0), 10);
        e.output(10, &mut out);
        assert!((out[0] - held[0]).abs() < 1e-12, "first step after the switch starts at the held q_ref");
        e.output(20, &mut out);
        assert!((out[0] - (20.0_f64 * 0.04).sin() - 5.0).abs() < 1e-12);
    }

    #[test]
    fn no_mode_allocates_or_panics_over_a_long_run_with_late_chunks() {
        for mode in [ChunkMode::OpenLoop, ChunkMode::TemporalEnsemble, ChunkMode::Blend] {
            let mut e = Executor::new(cfg(mode), &[0.0, 0.0]);
            let mut out = [0.0; 2];
            let mut pending: Option<(u64, u64)> = None;
            for k in 0..2000u64 {
                if let Some((q, done)) = pending {
                    if k >= done {
                        e.push(q, &chunk(q, (q % 7) as f64 * 0.1), k);
                        pending = None;
                    }
                }
                if pending.is_none() && e.wants_query(k, 3) {
                    pending = Some((k, k + 3 + k % 2));
                }
                e.output(k, &mut out);
                assert!(out.iter().all(|x| x.is_finite()));
            }
            assert!(e.stored() <= 51);
        }
    }
}
