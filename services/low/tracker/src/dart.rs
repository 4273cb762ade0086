//! DART-style noise injection for demonstrations (`[tracker.dart]`, see
//! [`rt_low_config::DartConfig`]): for short stretches the tracker executes a perturbed velocity
//! command and q_ref of the external joints, while the skill layer's clean output is what the
//! recorder keeps as the label. Plain code: the schedule depends on the seed and sim time only.

use rt_low_config::DartConfig;
use shared_types::{MotionGoal, MAX_JOINTS};

/// A small deterministic generator (splitmix64) with normal draws (Box–Muller).
#[derive(Debug, Clone)]
struct Rng(u64);

impl Rng {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in (0, 1).
    fn uniform(&mut self) -> f64 {
        ((self.next_u64() >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }
    fn normal(&mut self) -> f64 {
        let (u1, u2) = (self.uniform(), self.uniform());
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
}

/// One stretch: when it starts and the offsets it applies at full weight.
#[derive(Debug, Clone)]
struct Stretch {
    start_s: f64,
    command: [f64; 3],
    q_rad: [f64; MAX_JOINTS],
}

/// The noise schedule and what it did.
#[derive(Debug, Clone)]
pub struct Dart {
    cfg: DartConfig,
    rng: Rng,
    next_start_s: f64,
    current: Option<Stretch>,
    last_t_s: f64,
    /// Stretches started.
    pub stretches: u64,
    /// Policy ticks whose command or q_ref was perturbed.
    pub perturbed_ticks: u64,
}

impl Dart {
    /// The schedule of `cfg` from sim time 0.
    pub fn new(cfg: DartConfig) -> Self {
        let mut d =
            Self { rng: Rng(cfg.seed ^ 0xDA27), cfg, next_start_s: 0.0, current: None, last_t_s: 0.0, stretches: 0, perturbed_ticks: 0 };
        d.restart();
        d
    }

    fn restart(&mut self) {
        self.rng = Rng(self.cfg.seed ^ 0xDA27);
        self.current = None;
        self.next_start_s = self.cfg.every_s * (0.5 + self.rng.uniform());
    }

    /// The weight at `t_s` (0 outside a stretch, sin² inside), starting stretches that are due.
    fn weight(&mut self, t_s: f64) -> f64 {
        if t_s < self.last_t_s {
            self.restart(); // the sim was reset
        }
        self.last_t_s = t_s;
        if self.current.as_ref().is_some_and(|c| t_s >= c.start_s + self.cfg.duration_s) {
            self.current = None;
        }
        if self.current.is_none() && t_s >= self.next_start_s {
            let std = self.cfg.command_std;
            let command = [self.rng.normal() * std[0], self.rng.normal() * std[1], self.rng.normal() * std[2]];
            let mut q_rad = [0.0; MAX_JOINTS];
            for q in q_rad.iter_mut() {
                *q = self.rng.normal() * self.cfg.q_std_rad;
            }
            self.current = Some(Stretch { start_s: t_s, command, q_rad });
            self.stretches += 1;
            self.next_start_s = t_s + self.cfg.every_s * (0.5 + self.rng.uniform());
        }
        self.current.as_ref().map_or(0.0, |c| (std::f64::consts::PI * (t_s - c.start_s) / self.cfg.duration_s).sin().powi(2))
    }

    /// The executed command and goal at policy tick `t_s`: `command` plus the stretch's offset while
    /// it is non-zero (the expert walks or turns), the goal's driven q_ref plus its offsets.
    pub fn perturb(&mut self, t_s: f64, command: [f64; 3], goal: Option<&mut MotionGoal>) -> [f64; 3] {
        let w = self.weight(t_s);
        let Some(c) = self.current.as_ref().filter(|_| w > 0.0) else { return command };
        let mut out = command;
        let mut touched = false;
        if command.iter().any(|v| v.abs() > 1e-9) {
            for (o, d) in out.iter_mut().zip(c.command) {
                *o += w * d;
            }
            touched = true;
        }
        if let Some(g) = goal {
            let n = (g.n_joints as usize).min(MAX_JOINTS);
            for i in 0..n {
                if g.q_ref_mask[i] != 0 {
                    g.q_ref_rad[i] += w * c.q_rad[i];
                    touched = true;
                }
            }
        }
        if touched {
            self.perturbed_ticks += 1;
        }
        out
    }

    /// The report's `dart` entry.
    pub fn report(&self) -> serde_json::Value {
        serde_json::json!({"seed": self.cfg.seed, "stretches": self.stretches, "perturbed_ticks": self.perturbed_ticks})
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared_types::Payload;

    fn goal() -> MotionGoal {
        let mut g = MotionGoal::zeroed();
        g.n_joints = 29;
        g.q_ref_mask[15] = 1;
        g.q_ref_rad[15] = 0.3;
        g
    }

    /// 20 s of 50 Hz ticks: (executed command, q_ref of joint 15, q_ref of the unmasked joint 3).
    fn run(seed: u64, command: [f64; 3]) -> (Dart, Vec<([f64; 3], f64, f64)>) {
        let mut d = Dart::new(DartConfig { seed, ..Default::default() });
        let mut v = Vec::new();
        for k in 0..1000 {
            let mut g = goal();
            let c = d.perturb(k as f64 * 0.02, command, Some(&mut g));
            v.push((c, g.q_ref_rad[15], g.q_ref_rad[3]));
        }
        (d, v)
    }

    #[test]
    fn stretches_perturb_for_their_duration_with_the_configured_size_and_repeat_per_seed() {
        let (d, v) = run(7, [0.3, 0.0, 0.0]);
        // About one stretch per 2.5 s.
        assert!((5..=12).contains(&d.stretches), "{}", d.stretches);
        let perturbed = v.iter().filter(|(c, _, _)| *c != [0.3, 0.0, 0.0]).count();
        // Each 0.6 s stretch perturbs ~30 ticks (the two ends at weight 0).
        assert!(perturbed as u64 >= 25 * d.stretches && perturbed as u64 <= 30 * d.stretches, "{perturbed} ticks");
        let max_dv = v.iter().map(|(c, _, _)| (c[0] - 0.3).abs()).fold(0.0, f64::max);
        assert!(max_dv > 0.02 && max_dv < 0.5, "{max_dv}");
        // Masked joints only.
        assert!(v.iter().all(|(_, _, q3)| *q3 == 0.0));
        assert!(v.iter().any(|(_, q15, _)| (q15 - 0.3).abs() > 0.01));
        // Same seed, same noise; another seed, other noise.
        assert_eq!(run(7, [0.3, 0.0, 0.0]).1, v);
        assert_ne!(run(8, [0.3, 0.0, 0.0]).1, v);
    }

    #[test]
    fn a_standing_expert_gets_no_command_noise_and_a_reset_restarts_the_schedule() {
        let (_, v) = run(7, [0.0; 3]);
        assert!(v.iter().all(|(c, _, _)| *c == [0.0; 3]));
        let mut d = Dart::new(DartConfig { seed: 3, ..Default::default() });
        let a: Vec<f64> = (0..300).map(|k| d.perturb(k as f64 * 0.02, [0.2, 0.0, 0.0], None)[0]).collect();
        let b: Vec<f64> = (0..300).map(|k| d.perturb(k as f64 * 0.02, [0.2, 0.0, 0.0], None)[0]).collect();
        assert_eq!(a, b, "time went back: the same schedule again");
    }
}
