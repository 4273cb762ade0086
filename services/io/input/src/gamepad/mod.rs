//! Gamepads: a small event type of the crate's own ([`PadEvent`]), profiles that name the buttons of Xbox-,
//! Switch- and PlayStation-layout pads and bind them to actions ([`PadProfile`], `config/inputs/gamepad_*.toml`),
//! and the pure mapping from events to actions ([`PadMapper`]). The `gilrs` feature adds
//! `GamepadBackend`, which only converts gilrs's events into [`PadEvent`]s.
//!
//! Buttons are named by **position** (gilrs's convention: `south` is the bottom face button whatever its label),
//! so one physical position keeps its action across layouts while the labels differ: the bottom button is `A` on an
//! Xbox pad, `B` on a Switch pad (Nintendo swaps A/B and X/Y) and `Cross` on a PlayStation pad, and engages in all
//! three profiles.

mod profile;

#[cfg(feature = "gilrs")]
mod gilrs_backend;

#[cfg(feature = "gilrs")]
pub use gilrs_backend::{from_gilrs_axis, from_gilrs_button, GamepadBackend};
pub(crate) use profile::stick_command;
pub use profile::{PadLayout, PadProfile, PadSelect, StickAxis};

use crate::Action;

/// A gamepad button, by position.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Button {
    /// Bottom face button (Xbox A, Switch B, PlayStation Cross).
    South,
    /// Right face button (Xbox B, Switch A, PlayStation Circle).
    East,
    /// Top face button (Xbox Y, Switch X, PlayStation Triangle).
    North,
    /// Left face button (Xbox X, Switch Y, PlayStation Square).
    West,
    /// Left shoulder button (LB, L, L1).
    LeftBumper,
    /// Right shoulder button (RB, R, R1).
    RightBumper,
    /// Left trigger (LT, ZL, L2).
    LeftTrigger,
    /// Right trigger (RT, ZR, R2).
    RightTrigger,
    /// The left menu button (View, Minus, Share/Create).
    Select,
    /// The right menu button (Menu, Plus, Options).
    Start,
    /// The logo button (Guide, Home, PS).
    Mode,
    /// Left stick pressed in.
    LeftStick,
    /// Right stick pressed in.
    RightStick,
    /// D-pad up.
    DPadUp,
    /// D-pad down.
    DPadDown,
    /// D-pad left.
    DPadLeft,
    /// D-pad right.
    DPadRight,
}

impl Button {
    /// Every button.
    pub const ALL: [Button; 17] = [
        Button::South,
        Button::East,
        Button::North,
        Button::West,
        Button::LeftBumper,
        Button::RightBumper,
        Button::LeftTrigger,
        Button::RightTrigger,
        Button::Select,
        Button::Start,
        Button::Mode,
        Button::LeftStick,
        Button::RightStick,
        Button::DPadUp,
        Button::DPadDown,
        Button::DPadLeft,
        Button::DPadRight,
    ];

    /// The position's key in a profile's `[labels]` table, e.g. `south`, `left_bumper`, `dpad_up`.
    pub fn key(self) -> &'static str {
        match self {
            Button::South => "south",
            Button::East => "east",
            Button::North => "north",
            Button::West => "west",
            Button::LeftBumper => "left_bumper",
            Button::RightBumper => "right_bumper",
            Button::LeftTrigger => "left_trigger",
            Button::RightTrigger => "right_trigger",
            Button::Select => "select",
            Button::Start => "start",
            Button::Mode => "mode",
            Button::LeftStick => "left_stick",
            Button::RightStick => "right_stick",
            Button::DPadUp => "dpad_up",
            Button::DPadDown => "dpad_down",
            Button::DPadLeft => "dpad_left",
            Button::DPadRight => "dpad_right",
        }
    }

    /// The button of a `[labels]` key.
    pub fn from_key(key: &str) -> Option<Button> {
        Button::ALL.into_iter().find(|b| b.key() == key)
    }
}

/// A gamepad axis; values in [-1, 1], sticks up and right positive (gilrs's convention).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Axis {
    /// Left stick, right positive.
    LeftStickX,
    /// Left stick, up positive.
    LeftStickY,
    /// Right stick, right positive.
    RightStickX,
    /// Right stick, up positive.
    RightStickY,
    /// Left analog trigger as an axis (some pads).
    LeftZ,
    /// Right analog trigger as an axis (some pads).
    RightZ,
}

impl Axis {
    /// Every axis.
    pub const ALL: [Axis; 6] = [Axis::LeftStickX, Axis::LeftStickY, Axis::RightStickX, Axis::RightStickY, Axis::LeftZ, Axis::RightZ];

    /// The axis's name in a profile's `[axes.*] axis` key, e.g. `left_stick_y`.
    pub fn key(self) -> &'static str {
        match self {
            Axis::LeftStickX => "left_stick_x",
            Axis::LeftStickY => "left_stick_y",
            Axis::RightStickX => "right_stick_x",
            Axis::RightStickY => "right_stick_y",
            Axis::LeftZ => "left_z",
            Axis::RightZ => "right_z",
        }
    }

    /// The axis of a profile name.
    pub fn from_key(key: &str) -> Option<Axis> {
        Axis::ALL.into_iter().find(|a| a.key() == key)
    }

    fn index(self) -> usize {
        match self {
            Axis::LeftStickX => 0,
            Axis::LeftStickY => 1,
            Axis::RightStickX => 2,
            Axis::RightStickY => 3,
            Axis::LeftZ => 4,
            Axis::RightZ => 5,
        }
    }
}

/// What a gamepad reports, in the crate's own terms (the gilrs backend converts to it; tests make it up).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum PadEvent {
    /// A button went down.
    ButtonPressed(Button),
    /// A button went up.
    ButtonReleased(Button),
    /// An axis moved to a value in [-1, 1].
    AxisChanged(Axis, f32),
    /// The pad is gone: every button counts as released and every axis as centred.
    Disconnected,
}

/// Turns [`PadEvent`]s into [`Action`]s with a [`PadProfile`]. Pure: no device, no clock.
///
/// Button presses give the bound action at once (chords: hold the modifier, press the button). Axis moves update
/// the stick state; [`flush`](PadMapper::flush) then sends one [`Action::Command`] if the command the sticks make
/// differs from the last one sent, so a batch of stick events gives at most one command and a pad at rest none.
/// A disconnect centres the sticks, so a walking command falls to zero (it does not damp: a standing robot would
/// sink).
#[derive(Clone, Debug)]
pub struct PadMapper {
    profile: PadProfile,
    held: Vec<Button>,
    raw: [f32; 6],
    sent: [f64; 3],
}

impl PadMapper {
    /// A mapper with nothing pressed and the sticks centred.
    pub fn new(profile: PadProfile) -> Self {
        Self { profile, held: Vec::new(), raw: [0.0; 6], sent: [0.0; 3] }
    }

    /// The profile in use.
    pub fn profile(&self) -> &PadProfile {
        &self.profile
    }

    /// Takes one event; a button press appends its action to `out`.
    pub fn handle(&mut self, event: PadEvent, out: &mut Vec<Action>) {
        match event {
            PadEvent::ButtonPressed(b) => {
                if self.held.contains(&b) {
                    return;
                }
                let held = &self.held;
                if let Some(a) = self.profile.bindings().on_press(b, |h| held.contains(&h)) {
                    out.push(a.clone());
                }
                self.held.push(b);
            }
            PadEvent::ButtonReleased(b) => self.held.retain(|h| *h != b),
            PadEvent::AxisChanged(axis, value) => {
                self.raw[axis.index()] = if value.is_finite() { value.clamp(-1.0, 1.0) } else { 0.0 };
            }
            PadEvent::Disconnected => {
                self.held.clear();
                self.raw = [0.0; 6];
            }
        }
    }

    /// Appends an [`Action::Command`] if the sticks' command changed since the last one sent.
    pub fn flush(&mut self, out: &mut Vec<Action>) {
        let command = self.profile.axes().map(|s| s.apply(self.raw[s.axis.index()]));
        if command != self.sent {
            self.sent = command;
            out.push(Action::command(command));
        }
    }

    /// Handles every event of `events`, then flushes: the actions of one batch.
    pub fn map(&mut self, events: &[PadEvent]) -> Vec<Action> {
        let mut out = Vec::new();
        for e in events {
            self.handle(*e, &mut out);
        }
        self.flush(&mut out);
        out
    }
}

#[cfg(test)]
mod tests;
