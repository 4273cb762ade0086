//! PD controller: τ = kp·(q* − q) + kd·(dq* − dq) + τ_ff, clamped to the MJCF's torque limits, with
//! target validation, a two-stage watchdog (hold, then damp) and ramps. [`controller`] is the pure
//! logic; [`run`] wires it to iceoryx2 in lockstep and realtime.

#![warn(missing_docs)]
pub mod controller;
pub mod fsm;
pub mod run;
pub mod safety;
pub mod schedule;
