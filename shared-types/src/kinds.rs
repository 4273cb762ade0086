//! The message kinds of the contract as `#[repr(u32)]` enums.
//!
//! Payload fields that carry a kind stay plain `u32` in shared memory: a payload is read as a whole
//! from memory another process wrote, and an enum with an out-of-range discriminant would be
//! undefined behaviour before any check could run. Writers store `Kind as u32` (or use the typed
//! setters); readers convert with `TryFrom<u32>` (or the payload's typed getter), which refuses an
//! unknown value with [`UnknownKind`] naming the kind type and the value.

/// A `u32` that is not a known value of a kind enum.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("unknown {kind} value {value}")]
pub struct UnknownKind {
    /// The kind type (e.g. "PdStage").
    pub kind: &'static str,
    /// The value found.
    pub value: u32,
}

macro_rules! kind_enum {
    ($(#[$m:meta])* $name:ident { $($(#[$vm:meta])* $v:ident = $n:literal => $s:literal,)+ }) => {
        $(#[$m])*
        #[repr(u32)]
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
        pub enum $name {
            $($(#[$vm])* $v = $n,)+
        }

        impl $name {
            /// Every value, in declaration order.
            pub const ALL: &'static [$name] = &[$($name::$v,)+];

            /// The lower-case name used in logs, summaries and `scripts/ctl` replies.
            pub const fn as_str(self) -> &'static str {
                match self {
                    $($name::$v => $s,)+
                }
            }

            /// The value by its [`Self::as_str`] name.
            pub fn from_name(name: &str) -> Option<Self> {
                Self::ALL.iter().copied().find(|k| k.as_str() == name)
            }

            /// The value as it travels in a payload field.
            pub const fn code(self) -> u32 {
                self as u32
            }

            /// The [`Self::as_str`] name of a wire value; "unknown" for a value that is none.
            pub fn name_of(value: u32) -> &'static str {
                Self::try_from(value).map_or("unknown", Self::as_str)
            }
        }

        impl TryFrom<u32> for $name {
            type Error = UnknownKind;
            fn try_from(value: u32) -> Result<Self, UnknownKind> {
                match value {
                    $($n => Ok($name::$v),)+
                    _ => Err(UnknownKind { kind: stringify!($name), value }),
                }
            }
        }

        impl From<$name> for u32 {
            fn from(k: $name) -> u32 {
                k as u32
            }
        }

        impl core::fmt::Display for $name {
            fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
                f.write_str(self.as_str())
            }
        }
    };
}

kind_enum! {
    /// The PD's stage, in [`crate::PdStatus::stage`] and [`crate::MotorCommand::mode`].
    PdStage {
        /// Fresh targets, normal PD.
        Running = 0 => "running",
        /// Targets stale beyond `hold_ms`: the last good targets hold.
        Hold = 1 => "hold",
        /// Targets stale beyond `damp_ms` (or e-stop): kp 0, kd from config.
        Damp = 2 => "damp",
        /// Ramping from the held/damping command back to fresh targets.
        Ramp = 3 => "ramp",
        /// Start-up ramp from the measured pose to the first targets.
        StartRamp = 4 => "start_ramp",
        /// Waiting for first targets (zero torque).
        Waiting = 5 => "waiting",
    }
}

kind_enum! {
    /// The safety state machine's state (the PD's, `services/low/pd/src/fsm.rs`), in
    /// [`crate::PdStatus::fsm_state`] and [`crate::FsmEvent`].
    FsmState {
        /// Zero torque (or damping where the pipeline says so): the robot hangs in its hoist.
        Passive = 0 => "passive",
        /// Ramp from the measured pose to the policy's default pose, speed limited per joint.
        SoftStart = 1 => "soft_start",
        /// Hold the policy's default pose.
        Stand = 2 => "stand",
        /// The pipeline's tracker drives.
        Policy = 3 => "policy",
        /// kp 0, kd from the pipeline: left only on purpose (passive or soft_start).
        Damping = 4 => "damping",
    }
}

kind_enum! {
    /// Why the state machine changed state or refused, in [`crate::FsmEvent::cause`].
    FsmCause {
        /// The pipeline's start state.
        Start = 0 => "start",
        /// A request (`scripts/ctl`, an input device, the pipeline's `fsm.script`).
        Request = 1 => "request",
        /// Roll or pitch past `fsm.fall_limit_rad`.
        Fall = 2 => "fall",
        /// The soft start reached the default pose.
        Ramped = 3 => "ramped",
        /// The sim was reset: back to the start state.
        Reset = 4 => "reset",
        /// A policy switch's prepare arrived at the next policy's default pose: that policy drives.
        Switched = 5 => "switched",
        /// The active policy failed (outputs rejected, or its tracker silent past `switch.fallback_after_ms`):
        /// the fallback policy takes over.
        Fallback = 6 => "fallback",
        /// A switch's cooldown is over.
        Cooled = 7 => "cooled",
    }
}

kind_enum! {
    /// Lifecycle state a service reports in [`crate::ServiceStatus::state`].
    ServiceState {
        /// Process started, loading.
        Starting = 0 => "starting",
        /// Loaded, warming (model compiled, waiting for inputs).
        Warming = 1 => "warming",
        /// Ready to take part in the control loop.
        Ready = 2 => "ready",
        /// Running.
        Running = 3 => "running",
        /// Stopping.
        Stopping = 4 => "stopping",
        /// Failed.
        Failed = 5 => "failed",
    }
}

kind_enum! {
    /// A real-time service of a pipeline, in [`crate::ServiceStatus::kind`] and
    /// [`crate::Control::target_kind`]; [`ServiceKind::as_str`] is the name `scripts/ctl` uses.
    ServiceKind {
        /// The simulator.
        Sim = 0 => "sim",
        /// The PD controller.
        Pd = 1 => "pd",
        /// The tracking policy.
        Tracker = 2 => "tracker",
        /// The recorder.
        Recorder = 3 => "recorder",
        /// The skill layer.
        Hit = 4 => "hit",
        /// The DDS robot bridge (a real G1 or Unitree's simulator), in the sim's place.
        Bridge = 5 => "bridge",
        /// A two-host run's gateway (rt-gateway: this host's end of the Zenoh link).
        Gateway = 6 => "gateway",
    }
}

kind_enum! {
    /// Supervisor → services control messages, in [`crate::Control::kind`].
    ControlKind {
        /// Start stepping (sim) / the loop is about to start.
        Go = 1 => "go",
        /// Orderly stop.
        Stop = 2 => "stop",
        /// PD to damping now (e-stop).
        Damp = 3 => "damp",
        /// PD: ramp back from damping.
        Resume = 4 => "resume",
        /// Sim: back to the initial state.
        Reset = 5 => "reset",
        /// Tracker: velocity command `args[0..3]` = vx, vy, yaw rate.
        SetCommand = 6 => "set_command",
        /// PD: follow targets of `epoch` for service `target_kind` from now on.
        FollowEpoch = 7 => "follow_epoch",
        /// PD: start a new measurement window (windowed max target gap); `args[0]` = mark id.
        MarkWindow = 8 => "mark_window",
        /// HIT: make skill `args[0]` (index in the pipeline's `[hit] skills` list) the active one,
        /// blending from the current q_ref; `args[1]` = 1 to hold (no skill: q_ref stays where it is).
        SetSkill = 9 => "set_skill",
        /// Bridge: leave the stand of the start sequence and let the policy drive (`scripts/ctl engage`).
        Engage = 10 => "engage",
        /// PD: a state machine request, `args[0]` = the wanted [`FsmState`] code, `arg_epoch` = request id.
        Fsm = 11 => "fsm",
        /// Sim: the hoist, `args[0]` = 1 engage (over the base where it is), 0 release.
        Hoist = 12 => "hoist",
        /// PD: switch to policy slot `args[0]`; `args[1]` = 1: the fallback on demand (no cooldown wait);
        /// `arg_epoch` = request id.
        Switch = 13 => "switch",
    }
}

kind_enum! {
    /// `scripts/ctl` requests, in [`crate::CtlRequest::kind`].
    CtlKind {
        /// `status`.
        Status = 1 => "status",
        /// `swap SERVICE [--set K=V]…` (`text` = newline-separated K=V).
        Swap = 2 => "swap",
        /// `cmd VX VY YAW_RATE` (`args[0..3]`).
        Cmd = 3 => "cmd",
        /// `damp`.
        Damp = 4 => "damp",
        /// `resume`.
        Resume = 5 => "resume",
        /// `reset`.
        Reset = 6 => "reset",
        /// `skill NAME|none` (`service` = the skill name): the skill layer's active skill.
        Skill = 7 => "skill",
        /// `engage`: the state machine's `policy` (a bridge pipeline's start sequence: its policy starts).
        Engage = 8 => "engage",
        /// `state`: `{"state": …, "policy": …}`.
        State = 9 => "state",
        /// `passive`.
        Passive = 10 => "passive",
        /// `soft_start`.
        SoftStart = 11 => "soft_start",
        /// `stand`.
        Stand = 12 => "stand",
        /// `hoist engage|release` (`args[0]` = 1 | 0): a MuJoCo pipeline's `[sim.hoist]`.
        Hoist = 13 => "hoist",
        /// `switch POLICY` (`service` = the policy's name): prepare, then that policy, then a cooldown.
        Switch = 14 => "switch",
        /// `fallback`: the pipeline's fallback policy takes over now.
        Fallback = 15 => "fallback",
    }
}

kind_enum! {
    /// What a [`crate::LogLine`] carries, in [`crate::LogLine::kind`].
    LogKind {
        /// A human log line.
        Log = 0 => "log",
        /// One event JSON object.
        Event = 1 => "event",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every value of `K` survives code → `TryFrom` and name → `from_name`; codes and names are
    /// distinct; the first code past the largest is refused with an error naming the type and the code.
    fn round_trips<K>(all: &[K], type_name: &str)
    where
        K: Copy + PartialEq + core::fmt::Debug + Into<u32> + TryFrom<u32, Error = UnknownKind> + core::fmt::Display,
    {
        let mut codes: Vec<u32> = all.iter().map(|&k| k.into()).collect();
        for &k in all {
            assert_eq!(K::try_from(k.into()), Ok(k), "{type_name}: {k}");
        }
        codes.sort_unstable();
        codes.dedup();
        assert_eq!(codes.len(), all.len(), "{type_name}: codes are distinct");
        let mut names: Vec<String> = all.iter().map(|k| k.to_string()).collect();
        names.sort();
        names.dedup();
        assert_eq!(names.len(), all.len(), "{type_name}: names are distinct");
        for bad in [codes[codes.len() - 1] + 1, 1000, u32::MAX] {
            let e = K::try_from(bad).unwrap_err();
            assert_eq!((e.kind, e.value), (type_name, bad));
            let msg = e.to_string();
            assert!(msg.contains(type_name) && msg.contains(&bad.to_string()), "{msg}");
        }
    }

    #[test]
    fn every_kind_round_trips_through_its_code_and_unknown_codes_are_refused_by_name() {
        round_trips(PdStage::ALL, "PdStage");
        round_trips(ServiceState::ALL, "ServiceState");
        round_trips(ServiceKind::ALL, "ServiceKind");
        round_trips(ControlKind::ALL, "ControlKind");
        round_trips(CtlKind::ALL, "CtlKind");
        round_trips(LogKind::ALL, "LogKind");
        for &k in PdStage::ALL {
            assert_eq!(PdStage::from_name(k.as_str()), Some(k));
            assert_eq!(PdStage::name_of(k.code()), k.as_str());
        }
        for &k in ServiceKind::ALL {
            assert_eq!(ServiceKind::from_name(k.as_str()), Some(k));
        }
        for &k in CtlKind::ALL {
            assert_eq!(CtlKind::from_name(k.as_str()), Some(k));
        }
        assert_eq!(PdStage::name_of(17), "unknown");
        let e = ServiceState::try_from(17).unwrap_err();
        assert_eq!(e, UnknownKind { kind: "ServiceState", value: 17 });
        assert_eq!(e.to_string(), "unknown ServiceState value 17");
        assert!(ControlKind::try_from(0).is_err(), "0 is not a control kind (a zeroed Control must not act)");
        assert!(CtlKind::try_from(0).is_err(), "0 is not a ctl request kind");
        assert_eq!(ServiceKind::from_name("tracker"), Some(ServiceKind::Tracker));
        assert_eq!(ServiceKind::from_name("bridge"), Some(ServiceKind::Bridge));
        assert_eq!(ServiceKind::from_name("gateway"), Some(ServiceKind::Gateway));
        assert_eq!(ServiceKind::from_name("router"), None);
    }

    #[test]
    fn the_wire_values_are_the_contract() {
        // These numbers travel between processes built at different times: they never change.
        assert_eq!([PdStage::Running as u32, PdStage::Hold as u32, PdStage::Damp as u32, PdStage::Waiting as u32], [0, 1, 2, 5]);
        assert_eq!([ServiceKind::Sim as u32, ServiceKind::Hit as u32, ServiceKind::Bridge as u32], [0, 4, 5]);
        assert_eq!([ControlKind::Engage as u32, CtlKind::Engage as u32], [10, 8]);
        assert_eq!([ControlKind::Go as u32, ControlKind::SetSkill as u32], [1, 9]);
        assert_eq!([CtlKind::Status as u32, CtlKind::Skill as u32], [1, 7]);
        assert_eq!([LogKind::Log as u32, LogKind::Event as u32], [0, 1]);
    }
}
