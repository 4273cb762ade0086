//! The gilrs gamepad backend (cargo feature `gilrs`; on Linux it links libudev and reads `/dev/input/event*`).
//! It only converts gilrs's events to [`PadEvent`]s; [`PadMapper`] makes the actions.

use super::{Axis, Button, PadEvent, PadLayout, PadMapper, PadProfile, PadSelect};
use crate::{Action, InputBackend, InputError};
use std::path::{Path, PathBuf};

/// A gamepad read through gilrs, mapped with a [`PadProfile`].
///
/// The first pad that sends an event (or is connected at start) drives; events of other pads are ignored until
/// it disconnects. Unplugging it centres the sticks (the velocity command falls to zero). Connections and
/// disconnections are reported through [`InputBackend::take_notice`], a connection with the key map of the
/// profile picked for that pad.
pub struct GamepadBackend {
    gilrs: gilrs::Gilrs,
    mapper: PadMapper,
    name: String,
    active: Option<gilrs::GamepadId>,
    /// With [`PadSelect::Auto`]: the layout of the profile in use (picked again from each new pad's name).
    auto: Option<PadLayout>,
    inputs_dir: PathBuf,
    notices: Vec<String>,
}

impl GamepadBackend {
    /// Opens gilrs with `profile`. No pad needs to be connected yet.
    pub fn new(profile: PadProfile) -> Result<Self, InputError> {
        let mut b = Self::with_gilrs(profile, None, PathBuf::new())?;
        b.pick_first();
        Ok(b)
    }

    /// Opens gilrs and loads the profile `select` names from `inputs_dir` (`config/inputs`); with
    /// [`PadSelect::Auto`], the one for the first connected pad's name (Xbox while none is connected).
    pub fn open(select: PadSelect, inputs_dir: &Path) -> Result<Self, InputError> {
        let layout = match select {
            PadSelect::Fixed(l) => l,
            PadSelect::Auto => PadLayout::Xbox,
        };
        let profile = PadProfile::load(&layout.profile_path(inputs_dir))?;
        let auto = (select == PadSelect::Auto).then_some(layout);
        let mut b = Self::with_gilrs(profile, auto, inputs_dir.to_path_buf())?;
        b.pick_first();
        Ok(b)
    }

    /// [`open`](Self::open) with [`PadSelect::Auto`].
    pub fn detect(inputs_dir: &Path) -> Result<Self, InputError> {
        Self::open(PadSelect::Auto, inputs_dir)
    }

    fn with_gilrs(profile: PadProfile, auto: Option<PadLayout>, inputs_dir: PathBuf) -> Result<Self, InputError> {
        let gilrs = gilrs::Gilrs::new().map_err(|e| InputError::Gamepad { detail: e.to_string() })?;
        Ok(Self { gilrs, mapper: PadMapper::new(profile), name: String::new(), active: None, auto, inputs_dir, notices: Vec::new() })
    }

    /// Takes the first pad connected at start, if any, and names the backend.
    fn pick_first(&mut self) {
        let first = self.gilrs.gamepads().next().map(|(id, _)| id);
        match first {
            Some(id) => self.connect(id),
            None => self.name = format!("gamepad ({} profile, no pad connected yet)", self.mapper.profile().name()),
        }
    }

    /// `id` drives from now on: with [`PadSelect::Auto`] its name picks the profile.
    fn connect(&mut self, id: gilrs::GamepadId) {
        let device = self.gilrs.gamepad(id).name().to_string();
        self.active = Some(id);
        let layout = PadLayout::detect(&device);
        if self.auto.is_some_and(|current| current != layout) {
            match PadProfile::load(&layout.profile_path(&self.inputs_dir)) {
                Ok(p) => {
                    self.mapper = PadMapper::new(p);
                    self.auto = Some(layout);
                }
                Err(e) => self.notices.push(format!("gamepad {device}: {e}; keeping the {} profile", self.mapper.profile().name())),
            }
        }
        self.name = format!("gamepad ({} profile: {device})", self.mapper.profile().name());
        self.notices.push(format!("gamepad connected: {device}\n{}", crate::key_map_text(self)));
    }
}

impl InputBackend for GamepadBackend {
    fn name(&self) -> &str {
        &self.name
    }

    fn key_map(&self) -> Vec<(String, String)> {
        self.mapper.profile().key_map()
    }

    fn poll(&mut self, _now_ns: u64, out: &mut Vec<Action>) -> Result<(), InputError> {
        while let Some(ev) = self.gilrs.next_event() {
            match self.active {
                None if ev.event != gilrs::EventType::Disconnected => self.connect(ev.id),
                Some(a) if a != ev.id => continue,
                _ => {}
            }
            if self.active != Some(ev.id) {
                continue;
            }
            if let Some(pad_event) = from_gilrs_event(ev.event) {
                if pad_event == PadEvent::Disconnected {
                    self.active = None;
                    self.notices.push(format!("{} disconnected: sticks centred, buttons released", self.name));
                }
                self.mapper.handle(pad_event, out);
            }
        }
        self.mapper.flush(out);
        Ok(())
    }

    fn take_notice(&mut self) -> Option<String> {
        (!self.notices.is_empty()).then(|| self.notices.remove(0))
    }
}

fn from_gilrs_event(ev: gilrs::EventType) -> Option<PadEvent> {
    use gilrs::EventType as E;
    match ev {
        E::ButtonPressed(b, _) => from_gilrs_button(b).map(PadEvent::ButtonPressed),
        E::ButtonReleased(b, _) => from_gilrs_button(b).map(PadEvent::ButtonReleased),
        E::AxisChanged(a, v, _) => from_gilrs_axis(a).map(|a| PadEvent::AxisChanged(a, v)),
        E::Disconnected => Some(PadEvent::Disconnected),
        _ => None,
    }
}

/// gilrs's button → the crate's (`None` for C, Z and unknown buttons). gilrs's `LeftTrigger` is the shoulder
/// button (LB), `LeftTrigger2` the trigger (LT).
pub fn from_gilrs_button(b: gilrs::Button) -> Option<Button> {
    use gilrs::Button as G;
    Some(match b {
        G::South => Button::South,
        G::East => Button::East,
        G::North => Button::North,
        G::West => Button::West,
        G::LeftTrigger => Button::LeftBumper,
        G::RightTrigger => Button::RightBumper,
        G::LeftTrigger2 => Button::LeftTrigger,
        G::RightTrigger2 => Button::RightTrigger,
        G::Select => Button::Select,
        G::Start => Button::Start,
        G::Mode => Button::Mode,
        G::LeftThumb => Button::LeftStick,
        G::RightThumb => Button::RightStick,
        G::DPadUp => Button::DPadUp,
        G::DPadDown => Button::DPadDown,
        G::DPadLeft => Button::DPadLeft,
        G::DPadRight => Button::DPadRight,
        _ => return None,
    })
}

/// gilrs's axis → the crate's (`None` for the d-pad axes, which gilrs also reports as d-pad buttons, and unknown
/// axes).
pub fn from_gilrs_axis(a: gilrs::Axis) -> Option<Axis> {
    use gilrs::Axis as G;
    Some(match a {
        G::LeftStickX => Axis::LeftStickX,
        G::LeftStickY => Axis::LeftStickY,
        G::RightStickX => Axis::RightStickX,
        G::RightStickY => Axis::RightStickY,
        G::LeftZ => Axis::LeftZ,
        G::RightZ => Axis::RightZ,
        _ => return None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// gilrs's `Code` cannot be built outside gilrs, so the button and axis halves are checked on their own.
    #[test]
    fn gilrs_events_convert_to_pad_events() {
        assert_eq!(from_gilrs_button(gilrs::Button::South), Some(Button::South));
        assert_eq!(from_gilrs_button(gilrs::Button::East), Some(Button::East));
        assert_eq!(from_gilrs_button(gilrs::Button::LeftTrigger), Some(Button::LeftBumper));
        assert_eq!(from_gilrs_button(gilrs::Button::LeftTrigger2), Some(Button::LeftTrigger));
        assert_eq!(from_gilrs_button(gilrs::Button::Mode), Some(Button::Mode));
        assert_eq!(from_gilrs_button(gilrs::Button::C), None);
        assert_eq!(from_gilrs_axis(gilrs::Axis::RightStickX), Some(Axis::RightStickX));
        assert_eq!(from_gilrs_axis(gilrs::Axis::DPadX), None);
        assert_eq!(from_gilrs_event(gilrs::EventType::Disconnected), Some(PadEvent::Disconnected));
        assert_eq!(from_gilrs_event(gilrs::EventType::Connected), None);
    }

    /// Opens gilrs here: with no pad (and possibly no udev) it must either start or fail with a gamepad error.
    #[test]
    fn gilrs_starts_or_fails_naming_the_gamepad() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../config/inputs");
        match GamepadBackend::detect(&dir) {
            Ok(mut b) => {
                assert!(b.name().starts_with("gamepad ("), "{}", b.name());
                let mut out = Vec::new();
                b.poll(0, &mut out).unwrap();
                assert!(out.is_empty(), "{out:?}");
            }
            Err(e) => assert!(e.to_string().starts_with("gamepad"), "{e}"),
        }
    }
}
