//! `[hosts]`: a pipeline split over two hosts — the robot computer (sim or bridge, PD, tracker, recorder) and an
//! off-board host (the skill layer). Which services run where, the Zenoh link between the two gateways, and
//! which iceoryx2 services must cross ([`Hosts::crossing`]), derived from who publishes and who subscribes.
//!
//! Two-host runs are realtime: the lockstep gates (recorder ack, task ack, the tracker's wait for each q_ref)
//! do not cross hosts.

use rt_common::config::{ConfigError, Mode};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// One of the two hosts of a split pipeline.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Host {
    /// The robot's computer: the real-time part.
    Robot,
    /// The off-board (GPU) host: the skill layer.
    Offboard,
}

impl Host {
    /// `robot` | `offboard`.
    pub fn as_str(self) -> &'static str {
        match self {
            Host::Robot => "robot",
            Host::Offboard => "offboard",
        }
    }
    /// The other host.
    pub fn peer(self) -> Host {
        match self {
            Host::Robot => Host::Offboard,
            Host::Offboard => Host::Robot,
        }
    }
    /// Parses `robot` | `offboard`.
    pub fn parse(s: &str) -> Result<Host, String> {
        match s {
            "robot" => Ok(Host::Robot),
            "offboard" => Ok(Host::Offboard),
            other => Err(format!("host '{other}' is not one of robot, offboard")),
        }
    }
}

/// Services that may run off the robot (the real-time part never leaves it): the skill layer and the top layer
/// (`top`: planner, monitor and skill selector, in the supervisor of its host).
pub const OFFBOARD_CAPABLE: [&str; 2] = ["hit", "top"];

/// `[hosts]`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Hosts {
    /// Services on the off-board host (of [`OFFBOARD_CAPABLE`]); every other service runs on the robot.
    #[serde(default = "default_offboard")]
    pub offboard: Vec<String>,
    /// Zenoh endpoint the robot's gateway listens on.
    #[serde(default = "default_robot_listen")]
    pub robot_listen: String,
    /// Zenoh endpoint the off-board gateway connects to (the robot's address), retried until it answers.
    #[serde(default = "default_robot_address")]
    pub robot_address: String,
    /// Camera frames on the link: `raw` or `jpeg` (each host's processes always see RGB8).
    #[serde(default = "default_frames")]
    pub frames: String,
    /// JPEG quality, 1–100.
    #[serde(default = "default_quality")]
    pub jpeg_quality: u8,
    /// Heartbeat period of the gateways, ms.
    #[serde(default = "default_heartbeat_ms")]
    pub heartbeat_ms: u64,
    /// The link is down after this long without a message from the peer (receiver's clock), ms.
    #[serde(default = "default_link_timeout_ms")]
    pub link_timeout_ms: u64,
    /// The link's name (Zenoh keys `g1rt/<link>/…`): the same on both hosts. Default: the pipeline's name.
    #[serde(default)]
    pub link: Option<String>,
}

fn default_offboard() -> Vec<String> {
    vec!["hit".into()]
}
fn default_robot_listen() -> String {
    "tcp/0.0.0.0:7447".into()
}
fn default_robot_address() -> String {
    "tcp/127.0.0.1:7447".into()
}
fn default_frames() -> String {
    "jpeg".into()
}
fn default_quality() -> u8 {
    85
}
fn default_heartbeat_ms() -> u64 {
    100
}
fn default_link_timeout_ms() -> u64 {
    300
}

impl Default for Hosts {
    fn default() -> Self {
        Self {
            offboard: default_offboard(),
            robot_listen: default_robot_listen(),
            robot_address: default_robot_address(),
            frames: default_frames(),
            jpeg_quality: default_quality(),
            heartbeat_ms: default_heartbeat_ms(),
            link_timeout_ms: default_link_timeout_ms(),
            link: None,
        }
    }
}

/// Who publishes and who subscribes to each service a gateway can carry (ARCHITECTURE.md's table);
/// `supervisor` is on both hosts. `camera/*` stands for every `camera/<id>`.
const FLOWS: [(&str, &[&str], &[&str]); 15] = [
    ("sim/robot_info", &["sim", "bridge"], &["pd", "tracker", "hit", "recorder", "supervisor"]),
    ("sim/state", &["sim", "bridge"], &["pd", "tracker", "hit", "recorder", "supervisor", "top"]),
    ("sim/objects", &["sim"], &["recorder", "hit", "top"]),
    ("camera/*", &["sim"], &["hit", "recorder", "top"]),
    ("tracker/targets", &["tracker"], &["pd", "recorder"]),
    ("tracker/motion_goal", &["tracker"], &["recorder"]),
    ("pd/status", &["pd"], &["supervisor", "recorder", "tracker"]),
    ("pd/fsm_events", &["pd"], &["supervisor"]),
    ("hit/q_ref", &["hit"], &["tracker", "recorder"]),
    ("hit/gains", &["hit"], &["tracker"]),
    ("pd/command", &["pd"], &["sim", "bridge", "recorder"]),
    ("sim/body_poses", &["sim"], &["recorder"]),
    // The robot's supervisor starts and stops the run: its GO and STOP reach the off-board services. The
    // off-board supervisor's controls (the skill layer's skill) stay on its host.
    ("supervisor/control", &["supervisor@robot"], &["hit"]),
    // The top layer ends the run when the task is done (STOP for the sim).
    ("supervisor/control", &["top"], &["sim", "bridge"]),
    // The skill layer's heartbeats reach the robot's supervisor: a skill layer that comes up (or back) there gets
    // the top layer's active skill.
    ("supervisor/status", &["hit"], &["supervisor"]),
];

/// What one host's gateway sends and takes (topic paths of `rt_common::topics`, `camera/<id>`).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Crossing {
    /// This host → the peer.
    pub out: Vec<String>,
    /// The peer → this host.
    pub inn: Vec<String>,
}

impl Hosts {
    /// The host `service` runs on (`tracker-NAME` like `tracker`).
    pub fn host_of(&self, service: &str) -> Host {
        if self.offboard.iter().any(|s| s == service) {
            Host::Offboard
        } else {
            Host::Robot
        }
    }

    /// The link's name.
    pub fn link_name<'a>(&'a self, pipeline: &'a str) -> &'a str {
        self.link.as_deref().unwrap_or(pipeline)
    }

    /// The services that cross, from `host`'s side, for a pipeline that runs `services`, with `cameras` head
    /// cameras and (`objects`) a scene's object states. A service crosses when its publisher is on one host
    /// and a subscriber on the other; each host has a supervisor when it runs a service.
    pub fn crossing(&self, host: Host, services: &[String], cameras: usize, objects: bool) -> Crossing {
        let offboard_used = services.iter().any(|s| self.host_of(s) == Host::Offboard);
        let at = |s: &str, h: Host| match s {
            "supervisor" => h == Host::Robot || offboard_used,
            "supervisor@robot" => h == Host::Robot,
            _ => services.iter().any(|x| x == s) && self.host_of(s) == h,
        };
        let mut c = Crossing::default();
        for (path, pubs, subs) in FLOWS {
            let paths: Vec<String> = match path {
                "camera/*" => (0..cameras).map(|i| format!("camera/{i}")).collect(),
                "sim/objects" if !objects => vec![],
                _ => vec![path.to_string()],
            };
            for (from, to) in [(host, host.peer()), (host.peer(), host)] {
                if pubs.iter().any(|p| at(p, from)) && subs.iter().any(|s| at(s, to)) {
                    let list = if from == host { &mut c.out } else { &mut c.inn };
                    list.extend(paths.iter().cloned());
                }
            }
        }
        c
    }

    /// Value checks; `mode` is the pipeline's, `has_hit` / `has_task`: it has `[hit]` / `[task]`.
    pub fn validate(&self, path: &Path, mode: Mode, has_hit: bool, has_task: bool) -> Result<(), ConfigError> {
        let bad = |key: &str, message: String| ConfigError::Invalid { path: path.into(), key: format!("hosts.{key}"), message };
        for s in &self.offboard {
            if !OFFBOARD_CAPABLE.contains(&s.as_str()) {
                return Err(bad(
                    "offboard",
                    format!(
                        "'{s}' cannot run off the robot: the real-time part (sim or bridge, pd, tracker) and the recorder stay on it; off-board capable: {}",
                        OFFBOARD_CAPABLE.join(", ")
                    ),
                ));
            }
            if s == "hit" && !has_hit {
                return Err(bad("offboard", "'hit' is off-board but the pipeline has no [hit] skill layer".into()));
            }
            if s == "top" && !has_task {
                return Err(bad("offboard", "'top' is off-board but the pipeline has no [task] top layer".into()));
            }
            if s == "top" && self.host_of("hit") != Host::Offboard {
                return Err(bad(
                    "offboard",
                    "'top' without 'hit': the top layer commands the skill layer on its own host; put both off-board".into(),
                ));
            }
        }
        if self.frames != "raw" && self.frames != "jpeg" {
            return Err(bad("frames", format!("'{}' is not one of raw, jpeg", self.frames)));
        }
        if !(1..=100).contains(&self.jpeg_quality) {
            return Err(bad("jpeg_quality", format!("{} is not in 1..=100", self.jpeg_quality)));
        }
        if self.heartbeat_ms == 0 || self.link_timeout_ms <= 2 * self.heartbeat_ms {
            return Err(bad(
                "link_timeout_ms",
                format!("{} ms must exceed two heartbeats (heartbeat_ms {})", self.link_timeout_ms, self.heartbeat_ms),
            ));
        }
        for (k, v) in [("robot_listen", &self.robot_listen), ("robot_address", &self.robot_address)] {
            if !v.starts_with("tcp/") || !v.contains(':') {
                return Err(bad(k, format!("'{v}' is not a Zenoh TCP endpoint (tcp/IP:PORT)")));
            }
        }
        let _ = mode;
        Ok(())
    }
}

/// A two-host run needs realtime: the reason, for `--host` with a lockstep pipeline.
pub fn lockstep_refusal(pipeline: &str) -> String {
    format!("{pipeline}: two-host runs are realtime (the lockstep gates do not cross hosts): start it with --realtime on both hosts")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn svc(v: &[&str]) -> Vec<String> {
        v.iter().map(|s| s.to_string()).collect()
    }

    #[test]
    fn the_skill_layer_offboard_takes_state_frames_and_robot_info_and_gives_q_ref() {
        let h = Hosts::default();
        let all = svc(&["sim", "pd", "tracker", "hit", "recorder"]);
        let robot = h.crossing(Host::Robot, &all, 2, false);
        assert_eq!(
            robot.out,
            svc(&["sim/robot_info", "sim/state", "camera/0", "camera/1", "pd/status", "pd/fsm_events", "supervisor/control"])
        );
        assert_eq!(robot.inn, svc(&["hit/q_ref", "hit/gains", "supervisor/status"]));
        let off = h.crossing(Host::Offboard, &all, 2, false);
        assert_eq!((off.out.clone(), off.inn.clone()), (robot.inn.clone(), robot.out.clone()), "the two sides mirror");
        // Without a recorder nothing changes for the skill layer's inputs; without cameras no frames cross.
        let no_cams = h.crossing(Host::Robot, &svc(&["sim", "pd", "tracker", "hit"]), 0, true);
        assert!(!no_cams.out.iter().any(|p| p.starts_with("camera/")));
        assert!(no_cams.out.contains(&"sim/state".to_string()) && no_cams.out.contains(&"sim/objects".to_string()));
    }

    #[test]
    fn nothing_crosses_when_everything_is_on_the_robot() {
        let h = Hosts { offboard: vec![], ..Hosts::default() };
        let c = h.crossing(Host::Robot, &svc(&["sim", "pd", "tracker", "hit"]), 2, true);
        assert_eq!(c, Crossing::default());
    }

    #[test]
    fn the_real_time_part_stays_on_the_robot() {
        let p = Path::new("x.toml");
        let e = Hosts { offboard: svc(&["tracker"]), ..Hosts::default() }.validate(p, Mode::Realtime, true, false).unwrap_err();
        assert!(e.to_string().contains("'tracker' cannot run off the robot"), "{e}");
        let e = Hosts::default().validate(p, Mode::Realtime, false, false).unwrap_err();
        assert!(e.to_string().contains("no [hit]"), "{e}");
        let e = Hosts { frames: "png".into(), ..Hosts::default() }.validate(p, Mode::Realtime, true, false).unwrap_err();
        assert!(e.to_string().contains("hosts.frames"), "{e}");
        let e = Hosts { link_timeout_ms: 150, ..Hosts::default() }.validate(p, Mode::Realtime, true, false).unwrap_err();
        assert!(e.to_string().contains("two heartbeats"), "{e}");
        Hosts::default().validate(p, Mode::Realtime, true, false).unwrap();
        let top = |o: &[&str]| Hosts { offboard: svc(o), ..Hosts::default() };
        let e = top(&["hit", "top"]).validate(p, Mode::Realtime, true, false).unwrap_err();
        assert!(e.to_string().contains("no [task]"), "{e}");
        let e = top(&["top"]).validate(p, Mode::Realtime, true, true).unwrap_err();
        assert!(e.to_string().contains("put both off-board"), "{e}");
        top(&["hit", "top"]).validate(p, Mode::Realtime, true, true).unwrap();
    }

    #[test]
    fn the_top_layer_offboard_takes_the_scene_and_ends_the_robots_run() {
        let h = Hosts { offboard: svc(&["hit", "top"]), ..Hosts::default() };
        let all = svc(&["sim", "pd", "tracker", "hit", "top"]);
        let robot = h.crossing(Host::Robot, &all, 2, true);
        assert!(robot.out.contains(&"sim/objects".to_string()));
        assert!(robot.inn.contains(&"supervisor/control".to_string()), "the top layer's STOP for the sim: {robot:?}");
        let off = h.crossing(Host::Offboard, &all, 2, true);
        assert!(off.out.contains(&"supervisor/control".to_string()) && off.inn.contains(&"supervisor/control".to_string()));
    }
}
