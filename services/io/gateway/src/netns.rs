//! Two "hosts" on one machine for tests and benches: two network namespaces joined by a veth pair (addresses
//! on that pair only), and a way to run a shell in one with a private `/dev/shm` and `/tmp` (`ip netns exec`
//! gives each process tree a mount namespace of its own; the tmpfs mounts there do not propagate out), so
//! iceoryx2 of one host is invisible to the other and data crosses only through the veth. Needs root and
//! iproute2.

use std::process::Command;

/// A pair of namespaces `<name>-robot` / `<name>-offboard` with a veth between them (removed on drop).
pub struct TwoHosts {
    /// Robot side's namespace.
    pub robot_ns: String,
    /// Offboard side's namespace.
    pub offboard_ns: String,
    /// Robot side's veth device.
    pub robot_dev: String,
    /// Robot side's address.
    pub robot_addr: String,
    /// Offboard side's address.
    pub offboard_addr: String,
}

fn sh(args: &[&str]) -> Result<(), String> {
    let out = Command::new(args[0]).args(&args[1..]).output().map_err(|e| format!("running {}: {e}", args[0]))?;
    if !out.status.success() {
        return Err(format!("`{}` failed: {}", args.join(" "), String::from_utf8_lossy(&out.stderr).trim()));
    }
    Ok(())
}

impl TwoHosts {
    /// Makes them; `name` ≤ 8 characters (device names), `subnet` (SUBNET) the third octet of `10.231.SUBNET.0/30`.
    pub fn make(name: &str, subnet: u8) -> Result<Self, String> {
        let h = Self {
            robot_ns: format!("{name}-robot"),
            offboard_ns: format!("{name}-offboard"),
            robot_dev: format!("{name}-r"),
            robot_addr: format!("10.231.{subnet}.1"),
            offboard_addr: format!("10.231.{subnet}.2"),
        };
        h.remove();
        sh(&["ip", "netns", "add", &h.robot_ns])?;
        sh(&["ip", "netns", "add", &h.offboard_ns])?;
        let off_dev = format!("{name}-o");
        sh(&["ip", "link", "add", &h.robot_dev, "netns", &h.robot_ns, "type", "veth", "peer", "name", &off_dev, "netns", &h.offboard_ns])?;
        for (ns, dev, addr) in [(&h.robot_ns, &h.robot_dev, &h.robot_addr), (&h.offboard_ns, &off_dev, &h.offboard_addr)] {
            sh(&["ip", "-n", ns, "addr", "add", &format!("{addr}/30"), "dev", dev])?;
            sh(&["ip", "-n", ns, "link", "set", dev, "up"])?;
            sh(&["ip", "-n", ns, "link", "set", "lo", "up"])?;
        }
        Ok(h)
    }

    /// `sh -c script` on the robot (`robot` true) or offboard host, with a private /dev/shm and /tmp.
    pub fn on(&self, robot: bool, script: &str) -> Command {
        let ns = if robot { &self.robot_ns } else { &self.offboard_ns };
        let mut c = Command::new("ip");
        c.args(["netns", "exec", ns, "sh", "-c", &format!("mount -t tmpfs tmpfs /dev/shm && mount -t tmpfs tmpfs /tmp && {script}")]);
        c
    }

    /// Takes the robot side's end of the link down (false) or up (true).
    pub fn set_link(&self, up: bool) -> Result<(), String> {
        sh(&["ip", "-n", &self.robot_ns, "link", "set", &self.robot_dev, if up { "up" } else { "down" }])
    }

    fn remove(&self) {
        let _ = sh(&["ip", "netns", "del", &self.robot_ns]);
        let _ = sh(&["ip", "netns", "del", &self.offboard_ns]);
    }
}

impl Drop for TwoHosts {
    fn drop(&mut self) {
        self.remove();
    }
}
