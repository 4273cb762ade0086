use super::*;
use std::path::{Path, PathBuf};

fn inputs_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../config/inputs")
}

fn profile(layout: PadLayout) -> PadProfile {
    PadProfile::load(&layout.profile_path(&inputs_dir())).unwrap()
}

const LAYOUTS: [PadLayout; 3] = [PadLayout::Xbox, PadLayout::Switch, PadLayout::PlayStation];

fn press(b: Button) -> [PadEvent; 2] {
    [PadEvent::ButtonPressed(b), PadEvent::ButtonReleased(b)]
}

#[test]
fn every_committed_profile_loads_and_is_named_after_its_file() {
    for layout in LAYOUTS {
        let p = profile(layout);
        assert_eq!(format!("gamepad_{}.toml", p.name()), layout.file_name());
        assert!(!p.description().is_empty());
        // Every position has a label.
        for b in Button::ALL {
            assert!(p.label(b).is_some(), "{}: no label for {}", p.name(), b.key());
        }
    }
}

#[test]
fn one_position_gives_one_action_on_every_layout_under_different_labels() {
    let p = LAYOUTS.map(profile);
    let cases = [
        (Button::South, Action::Engage, ["A", "B", "Cross"]),
        (Button::East, Action::Damp, ["B", "A", "Circle"]),
        (Button::North, Action::Stand, ["Y", "X", "Triangle"]),
        (Button::West, Action::Fallback, ["X", "Y", "Square"]),
        (Button::Start, Action::SoftStart, ["Menu", "Plus", "Options"]),
        (Button::Select, Action::Quit, ["View", "Minus", "Share"]),
        (Button::Mode, Action::Damp, ["Guide", "Home", "PS"]),
        (Button::RightBumper, Action::NextPolicy, ["RB", "R", "R1"]),
    ];
    for (button, action, labels) in cases {
        for (profile, label) in p.iter().zip(labels) {
            assert_eq!(profile.label(button), Some(label), "{}: label of {}", profile.name(), button.key());
            let mut m = PadMapper::new(profile.clone());
            assert_eq!(m.map(&press(button)), vec![action.clone()], "{}: {label}", profile.name());
        }
    }
    // The Switch swap: the label "A" sits east on Switch, south on Xbox, and so does its action.
    assert_eq!(p[0].button("A"), Some(Button::South));
    assert_eq!(p[1].button("A"), Some(Button::East));
    assert_eq!(p[1].button("B"), Some(Button::South));
    assert_eq!(p[1].button("X"), Some(Button::North));
    assert_eq!(p[1].button("Y"), Some(Button::West));
}

#[test]
fn chords_need_the_modifier_held_first() {
    for layout in LAYOUTS {
        let mut m = PadMapper::new(profile(layout));
        let lb = Button::LeftBumper;
        let events = [
            PadEvent::ButtonPressed(lb), // a modifier alone does nothing
            PadEvent::ButtonPressed(Button::DPadUp),
            PadEvent::ButtonReleased(Button::DPadUp),
            PadEvent::ButtonPressed(Button::DPadDown),
            PadEvent::ButtonReleased(Button::DPadDown),
            PadEvent::ButtonPressed(Button::Select),
            PadEvent::ButtonReleased(Button::Select),
            PadEvent::ButtonReleased(lb),
            PadEvent::ButtonPressed(Button::Select), // without the modifier: quit
            PadEvent::ButtonPressed(Button::DPadUp), // d-pad alone is unbound
        ];
        assert_eq!(
            m.map(&events),
            vec![Action::SwitchPolicy { slot: 1 }, Action::SwitchPolicy { slot: 3 }, Action::Passive, Action::Quit],
            "{layout:?}"
        );
    }
}

#[test]
fn sticks_give_one_command_per_batch_with_deadzone_scale_and_signs() {
    let mut m = PadMapper::new(profile(PadLayout::PlayStation));
    // At rest, and inside the deadzone: nothing.
    assert_eq!(m.map(&[PadEvent::AxisChanged(Axis::LeftStickY, 0.05)]), vec![]);
    // Full forward + half right on the left stick, full right on the right stick, in one batch.
    let batch = [
        PadEvent::AxisChanged(Axis::LeftStickY, 0.5),
        PadEvent::AxisChanged(Axis::LeftStickY, 1.0),
        PadEvent::AxisChanged(Axis::LeftStickX, 0.55),
        PadEvent::AxisChanged(Axis::RightStickX, 1.0),
    ];
    let out = m.map(&batch);
    assert_eq!(out.len(), 1);
    let Action::Command { vx_m_s, vy_m_s, yaw_rad_s } = out[0] else { panic!("{out:?}") };
    assert!((vx_m_s - 0.8).abs() < 1e-9, "{vx_m_s}");
    // (0.55 − 0.1) / 0.9 = 0.5 of −0.5 m/s: stick right walks right (−y).
    assert!((vy_m_s + 0.25).abs() < 1e-6, "{vy_m_s}");
    assert!((yaw_rad_s + 1.57).abs() < 1e-9, "{yaw_rad_s}");
    // Unchanged sticks: no new command; an unused axis moving: none either.
    assert_eq!(m.map(&[PadEvent::AxisChanged(Axis::RightStickY, 0.9)]), vec![]);
    // Disconnect: sticks centre, the command falls to zero, held buttons are forgotten.
    assert_eq!(m.map(&[PadEvent::Disconnected]), vec![Action::STOP]);
}

#[test]
fn non_finite_axis_values_count_as_centred_and_repeated_presses_fire_once() {
    let mut m = PadMapper::new(profile(PadLayout::Xbox));
    assert_eq!(m.map(&[PadEvent::AxisChanged(Axis::LeftStickY, f32::NAN)]), vec![]);
    let twice = [PadEvent::ButtonPressed(Button::East), PadEvent::ButtonPressed(Button::East)];
    assert_eq!(m.map(&twice), vec![Action::Damp]);
}

#[test]
fn stick_axis_rescales_past_the_deadzone() {
    let s = StickAxis { axis: Axis::LeftStickY, scale: 2.0, deadzone: 0.2 };
    assert_eq!(s.apply(0.19), 0.0);
    assert!((s.apply(0.6) - 1.0).abs() < 1e-6);
    assert!((s.apply(-1.0) + 2.0).abs() < 1e-12);
    assert_eq!(s.apply(1.5), 2.0);
}

#[test]
fn layouts_are_detected_from_device_names() {
    assert_eq!(PadLayout::detect("Xbox Wireless Controller"), PadLayout::Xbox);
    assert_eq!(PadLayout::detect("Microsoft X-Box 360 pad"), PadLayout::Xbox);
    assert_eq!(PadLayout::detect("Nintendo Switch Pro Controller"), PadLayout::Switch);
    assert_eq!(PadLayout::detect("Sony Interactive Entertainment Wireless Controller"), PadLayout::PlayStation);
    assert_eq!(PadLayout::detect("DualSense Wireless Controller"), PadLayout::PlayStation);
    assert_eq!(PadLayout::detect("Generic USB Joystick"), PadLayout::Xbox);
}

fn parse_err(text: &str) -> String {
    PadProfile::parse(text, Path::new("pad.toml")).unwrap_err().to_string()
}

const AXES: &str = r#"
[axes.vx_m_s]
axis = "left_stick_y"
scale = 0.8
deadzone = 0.1
[axes.vy_m_s]
axis = "left_stick_x"
scale = -0.5
deadzone = 0.1
[axes.yaw_rad_s]
axis = "right_stick_x"
scale = -1.0
deadzone = 0.1
"#;

#[test]
fn bad_profiles_name_the_file_and_the_key() {
    let head = "name = \"t\"\n[labels]\nsouth = \"A\"\nleft_bumper = \"LB\"\n";
    let ok = format!("{head}[buttons]\n\"A\" = \"engage\"\n{AXES}");
    assert!(PadProfile::parse(&ok, Path::new("pad.toml")).is_ok());
    let e = parse_err(&format!("{head}[buttons]\n\"A\" = \"jump\"\n{AXES}"));
    assert_eq!(e, "gamepad profile pad.toml: buttons.\"A\": unknown action `jump`");
    let e = parse_err(&format!("{head}[buttons]\n\"Z\" = \"damp\"\n{AXES}"));
    assert_eq!(e, "gamepad profile pad.toml: buttons.\"Z\": `Z` is no label of [labels]");
    let e = parse_err(&format!("{head}[buttons]\n\"LB\" = \"damp\"\n\"LB+A\" = \"stand\"\n{AXES}"));
    assert_eq!(e, "gamepad profile pad.toml: buttons: `LB` is a chord modifier and has its own binding");
    let e = parse_err(&format!("name = \"t\"\n[labels]\nbottom = \"A\"\n[buttons]\n{AXES}"));
    assert!(e.starts_with("gamepad profile pad.toml: labels.bottom: unknown position"), "{e}");
    let e = parse_err(&format!("{head}[buttons]\n{}", AXES.replace("deadzone = 0.1\n[axes.vy", "deadzone = 1.0\n[axes.vy")));
    assert_eq!(e, "gamepad profile pad.toml: axes.vx_m_s.deadzone: 1 is not in [0, 1)");
    let e = parse_err(&format!("{head}[buttons]\n{}", AXES.replace("\"left_stick_x\"", "\"left_stick_z\"")));
    assert!(e.starts_with("gamepad profile pad.toml: axes.vy_m_s.axis: unknown axis `left_stick_z`"), "{e}");
    let e = parse_err(&format!("colour = 1\n{head}[buttons]\n{AXES}"));
    assert!(e.contains("colour"), "{e}");
    let e = PadProfile::load(Path::new("/nonexistent/pad.toml")).unwrap_err().to_string();
    assert!(e.starts_with("gamepad profile /nonexistent/pad.toml: "), "{e}");
}

#[test]
fn key_map_lists_labels_with_positions_and_the_axes() {
    let map = profile(PadLayout::Switch).key_map();
    assert!(map.contains(&("B (south)".into(), "engage".into())), "{map:?}");
    assert!(map.contains(&("L+Minus (select)".into(), "passive".into())), "{map:?}");
    assert!(map.iter().any(|(k, v)| k == "left_stick_y" && v.starts_with("vx = +0.80 m/s")), "{map:?}");
}

#[test]
fn supervisor_gamepad_choices_parse_to_a_selection() {
    assert_eq!(PadSelect::parse("auto"), Some(PadSelect::Auto));
    assert_eq!(PadSelect::parse("xbox"), Some(PadSelect::Fixed(PadLayout::Xbox)));
    assert_eq!(PadSelect::parse("switch"), Some(PadSelect::Fixed(PadLayout::Switch)));
    assert_eq!(PadSelect::parse("playstation"), Some(PadSelect::Fixed(PadLayout::PlayStation)));
    assert_eq!(PadSelect::parse("off"), None, "off is the caller's: nothing is opened");
    assert_eq!(PadSelect::parse("Xbox"), None);
}
