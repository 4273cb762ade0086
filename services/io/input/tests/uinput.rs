//! The gamepad backend end to end: a virtual pad made through Linux's uinput, read back by gilrs, mapped by the
//! Xbox profile. `#[ignore]`d: it needs `/dev/uinput` (the `uinput` kernel module and write access), which this
//! machine and CI do not have. On a workstation: `sudo modprobe uinput`, then
//! `cargo test -p rt-input --features gilrs --test uinput -- --ignored --nocapture` (as root or a member of the
//! group owning /dev/uinput; udev must make the new /dev/input/event* readable for you).
#![cfg(feature = "gilrs")]

use rt_input::gamepad::{GamepadBackend, PadSelect};
use rt_input::{Action, InputBackend};
use std::fs::File;
use std::io::Write;
use std::os::fd::AsRawFd;
use std::path::Path;
use std::time::{Duration, Instant};

// linux/uinput.h and linux/input-event-codes.h.
const UI_SET_EVBIT: libc::c_ulong = 0x4004_5564;
const UI_SET_KEYBIT: libc::c_ulong = 0x4004_5565;
const UI_SET_ABSBIT: libc::c_ulong = 0x4004_5567;
const UI_DEV_CREATE: libc::c_ulong = 0x5501;
const UI_DEV_DESTROY: libc::c_ulong = 0x5502;
const EV_SYN: u16 = 0;
const EV_KEY: u16 = 1;
const EV_ABS: u16 = 3;
const BTN_SOUTH: u16 = 0x130;
const BUTTONS: [u16; 11] = [0x130, 0x131, 0x133, 0x134, 0x136, 0x137, 0x13a, 0x13b, 0x13c, 0x13d, 0x13e];
const ABS_X: u16 = 0;
const ABS_Y: u16 = 1;
const ABS_RX: u16 = 3;
const ABS_RY: u16 = 4;

/// `struct uinput_user_dev` (the legacy setup interface, still accepted by every kernel).
#[repr(C)]
struct UinputUserDev {
    name: [u8; 80],
    bustype: u16,
    vendor: u16,
    product: u16,
    version: u16,
    ff_effects_max: u32,
    absmax: [i32; 64],
    absmin: [i32; 64],
    absfuzz: [i32; 64],
    absflat: [i32; 64],
}

/// A virtual Xbox-layout pad; destroyed on drop.
struct VirtualPad {
    file: File,
}

impl VirtualPad {
    fn create() -> Result<Self, String> {
        let file = std::fs::OpenOptions::new()
            .write(true)
            .open("/dev/uinput")
            .map_err(|e| format!("/dev/uinput: {e} (sudo modprobe uinput; this test needs write access to it)"))?;
        let fd = file.as_raw_fd();
        let ioctl = |req: libc::c_ulong, arg: libc::c_int| {
            // SAFETY: fd is an open /dev/uinput; these requests take an int argument.
            let rc = unsafe { libc::ioctl(fd, req, arg) };
            if rc < 0 {
                Err(format!("uinput ioctl {req:#x}: {}", std::io::Error::last_os_error()))
            } else {
                Ok(())
            }
        };
        ioctl(UI_SET_EVBIT, EV_KEY as _)?;
        ioctl(UI_SET_EVBIT, EV_ABS as _)?;
        for b in BUTTONS {
            ioctl(UI_SET_KEYBIT, b as _)?;
        }
        let mut dev = UinputUserDev {
            name: [0; 80],
            bustype: 0x03,   // BUS_USB
            vendor: 0x045e,  // Microsoft
            product: 0x028e, // Xbox 360 pad
            version: 0x0110,
            ff_effects_max: 0,
            absmax: [0; 64],
            absmin: [0; 64],
            absfuzz: [0; 64],
            absflat: [0; 64],
        };
        let name = b"g1rt virtual Xbox pad";
        dev.name[..name.len()].copy_from_slice(name);
        for a in [ABS_X, ABS_Y, ABS_RX, ABS_RY] {
            ioctl(UI_SET_ABSBIT, a as _)?;
            dev.absmin[a as usize] = -32768;
            dev.absmax[a as usize] = 32767;
        }
        // SAFETY: UinputUserDev is plain old data with the kernel's layout.
        let bytes =
            unsafe { std::slice::from_raw_parts((&dev as *const UinputUserDev).cast::<u8>(), std::mem::size_of::<UinputUserDev>()) };
        let mut pad = Self { file };
        pad.file.write_all(bytes).map_err(|e| format!("uinput device setup: {e}"))?;
        ioctl(UI_DEV_CREATE, 0)?;
        Ok(pad)
    }

    fn emit(&mut self, kind: u16, code: u16, value: i32) {
        let mut ev = [0u8; 24]; // struct input_event on 64-bit Linux: timeval (16), type, code, value
        ev[16..18].copy_from_slice(&kind.to_ne_bytes());
        ev[18..20].copy_from_slice(&code.to_ne_bytes());
        ev[20..24].copy_from_slice(&value.to_ne_bytes());
        self.file.write_all(&ev).expect("write an input event to uinput");
    }

    fn sync(&mut self) {
        self.emit(EV_SYN, 0, 0);
    }
}

impl Drop for VirtualPad {
    fn drop(&mut self) {
        // SAFETY: fd is an open /dev/uinput with a created device.
        unsafe { libc::ioctl(self.file.as_raw_fd(), UI_DEV_DESTROY, 0) };
    }
}

/// Polls `pad` until `want` holds for the actions so far, or 3 s pass.
fn poll_until(pad: &mut GamepadBackend, want: impl Fn(&[Action]) -> bool) -> Vec<Action> {
    let mut out = Vec::new();
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs(3) && !want(&out) {
        pad.poll(0, &mut out).expect("poll the gamepad");
        std::thread::sleep(Duration::from_millis(5));
    }
    out
}

#[test]
#[ignore = "needs /dev/uinput (the uinput kernel module and write access): this machine and CI have none"]
fn a_virtual_pad_through_gilrs_engages_and_walks() {
    let mut vpad = VirtualPad::create().unwrap_or_else(|e| panic!("{e}"));
    std::thread::sleep(Duration::from_millis(500)); // udev makes /dev/input/eventN
    let inputs = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../config/inputs");
    let mut pad = GamepadBackend::open(PadSelect::Auto, &inputs).expect("open gilrs");
    // gilrs reports the new pad; the first event makes it the driving one.
    vpad.emit(EV_KEY, BTN_SOUTH, 1);
    vpad.sync();
    let got = poll_until(&mut pad, |a| a.contains(&Action::Engage));
    assert!(got.contains(&Action::Engage), "south (A) should engage; got {got:?}; notices: {:?}", pad.take_notice());
    assert!(pad.name().contains("xbox profile"), "{}", pad.name());
    vpad.emit(EV_KEY, BTN_SOUTH, 0);
    vpad.emit(EV_ABS, ABS_Y, -32768); // evdev: stick up is negative; gilrs makes it +1
    vpad.sync();
    let got = poll_until(&mut pad, |a| a.iter().any(|x| matches!(x, Action::Command { .. })));
    let cmd = got.iter().find_map(|a| match a {
        Action::Command { vx_m_s, .. } => Some(*vx_m_s),
        _ => None,
    });
    let vx = cmd.unwrap_or_else(|| panic!("left stick up should give a velocity command; got {got:?}"));
    assert!((vx - 0.8).abs() < 0.05, "full left stick up: vx {vx} m/s, the Xbox profile's 0.8 expected");
}
