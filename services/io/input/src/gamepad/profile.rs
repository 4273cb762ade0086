//! Gamepad profiles: `config/inputs/gamepad_{xbox,switch,playstation}.toml`.
//!
//! A profile has a `name`, a `description`, `[labels]` (the label printed at each button position), `[buttons]`
//! (label or `LABEL+LABEL` chord → action name, see [`Action::parse`]) and `[axes.vx_m_s]`, `[axes.vy_m_s]`,
//! `[axes.yaw_rad_s]` (`axis`, `scale` = the command at full deflection, `deadzone`). Unknown keys are errors.

use super::{Axis, Button};
use crate::chord::{Bindings, Chord};
use crate::{Action, InputError};
use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The three pad layouts with a profile in `config/inputs/`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PadLayout {
    /// Xbox layout (A bottom, B right, X left, Y top); also most generic and 8BitDo pads in X-input mode.
    Xbox,
    /// Nintendo Switch layout (B bottom, A right, Y left, X top: A/B and X/Y swapped against Xbox).
    Switch,
    /// PlayStation layout (Cross bottom, Circle right, Square left, Triangle top).
    PlayStation,
}

impl PadLayout {
    /// The profile's file name in `config/inputs/`.
    pub fn file_name(self) -> &'static str {
        match self {
            PadLayout::Xbox => "gamepad_xbox.toml",
            PadLayout::Switch => "gamepad_switch.toml",
            PadLayout::PlayStation => "gamepad_playstation.toml",
        }
    }

    /// The profile's path under a `config/inputs` folder.
    pub fn profile_path(self, inputs_dir: &Path) -> PathBuf {
        inputs_dir.join(self.file_name())
    }

    /// The layout a device name suggests (gilrs's `Gamepad::name`, e.g. "Sony Interactive Entertainment Wireless
    /// Controller", "Nintendo Switch Pro Controller"); Xbox for anything not recognised.
    pub fn detect(device_name: &str) -> PadLayout {
        let n = device_name.to_ascii_lowercase();
        let any = |words: &[&str]| words.iter().any(|w| n.contains(w));
        if any(&["nintendo", "switch", "pro controller", "joy-con", "joycon"]) {
            PadLayout::Switch
        } else if any(&["sony", "playstation", "dualshock", "dualsense", "ps3", "ps4", "ps5"]) {
            PadLayout::PlayStation
        } else {
            PadLayout::Xbox
        }
    }
}

/// Which profile a `GamepadBackend` (feature `gilrs`) maps with.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PadSelect {
    /// The layout the connected pad's name suggests ([`PadLayout::detect`]), picked again at every hot-plug.
    Auto,
    /// Always this layout's profile.
    Fixed(PadLayout),
}

impl PadSelect {
    /// Parses `supervisor.gamepad`'s value: `auto`, `xbox`, `switch` or `playstation` (`off` is the caller's).
    pub fn parse(s: &str) -> Option<PadSelect> {
        Some(match s {
            "auto" => PadSelect::Auto,
            "xbox" => PadSelect::Fixed(PadLayout::Xbox),
            "switch" => PadSelect::Fixed(PadLayout::Switch),
            "playstation" => PadSelect::Fixed(PadLayout::PlayStation),
            _ => return None,
        })
    }
}

/// One command axis of a profile: which stick axis drives it and how.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StickAxis {
    /// The pad axis.
    pub axis: Axis,
    /// The command at full deflection (m/s or rad/s); negative flips the direction (stick right is +x on the pad
    /// but −vy and −yaw for the robot).
    pub scale: f64,
    /// Deflections with |v| below this are zero; above it the output is rescaled to start at zero, so it is
    /// continuous and reaches `scale` at full deflection. In [0, 1).
    pub deadzone: f64,
}

impl StickAxis {
    /// The command for a raw axis value in [-1, 1].
    pub fn apply(&self, raw: f32) -> f64 {
        stick_command(raw, self.deadzone, self.scale)
    }
}

/// A stick deflection `raw` in [-1, 1] → a command: 0 inside `deadzone`, rescaled past it to reach `scale` at
/// full deflection; non-finite input is 0. Shared by the gamepad and the wireless remote.
pub(crate) fn stick_command(raw: f32, deadzone: f64, scale: f64) -> f64 {
    let v = f64::from(raw).clamp(-1.0, 1.0);
    if !v.is_finite() || v.abs() < deadzone {
        return 0.0;
    }
    (v.abs() - deadzone) / (1.0 - deadzone) * v.signum() * scale
}

/// A loaded, checked gamepad profile.
#[derive(Clone, Debug, PartialEq)]
pub struct PadProfile {
    name: String,
    description: String,
    labels: Vec<(Button, String)>,
    bindings: Bindings<Button>,
    axes: [StickAxis; 3],
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ProfileFile {
    name: String,
    #[serde(default)]
    description: String,
    labels: BTreeMap<String, String>,
    buttons: BTreeMap<String, String>,
    axes: AxesFile,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct AxesFile {
    vx_m_s: AxisFile,
    vy_m_s: AxisFile,
    yaw_rad_s: AxisFile,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct AxisFile {
    axis: String,
    scale: f64,
    deadzone: f64,
}

impl PadProfile {
    /// Reads and checks a profile file.
    pub fn load(path: &Path) -> Result<Self, InputError> {
        let text = std::fs::read_to_string(path).map_err(|source| InputError::ProfileRead { path: path.into(), source })?;
        Self::parse(&text, path)
    }

    /// Parses and checks profile text; `path` names it in errors.
    pub fn parse(text: &str, path: &Path) -> Result<Self, InputError> {
        let file: ProfileFile = toml::from_str(text).map_err(|source| InputError::ProfileParse { path: path.into(), source })?;
        let bad = |key: String, message: String| InputError::ProfileInvalid { path: path.into(), key, message };
        let labels = parse_labels(&file.labels).map_err(|(k, m)| bad(k, m))?;
        let lookup = |label: &str| labels.iter().find(|(_, l)| l == label).map(|(b, _)| *b);
        let mut entries = Vec::new();
        for (chord_text, action_text) in &file.buttons {
            let key = format!("buttons.\"{chord_text}\"");
            let action = Action::parse(action_text).ok_or_else(|| bad(key.clone(), format!("unknown action `{action_text}`")))?;
            let mut parts = Vec::new();
            for label in chord_text.split('+').map(str::trim) {
                let b = lookup(label).ok_or_else(|| bad(key.clone(), format!("`{label}` is no label of [labels]")))?;
                if parts.contains(&b) {
                    return Err(bad(key, format!("`{label}` appears twice")));
                }
                parts.push(b);
            }
            let press = parts.pop().ok_or_else(|| bad(key.clone(), "empty binding".into()))?;
            entries.push((Chord { held: parts, press }, action));
        }
        // Listed (key map) in action order; the chord text's order within one action.
        entries.sort_by_key(|(_, a)| a.rank());
        let bindings = Bindings::new(entries);
        if let Some(m) = bindings.modifier_with_own_binding() {
            let label = labels.iter().find(|(b, _)| *b == m).map_or("?", |(_, l)| l.as_str());
            return Err(bad("buttons".into(), format!("`{label}` is a chord modifier and has its own binding")));
        }
        let axes = [
            parse_axis("vx_m_s", &file.axes.vx_m_s).map_err(|(k, m)| bad(k, m))?,
            parse_axis("vy_m_s", &file.axes.vy_m_s).map_err(|(k, m)| bad(k, m))?,
            parse_axis("yaw_rad_s", &file.axes.yaw_rad_s).map_err(|(k, m)| bad(k, m))?,
        ];
        Ok(Self { name: file.name, description: file.description, labels, bindings, axes })
    }

    /// The profile's `name`.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The profile's `description`.
    pub fn description(&self) -> &str {
        &self.description
    }

    /// The label printed at a button position, if the profile names it.
    pub fn label(&self, button: Button) -> Option<&str> {
        self.labels.iter().find(|(b, _)| *b == button).map(|(_, l)| l.as_str())
    }

    /// The button position carrying a label.
    pub fn button(&self, label: &str) -> Option<Button> {
        self.labels.iter().find(|(_, l)| l == label).map(|(b, _)| *b)
    }

    /// The button bindings.
    pub fn bindings(&self) -> &Bindings<Button> {
        &self.bindings
    }

    /// The command axes, `[vx_m_s, vy_m_s, yaw_rad_s]`.
    pub fn axes(&self) -> [StickAxis; 3] {
        self.axes
    }

    /// The key map for printing: each binding by label (with its position), then the three stick axes.
    pub fn key_map(&self) -> Vec<(String, String)> {
        let name = |b: Button| self.label(b).unwrap_or(b.key()).to_string();
        let mut map: Vec<(String, String)> = self
            .bindings
            .entries()
            .iter()
            .map(|(c, a)| {
                let mut text: Vec<String> = c.held.iter().map(|b| name(*b)).collect();
                text.push(format!("{} ({})", name(c.press), c.press.key()));
                (text.join("+"), a.to_string())
            })
            .collect();
        for (command, unit, s) in [("vx", "m/s", self.axes[0]), ("vy", "m/s", self.axes[1]), ("yaw", "rad/s", self.axes[2])] {
            let what = format!("{command} = {:+.2} {unit} × deflection (deadzone {:.2})", s.scale, s.deadzone);
            map.push((s.axis.key().to_string(), what));
        }
        map
    }
}

fn parse_labels(labels: &BTreeMap<String, String>) -> Result<Vec<(Button, String)>, (String, String)> {
    let mut out: Vec<(Button, String)> = Vec::new();
    for (key, label) in labels {
        let k = format!("labels.{key}");
        let b = Button::from_key(key).ok_or_else(|| {
            let known: Vec<&str> = Button::ALL.iter().map(|b| b.key()).collect();
            (k.clone(), format!("unknown position (one of {})", known.join(", ")))
        })?;
        if label.is_empty() || label.contains('+') || label.trim() != label {
            return Err((k, format!("label `{label}` must be non-empty, without `+` or outer spaces")));
        }
        if out.iter().any(|(_, l)| l == label) {
            return Err((k, format!("label `{label}` is used twice")));
        }
        out.push((b, label.clone()));
    }
    Ok(out)
}

fn parse_axis(name: &str, a: &AxisFile) -> Result<StickAxis, (String, String)> {
    let axis = Axis::from_key(&a.axis).ok_or_else(|| {
        let known: Vec<&str> = Axis::ALL.iter().map(|a| a.key()).collect();
        (format!("axes.{name}.axis"), format!("unknown axis `{}` (one of {})", a.axis, known.join(", ")))
    })?;
    if !a.scale.is_finite() {
        return Err((format!("axes.{name}.scale"), format!("{} is not finite", a.scale)));
    }
    if !(0.0..1.0).contains(&a.deadzone) {
        return Err((format!("axes.{name}.deadzone"), format!("{} is not in [0, 1)", a.deadzone)));
    }
    Ok(StickAxis { axis, scale: a.scale, deadzone: a.deadzone })
}
